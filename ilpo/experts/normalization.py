"""Which observation space a run may use, and its ``ObservationMap``: the expert's own
VecNormalize statistics (read from its shipped JSON, no torch) or the dataset's (see
``ilpo.environments.observation`` for the spaces and the map itself)."""

from __future__ import annotations

import json

import numpy as np

from ilpo.environments.observation import (
    OBSERVATION_SPACES,
    VECNORMALIZE_EPSILON,
    ObservationMap,
)
from ilpo.environments.registry import env_info, expert_key
from ilpo.experts import expert_paths


def expert_statistics(env_id: str) -> tuple[list[float], list[float], float] | None:
    """(mean, var, clip_obs) of the shipped expert's VecNormalize, or None if it has none.

    Reads the expert's JSON only (no torch)."""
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
