"""The paper's environments, their stochastic variants, and checks that an id can be trained.

ILPO needs discrete actions and vector (or image) observations. The paper's tasks are the
classic-control ones plus LunarLander and a two-player Pong (``ilpo.environments.pong``). The
stochastic
variants (paper A.1, Sec. 6.5) put uniform noise on the force or torque an action applies
(MountainCar, CartPole, Acrobot, Pong's paddle speed), or switch on LunarLander's own random
wind and turbulence.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import gymnasium as gym
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

if TYPE_CHECKING:
    from ilpo.environments.observation import ObservationMap


@dataclass(frozen=True)
class EnvInfo:
    """What the studio knows about a trainable environment."""

    env_id: str
    n_actions: int
    obs_shape: tuple[int, ...]
    expert: str | None
    """Key of the shipped expert that plays it (stochastic variants share the base expert)."""
    description: str

    @property
    def pixels(self) -> bool:
        return len(self.obs_shape) == 3


class ForceNoise(gym.Wrapper):
    """Scales the force (or adds torque noise) of each step by a uniform random factor.

    ``attribute`` names the float on the unwrapped env that an action's effect is computed from
    (``force`` for MountainCar, ``force_mag`` for CartPole). The noise comes from the env's own
    ``np_random`` so that ``reset(seed=...)`` makes an episode reproducible.
    """

    def __init__(self, env: gym.Env, attribute: str, scale: float) -> None:
        super().__init__(env)
        self.attribute = attribute
        self.scale = scale
        self.base_value = float(getattr(env.unwrapped, attribute))

    def step(self, action):
        factor = 1.0 + self.env.unwrapped.np_random.uniform(-self.scale, self.scale)
        setattr(self.env.unwrapped, self.attribute, self.base_value * factor)
        return self.env.step(action)


def _mountaincar_stochastic(**kwargs) -> gym.Env:
    return ForceNoise(gym.make("MountainCar-v0", **kwargs), "force", 0.5)


def _cartpole_stochastic(**kwargs) -> gym.Env:
    return ForceNoise(gym.make("CartPole-v1", **kwargs), "force_mag", 0.5)


def _acrobot_stochastic(**kwargs) -> gym.Env:
    env = gym.make("Acrobot-v1", **kwargs)
    acrobot = env.unwrapped
    assert isinstance(acrobot, AcrobotEnv)
    acrobot.torque_noise_max = 0.5  # Acrobot's own uniform torque noise, off by default
    return env


def _lunarlander_stochastic(**kwargs) -> gym.Env:
    # LunarLander's own random wind and turbulence (off by default), drawn from the env's
    # np_random: a random lateral force and torque on the lander at every step.
    return gym.make(
        "LunarLander-v3", enable_wind=True, wind_power=10.0, turbulence_power=1.0, **kwargs
    )


def _pong_stochastic(**kwargs) -> gym.Env:
    from ilpo.environments import pong

    env = pong.PongEnv(paddle_noise=0.5, **kwargs)
    return gym.wrappers.TimeLimit(env, max_episode_steps=pong.MAX_EPISODE_STEPS)


_STOCHASTIC = {
    "ilpo/MountainCarStochastic-v0": (_mountaincar_stochastic, "MountainCar-v0"),
    "ilpo/CartPoleStochastic-v1": (_cartpole_stochastic, "CartPole-v1"),
    "ilpo/AcrobotStochastic-v1": (_acrobot_stochastic, "Acrobot-v1"),
    "ilpo/LunarLanderStochastic-v3": (_lunarlander_stochastic, "LunarLander-v3"),
    "ilpo/PongStochastic-v0": (_pong_stochastic, "ilpo/Pong-v0"),
}

#: Registered by ``ilpo.environments.wimblepong`` itself: the stochastic variant and its base.
_WIMBLEPONG_STOCHASTIC = {"ilpo/WimblepongStochastic-v0": "ilpo/Wimblepong-v0"}

_DESCRIPTIONS = {
    "CartPole-v1": "Balance a pole on a cart; 2 actions, solved at 500.",
    "MountainCar-v0": "Drive an underpowered car up a hill; 3 actions, sparse -1 per step.",
    "Acrobot-v1": "Swing a two-link arm above a line; 3 torques.",
    "LunarLander-v3": "Land between the flags; 4 engines (stochastic by default).",
    "ilpo/MountainCarStochastic-v0": "MountainCar with +-50% uniform force noise (Sec. 6.5).",
    "ilpo/CartPoleStochastic-v1": "CartPole with +-50% uniform noise on the push force.",
    "ilpo/AcrobotStochastic-v1": "Acrobot with uniform torque noise of +-0.5.",
    "ilpo/LunarLanderStochastic-v3": "LunarLander with random wind (10) and turbulence (1).",
    "ilpo/PongStochastic-v0": "Pong with +-50% uniform noise on the own paddle's speed.",
    "ilpo/Pong-v0": (
        "Our own two-player Pong variant (not the paper's: a taller paddle, a slower opponent, "
        "a constant ball speed) from a 6-value vector."
    ),
    "ilpo/PongPixels-v0": "Our Pong variant from 64x64 grey pixels (previous and current frame).",
    "ilpo/Wimblepong-v0": (
        "The paper's two-player Pong (Wimblepong rules) from a 6-value vector against the "
        "scripted opponent; no step limit."
    ),
    "ilpo/WimblepongPixels-v0": (
        "The paper's Pong from pixels: its 200x200 frame as 64x64 grey (previous and current)."
    ),
    "ilpo/WimblepongStochastic-v0": "The paper's Pong with +-50% noise on the own paddle's speed.",
}

#: Environments with a shipped expert, in the order the UI lists them.
PAPER_ENVS: tuple[str, ...] = (
    "CartPole-v1",
    "MountainCar-v0",
    "Acrobot-v1",
    "LunarLander-v3",
    "ilpo/Pong-v0",
    "ilpo/Wimblepong-v0",
    *_STOCHASTIC,
    *_WIMBLEPONG_STOCHASTIC,
    "ilpo/PongPixels-v0",
    "ilpo/WimblepongPixels-v0",
)

#: Image environments with an image latent model (``ilpo.networks.pixel``) and rendered datasets
#: (``ilpo.data.pixels``): the vector twin whose recordings are drawn as their frames.
PIXEL_ENVS: dict[str, str] = {
    "ilpo/PongPixels-v0": "ilpo/Pong-v0",
    "ilpo/WimblepongPixels-v0": "ilpo/Wimblepong-v0",
}


def register_envs() -> None:
    """Registers the studio's own environments with gymnasium (idempotent)."""
    for env_id, (entry, _) in _STOCHASTIC.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)
    from ilpo.environments import pong, wimblepong

    pong.register()
    wimblepong.register()


