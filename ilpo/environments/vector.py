"""Many copies of one environment stepped at once: the batched remapping engine's environments.

``make_vector_env(env_id, num_envs)`` returns a gymnasium ``VectorEnv`` with same-step
autoreset (``AutoresetMode.SAME_STEP``), for every environment id the studio knows:

- CartPole-v1, MountainCar-v0, Acrobot-v1, vector Pong, Wimblepong and their stochastic variants
  run as numpy arrays (``CartPoleVectorEnv`` etc.): the dynamics written for (N,) arrays, operation
  for operation, so each sub-environment reproduces ``make_env(env_id)`` exactly (the tests check it
  step by step). gymnasium's own ``CartPoleVectorEnv`` draws all sub-environments from one
  generator; here each has its own, as a list of separate environments would.
- Anything else (LunarLander, pixel Pong) is a ``SyncVectorEnv`` of ``make_env`` with the same
  autoreset.

Semantics, the same for both kinds:

- ``reset(seed=[s_0, ..., s_N-1])`` seeds sub-environment i like ``env.reset(seed=s_i)`` (a fresh
  ``np.random.default_rng(s_i)``); ``None`` entries (or ``seed=None``) keep its generator.
  ``options={"reset_mask": mask}`` resets only the masked sub-environments.
- ``step(actions)`` returns ``(obs, rewards, terminated, truncated, info)``. A sub-environment
  whose episode ended (terminated, or truncated at the time limit: 500, 200 and 500 steps) is
  reset at once with its own generator, as ``env.reset()`` without a seed would be: its row of
  ``obs`` is the first observation of the next episode, and the last observation of the ended
  one is ``info["final_obs"][i]`` (an object array, masked by ``info["_final_obs"]``).
- The noise of a stochastic variant is drawn from the sub-environment's generator once per step,
  before the dynamics, as ``ilpo.environments.registry.ForceNoise`` (or Acrobot's own torque noise)
  does.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space

from ilpo.environments import pong, wimblepong
from ilpo.environments.observation import ObservationMap, ObservedVectorEnv
from ilpo.environments.registry import make_env


class ClassicControlVectorEnv(VectorEnv):
    """N independent copies of a classic-control task as arrays, with per-copy generators.

    Subclasses hold the physical state as ``self.state`` (N, k) float64 and implement
    ``_initial_states`` (one episode start per given generator), ``_advance`` (one step of the
    dynamics for all copies, returning ``terminated``) and ``_observe``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}  # noqa: RUF012 (gymnasium's API)
    gym_env: type[gym.Env]
    max_episode_steps: int
    reward_per_step: float
    state_size: int

    def __init__(self, num_envs: int, noise: float = 0.0) -> None:
        if num_envs < 1:
            raise ValueError("a vector environment needs at least one sub-environment")
        single = self.gym_env()
        self.num_envs = num_envs
        self.noise = noise
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(single.observation_space, num_envs)
        self.action_space = batch_space(single.action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self.state = np.zeros((num_envs, self.state_size), dtype=np.float64)
        obs_shape = single.observation_space.shape
        assert obs_shape is not None  # a Box
        self._obs = np.zeros((num_envs, *obs_shape), dtype=np.float32)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = _seed_list(seed, self.num_envs)
        mask = np.ones(self.num_envs, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = np.random.default_rng(seeds[i])
        self._reset(np.flatnonzero(mask))
        return self._obs.copy(), {}

    def _reset(self, idx: np.ndarray) -> None:
        self._elapsed[idx] = 0
        self.state[idx], self._obs[idx] = self._initial_states([self._rngs[i] for i in idx])

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        noise = self._draw_noise()
        terminated = self._advance(actions, noise)
        self._obs = self._observe()
        rewards = self._rewards(terminated)
        self._elapsed += 1
        truncated = self._elapsed >= self.max_episode_steps  # gymnasium's TimeLimit
        obs = self._obs.copy()
        info: dict[str, Any] = {}
        done = terminated | truncated
        if done.any():
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = obs[i].copy()
            info = {"final_obs": final, "_final_obs": done.copy()}
            self._reset(np.flatnonzero(done))
            obs[done] = self._obs[done]
        return obs, rewards, terminated, truncated, info

    def _draw_noise(self) -> np.ndarray | None:
        if self.noise <= 0:
            return None
        return np.array([rng.uniform(-self.noise, self.noise) for rng in self._rngs])

    def _rewards(self, terminated: np.ndarray) -> np.ndarray:
        return np.full(self.num_envs, self.reward_per_step)

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        raise NotImplementedError

    def _observe(self) -> np.ndarray:
        return self.state.astype(np.float32)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, noise={self.noise})"


class CartPoleVectorEnv(ClassicControlVectorEnv):
    """CartPole-v1; ``noise`` scales the push force by 1 + U(-noise, noise) each step."""

    gym_env = CartPoleEnv
    max_episode_steps = 500
    reward_per_step = 1.0
    state_size = 4
    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    total_mass = masspole + masscart
    polemass_length = masspole * length
    theta_threshold_radians = 12 * 2 * math.pi / 360
    x_threshold = 2.4

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        states = np.array([rng.uniform(low=-0.05, high=0.05, size=(4,)) for rng in rngs])
        return states.reshape(-1, 4), states.astype(np.float32).reshape(-1, 4)

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        x, x_dot, theta, theta_dot = self.state.T
        force_mag = self.force_mag if noise is None else self.force_mag * (1.0 + noise)
        force = np.where(actions == 1, force_mag, -force_mag)
        costheta = np.cos(theta)
        sintheta = np.sin(theta)
        temp = (force + self.polemass_length * np.square(theta_dot) * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * np.square(costheta) / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        x = x + self.tau * x_dot  # gymnasium's default "euler" integrator
        x_dot = x_dot + self.tau * xacc
        theta = theta + self.tau * theta_dot
        theta_dot = theta_dot + self.tau * thetaacc
        self.state = np.stack([x, x_dot, theta, theta_dot], axis=1)
        return (
            (x < -self.x_threshold)
            | (x > self.x_threshold)
            | (theta < -self.theta_threshold_radians)
            | (theta > self.theta_threshold_radians)
        )


class MountainCarVectorEnv(ClassicControlVectorEnv):
    """MountainCar-v0; ``noise`` scales the engine force by 1 + U(-noise, noise) each step."""

    gym_env = MountainCarEnv
    max_episode_steps = 200
    reward_per_step = -1.0
    state_size = 2
    min_position, max_position, max_speed, goal_position = -1.2, 0.6, 0.07, 0.5
    force, gravity = 0.001, 0.0025

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        states = np.array([[rng.uniform(low=-0.6, high=-0.4), 0.0] for rng in rngs])
        return states.reshape(-1, 2), states.astype(np.float32).reshape(-1, 2)

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        position, velocity = self.state.T
        force = self.force if noise is None else self.force * (1.0 + noise)
        velocity = velocity + ((actions - 1) * force + np.cos(3 * position) * (-self.gravity))
        velocity = np.clip(velocity, -self.max_speed, self.max_speed)
        position = np.clip(position + velocity, self.min_position, self.max_position)
        velocity = np.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        self.state = np.stack([position, velocity], axis=1)
        return (position >= self.goal_position) & (velocity >= 0)


class AcrobotVectorEnv(ClassicControlVectorEnv):
    """Acrobot-v1 ("book" dynamics, one RK4 step of dt = 0.2); ``noise``: uniform torque noise."""

    gym_env = AcrobotEnv
    max_episode_steps = 500
    reward_per_step = -1.0  # 0 on the terminating step
    state_size = 4
    dt = 0.2
    max_vel_1, max_vel_2 = 4 * math.pi, 9 * math.pi
    avail_torque = np.array([-1.0, 0.0, 1.0])

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        # gymnasium keeps the initial state as float32, so its first observation is float32 math.
        states = np.array([rng.uniform(low=-0.1, high=0.1, size=(4,)) for rng in rngs])
        states = states.astype(np.float32).reshape(-1, 4)
        return states.astype(np.float64), _acrobot_obs(states)

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        torque = self.avail_torque[actions]
        if noise is not None:
            torque = torque + noise
        ns = _rk4_step(self.state, torque, self.dt)
        ns[:, 0] = _wrap(ns[:, 0], -math.pi, math.pi)
        ns[:, 1] = _wrap(ns[:, 1], -math.pi, math.pi)
        ns[:, 2] = np.clip(ns[:, 2], -self.max_vel_1, self.max_vel_1)
        ns[:, 3] = np.clip(ns[:, 3], -self.max_vel_2, self.max_vel_2)
        self.state = ns
        return -np.cos(ns[:, 0]) - np.cos(ns[:, 1] + ns[:, 0]) > 1.0

    def _observe(self) -> np.ndarray:
        return _acrobot_obs(self.state)

    def _rewards(self, terminated: np.ndarray) -> np.ndarray:
        return np.where(terminated, 0.0, -1.0)


class PongVectorEnv(ClassicControlVectorEnv):
    """ilpo/Pong-v0 (``ilpo.environments.pong.PongEnv`` from its vector); ``noise``: the
    paddle-speed noise.

    Each sub-environment draws its opponent noise from its own generator, once per frame while
    its episode goes on, as ``PongEnv.step`` does; bounces off a paddle are computed one by one
    with the scalar arithmetic of ``PongEnv`` (they are rare), everything else on arrays.
    """

    gym_env = pong.PongEnv
    max_episode_steps = pong.MAX_EPISODE_STEPS
    state_size = 8  # own, opp, bx, by, pbx, pby, vx, vy
    moves = np.array([0.0, pong.PADDLE_SPEED, -pong.PADDLE_SPEED])

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        states = np.zeros((len(rngs), self.state_size))
        for i, rng in enumerate(rngs):  # PongEnv.reset's draws, in its order
            angle = rng.uniform(-np.pi / 4, np.pi / 4)
            direction = rng.choice([-1.0, 1.0])
            vx, vy = direction * pong.BALL_SPEED * np.cos(angle), pong.BALL_SPEED * np.sin(angle)
            by = rng.uniform(-0.5, 0.5)
            states[i] = (0.0, 0.0, 0.0, by, 0.0, by, vx, vy)
        return states, states[:, :6].astype(np.float32)

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        move = self.moves[actions]
        if noise is not None:
            move = move * (1.0 + noise)
        lo, hi = -1 + pong.PADDLE_HALF, 1 - pong.PADDLE_HALF
        s = self.state
        s[:, 4], s[:, 5] = s[:, 2], s[:, 3]
        self._reward = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for _ in range(pong.FRAME_SKIP):
            on = np.flatnonzero(~terminated)  # an ended episode takes no more frames
            if on.size == 0:
                break
            x = s[on]
            x[:, 0] = np.clip(x[:, 0] + move[on], lo, hi)
            target = x[:, 3] + np.array([self._rngs[i].normal(0.0, 0.05) for i in on])
            chase = np.clip(target - x[:, 1], -pong.OPPONENT_SPEED, pong.OPPONENT_SPEED)
            x[:, 1] = np.clip(x[:, 1] + chase, lo, hi)
            x[:, 2] += x[:, 6]
            x[:, 3] += x[:, 7]
            wall = np.abs(x[:, 3]) > 1.0
            x[wall, 3] = np.sign(x[wall, 3]) * 2.0 - x[wall, 3]
            x[wall, 7] = -x[wall, 7]
            paddles = x[:, 0].copy(), x[:, 1].copy()  # PongEnv reads both before either side
            for side, paddle in ((-1.0, paddles[0]), (1.0, paddles[1])):
                for j in np.flatnonzero((side * x[:, 2] >= pong.PADDLE_X) & (side * x[:, 6] > 0)):
                    offset = (x[j, 3] - paddle[j]) / pong.PADDLE_HALF
                    if abs(offset) <= 1.0:  # hit: the angle follows the point of contact
                        angle = offset * np.pi / 3
                        x[j, 6] = -side * pong.BALL_SPEED * np.cos(angle)
                        x[j, 7] = pong.BALL_SPEED * np.sin(angle)
                        x[j, 2] = side * pong.PADDLE_X
                    else:  # miss: a point for the other side
                        self._reward[on[j]] = 10.0 if side > 0 else -10.0
                        terminated[on[j]] = True
            s[on] = x
        np.clip(s[:, 2:6], -1.0, 1.0, out=s[:, 2:6])
        return terminated

    def _observe(self) -> np.ndarray:
        return self.state[:, :6].astype(np.float32)

    def _rewards(self, terminated: np.ndarray) -> np.ndarray:
        return self._reward


class WimblepongVectorEnv(ClassicControlVectorEnv):
    """ilpo/Wimblepong-v0 (``ilpo.environments.wimblepong``) on (N, 10) states; ``noise``: the
    agent's paddle-speed noise of the stochastic variant.

    Each sub-environment draws from its own generator what ``WimblepongEnv`` draws, in its order:
    the serve at a reset, the paddle noise once per step, the opponent's aim once per frame while
    its episode goes on. Paddles, the ball's flight, goals and walls run on arrays; a hit (rare)
    is reflected one sub-environment at a time with the scalar ``wimblepong.reflect``. Episodes
    have no step limit, as the single environment's.
    """

    gym_env = wimblepong.WimblepongEnv
    max_episode_steps = 2**62  # no limit: rallies end by the ball's speed-up
    state_size = wimblepong.STATE_SIZE

    def _initial_states(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        states = np.array([wimblepong.initial_state(rng) for rng in rngs]).reshape(-1, 10)
        return states, wimblepong.observe(states).reshape(-1, 6)

    def _advance(self, actions: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        w = wimblepong
        speed = np.full(self.num_envs, w.PADDLE_SPEED)
        if noise is not None:
            speed = speed * (1.0 + noise)
        move = np.select([actions == 1, actions == 2], [-speed, speed], 0.0)
        self._reward = np.zeros(self.num_envs)
        done = np.zeros(self.num_envs, dtype=bool)
        lo, hi = w.PADDLE_H / 2, w.HEIGHT - w.PADDLE_H / 2
        for _ in range(w.FRAME_SKIP):
            on = np.flatnonzero(~done)  # an ended episode takes no more frames (nor draws)
            if on.size == 0:
                break
            x = self.state[on]
            aim = np.array([self._rngs[i].random() for i in on]) * 2 * w.AI_NOISE - w.AI_NOISE
            new = x[:, w.AGENT] + move[on]
            x[:, w.AGENT] = np.where((lo <= new) & (new <= hi), new, x[:, w.AGENT])
            diff = x[:, w.OPP] - (x[:, w.BY] + aim)
            step = np.where(np.abs(diff) < w.AI_DEAD_ZONE, 0.0, w.PADDLE_SPEED)
            step = np.where(diff > 0, -step, step)
            new = x[:, w.OPP] + step
            x[:, w.OPP] = np.where((lo <= new) & (new <= hi), new, x[:, w.OPP])
            reach_x = (w.PADDLE_W + w.BALL_SIZE) / 2
            reach_y = (w.PADDLE_H + w.BALL_SIZE) / 2
            for who, px, col, away in (
                (1.0, w.AGENT_X, w.AGENT, 1.0),
                (2.0, w.OPPONENT_X, w.OPP, -1.0),
            ):
                hit = (
                    (x[:, w.LAST] != who)
                    & (np.abs(x[:, w.BX] - px) < reach_x)
                    & (np.abs(x[:, w.BY] - x[:, col]) < reach_y)
                )
                for j in np.flatnonzero(hit):
                    x[j, w.VX], x[j, w.VY] = w.reflect(x[j, col], x[j, w.BY], away, x[j, w.SPEED])
                    x[j, w.SPEED] += w.SPEED_UP
                    x[j, w.LAST] = who
            x[:, w.PBX], x[:, w.PBY] = x[:, w.BX], x[:, w.BY]
            x[:, w.BX] += x[:, w.VX]
            x[:, w.BY] += x[:, w.VY]
            reward = np.where(
                x[:, w.BX] <= w.LEFT_GOAL,
                -w.REWARD,
                np.where(x[:, w.BX] >= w.RIGHT_GOAL, w.REWARD, 0.0),
            )
            vy, by, half = x[:, w.VY], x[:, w.BY], w.BALL_SIZE // 2
            wall = ((vy < 0) & (by - half - np.abs(vy) <= 0)) | (
                (vy > 0) & (by + half + np.abs(vy) >= w.HEIGHT)
            )
            x[:, w.VY] = np.where(wall & (reward == 0), -vy, vy)
            self.state[on] = x
            self._reward[on] = reward
            done[on] = reward != 0
        return done

    def _observe(self) -> np.ndarray:
        return wimblepong.observe(self.state).reshape(-1, 6)

    def _rewards(self, terminated: np.ndarray) -> np.ndarray:
        return self._reward


def _acrobot_obs(s: np.ndarray) -> np.ndarray:
    columns = [np.cos(s[:, 0]), np.sin(s[:, 0]), np.cos(s[:, 1]), np.sin(s[:, 1]), s[:, 2], s[:, 3]]
    return np.stack(columns, axis=1).astype(np.float32)


def _acrobot_derivatives(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """gymnasium's ``AcrobotEnv._dsdt`` ("book"), expression for expression, on (N, 4) states."""
    m1 = m2 = 1.0
    l1 = 1.0
    lc1 = lc2 = 0.5
    i1 = i2 = 1.0
    g = 9.8
    theta1, theta2, dtheta1, dtheta2 = s.T
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(theta2)) + i2
    phi2 = m2 * lc2 * g * np.cos(theta1 + theta2 - math.pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * np.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * np.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * np.cos(theta1 - math.pi / 2)
        + phi2
    )
    ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * np.sin(theta2) - phi2) / (
        m2 * lc2**2 + i2 - d2**2 / d1
    )
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return np.stack([dtheta1, dtheta2, ddtheta1, ddtheta2], axis=1)


def _rk4_step(y0: np.ndarray, torque: np.ndarray, dt: float) -> np.ndarray:
    """gymnasium's ``rk4`` over [0, dt]; the torque is the constant fifth state component."""
    dt2 = dt / 2.0
    k1 = _acrobot_derivatives(y0, torque)
    k2 = _acrobot_derivatives(y0 + dt2 * k1, torque)
    k3 = _acrobot_derivatives(y0 + dt2 * k2, torque)
    k4 = _acrobot_derivatives(y0 + dt * k3, torque)
    return y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _wrap(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """gymnasium's ``wrap``: shifts by the period until low <= x <= high."""
    diff = high - low
    while (x > high).any():
        x = np.where(x > high, x - diff, x)
    while (x < low).any():
        x = np.where(x < low, x + diff, x)
    return x


def _seed_list(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, int):
        return [seed + i for i in range(n)]  # gymnasium's convention for one integer
    if len(seed) != n:
        raise ValueError(f"{len(seed)} seeds for {n} sub-environments")
    return list(seed)


#: Environments with an array implementation: (class, noise of the stochastic variant).
ARRAY_ENVS: dict[str, tuple[type[ClassicControlVectorEnv], float]] = {
    "CartPole-v1": (CartPoleVectorEnv, 0.0),
    "MountainCar-v0": (MountainCarVectorEnv, 0.0),
    "Acrobot-v1": (AcrobotVectorEnv, 0.0),
    "ilpo/CartPoleStochastic-v1": (CartPoleVectorEnv, 0.5),
    "ilpo/MountainCarStochastic-v0": (MountainCarVectorEnv, 0.5),
    "ilpo/AcrobotStochastic-v1": (AcrobotVectorEnv, 0.5),
    "ilpo/Pong-v0": (PongVectorEnv, 0.0),
    "ilpo/PongStochastic-v0": (PongVectorEnv, 0.5),
    "ilpo/Wimblepong-v0": (WimblepongVectorEnv, 0.0),
    "ilpo/WimblepongStochastic-v0": (WimblepongVectorEnv, wimblepong.STOCHASTIC_PADDLE_NOISE),
}


def make_vector_env(
    env_id: str, num_envs: int, observation: ObservationMap | None = None
) -> VectorEnv:
    """``num_envs`` copies of ``env_id`` with same-step autoreset (see the module docstring);
    ``observation``: the run's observation map, as ``make_env`` applies it."""
    env: VectorEnv
    if env_id in ARRAY_ENVS:
        cls, noise = ARRAY_ENVS[env_id]
        env = cls(num_envs, noise=noise)
    else:
        env = SyncVectorEnv(
            [partial(make_env, env_id) for _ in range(num_envs)],
            autoreset_mode=AutoresetMode.SAME_STEP,
        )
    return env if observation is None else ObservedVectorEnv(env, observation)
