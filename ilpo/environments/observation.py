"""The observation space of a run: one affine map applied to every state the run's models see.

The paper's experts were trained with the RL Zoo's settings, which wrap MountainCar and Acrobot
in ``VecNormalize``: data recorded through that wrapper are normalised states (reference notes,
section 2). A run's ``observation`` setting (``ilpo.config.RunConfig``) picks the space:

- ``raw``: the environment's own observations (no map);
- ``expert``: the expert's own VecNormalize statistics, frozen: (s - mean) / sqrt(var + 1e-8),
  clipped to +-clip_obs, as SB3 applies them; refused for experts trained without them;
- ``standardized``: the dataset's per-dimension mean and standard deviation (a constant
  dimension is left centred, not divided).

The map is one ``ObservationMap``. ``observe_dataset`` applies it to the recorded states and next
states (recordings stay raw on disk; the expert acts on raw states through its own
normalisation); ``ObservedEnv`` and ``ObservedVectorEnv`` apply the same ``ObservationMap.apply``
to every observation an environment returns (``make_env`` / ``make_vector_env`` take it), so
the dataset, the latent model, the ARN and every evaluation see one space.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, get_args

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from ilpo.config import ObservationSpace

if TYPE_CHECKING:
    from ilpo.data.datasets import Transitions

OBSERVATION_SPACES: tuple[str, ...] = get_args(ObservationSpace)
VECNORMALIZE_EPSILON = 1e-8


@dataclass(frozen=True)
class ObservationMap:
    """obs -> clip((obs - mean) / scale, -clip, clip), in float32 (``clip`` None: no clipping)."""

    space: str
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    clip: float | None = None

    def apply(self, obs: np.ndarray) -> np.ndarray:
        """The map of one observation or of rows of them (the last axis is the state)."""
        mean = np.asarray(self.mean, dtype=np.float64)
        scale = np.asarray(self.scale, dtype=np.float64)
        out = (np.asarray(obs, dtype=np.float64) - mean) / scale
        if self.clip is not None:
            out = np.clip(out, -self.clip, self.clip)
        return out.astype(np.float32)

    def box(self, space: gym.spaces.Box) -> gym.spaces.Box:
        """The observation space after the map."""
        bound = np.float32(self.clip) if self.clip is not None else np.inf
        return gym.spaces.Box(-bound, bound, space.shape, np.float32)


def expert_statistics(env_id: str) -> tuple[list[float], list[float], float] | None:
    """(mean, var, clip_obs) of the shipped expert's VecNormalize, or None if it has none.

    Reads the expert's JSON only (no torch)."""
    from ilpo.environments.registry import expert_key
    from ilpo.experts import expert_paths

    key = expert_key(env_id)
    if key is None:
        return None
    _, meta_path = expert_paths(key)
    if not meta_path.exists():
        return None
    meta = json.loads(meta_path.read_text())
    if meta.get("obs_mean") is None or meta.get("obs_var") is None:
        return None
    return list(meta["obs_mean"]), list(meta["obs_var"]), float(meta.get("clip_obs", 10.0))


def check_observation_space(space: str, env_id: str) -> None:
    """Raises ValueError (one line) where ``space`` cannot be used with ``env_id``."""
    from ilpo.environments.registry import env_info, expert_key

    if space not in OBSERVATION_SPACES:
        raise ValueError(
            f"unknown observation space {space!r}; one of {', '.join(OBSERVATION_SPACES)}"
        )
    if space == "raw":
        return
    if env_info(env_id).pixels:
        raise ValueError(f"observation {space!r}: image environments ({env_id}) observe raw pixels")
    if space == "expert" and expert_statistics(env_id) is None:
        raise ValueError(
            f"observation 'expert': the expert of {env_id} ({expert_key(env_id) or 'none'}) was "
            "trained without VecNormalize and has no observation statistics; use 'raw' or "
            "'standardized'"
        )


def observation_map(
    space: str, env_id: str, states: np.ndarray | None = None
) -> ObservationMap | None:
    """The map of ``space`` (None for ``raw``); ``standardized`` needs the dataset's states."""
    check_observation_space(space, env_id)
    if space == "raw":
        return None
    if space == "expert":
        stats = expert_statistics(env_id)
        assert stats is not None  # checked above
        mean, var, clip = stats
        scale = np.sqrt(np.asarray(var, dtype=np.float64) + VECNORMALIZE_EPSILON)
        return ObservationMap("expert", tuple(mean), tuple(float(s) for s in scale), clip)
    if states is None:
        raise ValueError("observation 'standardized' needs the dataset's states")
    flat = np.asarray(states, dtype=np.float64).reshape(len(states), -1)
    std = flat.std(axis=0)
    std = np.where(std > 0, std, 1.0)  # a constant dimension: centred only
    return ObservationMap(
        "standardized", tuple(float(m) for m in flat.mean(axis=0)), tuple(float(s) for s in std)
    )


class ObservedEnv(gym.ObservationWrapper):
    """An environment whose observations pass through an ``ObservationMap``."""

    def __init__(self, env: gym.Env, obs_map: ObservationMap) -> None:
        super().__init__(env)
        self.obs_map = obs_map
        assert isinstance(env.observation_space, gym.spaces.Box)
        self.observation_space = obs_map.box(env.observation_space)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.obs_map.apply(observation)


class ObservedVectorEnv(VectorWrapper):
    """A vector environment whose observations, final ones included, pass through the map."""

    def __init__(self, env: VectorEnv, obs_map: ObservationMap) -> None:
        super().__init__(env)
        self.obs_map = obs_map
        self.single_observation_space = obs_map.box(env.single_observation_space)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, env.num_envs
        )

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return self.obs_map.apply(obs), info

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        if "final_obs" in info:
            final = info["final_obs"].copy()
            for i in np.flatnonzero(info["_final_obs"]):
                final[i] = self.obs_map.apply(final[i])
            info = {**info, "final_obs": final}
        return self.obs_map.apply(obs), rewards, terminated, truncated, info


def observe_transitions(transitions: Transitions, obs_map: ObservationMap | None) -> Transitions:
    """Recorded transitions in the run's space: states and next states through the one map
    (unchanged for ``raw``)."""
    if obs_map is None:
        return transitions
    return replace(
        transitions,
        states=obs_map.apply(transitions.states),
        next_states=obs_map.apply(transitions.next_states),
    )