register_envs()


def expert_key(env_id: str) -> str | None:
    """The shipped expert for an environment, or None."""
    if env_id in _STOCHASTIC:
        return _STOCHASTIC[env_id][1]
    if env_id in _WIMBLEPONG_STOCHASTIC:
        return _WIMBLEPONG_STOCHASTIC[env_id]
    if env_id in PIXEL_ENVS:
        return PIXEL_ENVS[env_id]  # pixel Pong is recorded from the vector expert, rendered
    if env_id in PAPER_ENVS:
        return env_id
    return None


@lru_cache(maxsize=128)
def env_info(env_id: str) -> EnvInfo:
    """Spaces and metadata of an environment; raises ValueError with a clear message."""
    if not isinstance(env_id, str) or not env_id.strip():
        raise ValueError("environment id is empty")
    if env_id not in gym.registry:
        known = ", ".join(PAPER_ENVS)
        raise ValueError(f"unknown environment {env_id!r}; the studio knows {known}")
    try:
        env = gym.make(env_id)
    except Exception as exc:  # a registered env whose dependencies are missing, say
        raise ValueError(f"environment {env_id!r} cannot be created: {exc}") from exc
    try:
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise ValueError(
                f"environment {env_id!r} has {type(env.action_space).__name__} actions; "
                "ILPO needs a discrete action space"
            )
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise ValueError(
                f"environment {env_id!r} has {type(env.observation_space).__name__} "
                "observations; ILPO needs vector or image (Box) observations"
            )
        return EnvInfo(
            env_id=env_id,
            n_actions=int(env.action_space.n),
            obs_shape=tuple(int(d) for d in env.observation_space.shape),
            expert=expert_key(env_id),
            description=_DESCRIPTIONS.get(env_id, ""),
        )
    finally:
        env.close()


def check_env_id(env_id: str, pixels: bool = True) -> EnvInfo:
    """Validates an id for training; the message names the problem.

    Image environments train only where the studio has their image model and rendered
    datasets (``PIXEL_ENVS``); ``pixels=False`` (recording with or training an expert, which
    act on vector states) refuses them all.
    """
    info = env_info(env_id)
    if info.pixels and (not pixels or env_id not in PIXEL_ENVS):
        where = (
            f"recording and expert training use vector states only: use {PIXEL_ENVS[env_id]} "
            "(a pixel run renders its recording)"
            if env_id in PIXEL_ENVS
            else f"images train only in {', '.join(PIXEL_ENVS)}, which have an image model"
        )
        raise ValueError(f"environment {env_id!r} has image observations {info.obs_shape}; {where}")
    return info


def vector_twin(env_id: str) -> str:
    """The vector environment playing the same game (the env itself for vector envs)."""
    return PIXEL_ENVS.get(env_id, env_id)


def make_env(
    env_id: str, seed: int | None = None, observation: ObservationMap | None = None
) -> gym.Env:
    """Creates an environment, seeding its action space for reproducible random actions.

    ``observation``: the run's observation map (``ilpo.environments.observation``), applied to
    everything it observes; None for raw observations."""
    env = gym.make(env_id)
    if seed is not None:
        env.action_space.seed(seed)
    if observation is not None:
        from ilpo.environments.observation import ObservedEnv

        env = ObservedEnv(env, observation)
    return env


def paper_env_infos() -> list[EnvInfo]:
    return [env_info(env_id) for env_id in PAPER_ENVS]
