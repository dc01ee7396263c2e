"""The observation space of a run: one affine map applied to every state the run's models see.

The paper's experts were trained with the RL Zoo's settings, which wrap MountainCar and Acrobot
in ``VecNormalize``: data recorded through that wrapper are normalised states (reference notes,
section 2). A run's ``observation`` setting (``ilpo.config.RunConfig``) picks the space:

- ``raw``: the environment's own observations (no map);
- ``expert``: the expert's own VecNormalize statistics, frozen: (s - mean) / sqrt(var + 1e-8),
  clipped to +-clip_obs, as SB3 applies them; refused for experts trained without them;
- ``standardized``: the dataset's per-dimension mean and standard deviation (a constant
  dimension is left centred, not divided).

The map is one ``ObservationMap`` (built by ``ilpo.experts.normalization.observation_map``,
which knows the experts' statistics). ``ilpo.data.datasets.observe_transitions`` applies it
to the recorded states and next states (recordings stay raw on disk; the expert acts on raw
states through its own normalisation); ``ObservedEnv`` and ``ObservedVectorEnv`` apply the
same ``ObservationMap.apply`` to every observation an environment returns (``make_env`` /
``make_vector_env`` take it), so the dataset, the latent model, the ARN and every evaluation
see one space.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, get_args

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

ObservationSpace = Literal["raw", "expert", "standardized"]
"""The names of a run's observation setting (``RunConfig.observation``)."""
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
        assert isinstance(env.single_observation_space, gym.spaces.Box)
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
