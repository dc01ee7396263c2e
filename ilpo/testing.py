"""Test helpers that ship with the package: tiny configs and synthetic data with known modes."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ilpo.config import RunConfig
from ilpo.data.datasets import Dataset, DatasetMetadata, Transitions
from ilpo.networks.vector import LatentModel, Weights
from ilpo.summary import CollapseVerdict
from ilpo.sweeps.aggregation import MemberRecord, SweepSummary, aggregate
from ilpo.sweeps.config import SweepConfig

TINY_BUDGETS: dict[str, Any] = {
    "dataset_size": 400,
    "pretrain": {"epochs": 1},
    "latent": {"epochs": 1},
    "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
    "log_every": 5,
}


def tiny_run_config(**overrides: Any) -> RunConfig:
    """A CartPole run that finishes in a few seconds."""
    values: dict[str, Any] = {"env": "CartPole-v1", "method": "ilpo", "seed": 0, **TINY_BUDGETS}
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(values.get(key), dict):
            values[key] = {**values[key], **value}
        else:
            values[key] = value
    return RunConfig.model_validate(values)


#: Pixel Pong in a few seconds: the image model is ~80x slower per step than the vector one
#: on a CPU, so two batches of latent learning and 20 remapping steps.
TINY_PIXEL_BUDGETS: dict[str, Any] = {
    "env": "ilpo/PongPixels-v0",
    "dataset_size": 64,
    "latents": 3,
    "pretrain": {"epochs": 1, "batch_size": 32},
    "latent": {"epochs": 1, "batch_size": 32},
    "remap": {"steps": 20, "batch_size": 8, "eval_every": 20, "final_episodes": 1},
    "log_every": 1,
}


def tiny_pixel_run_config(**overrides: Any) -> RunConfig:
    """A pixel Pong run of the whole pipeline with tiny budgets."""
    return tiny_run_config(**{**TINY_PIXEL_BUDGETS, **overrides})


def synthetic_dataset(
    n: int = 600,
    obs_dim: int = 3,
    n_modes: int = 3,
    noise: float = 0.01,
    seed: int = 0,
    with_actions: bool = True,
) -> tuple[Dataset, np.ndarray]:
    """Transitions whose deltas fall in ``n_modes`` well separated modes (one per action).

    As with a deterministic expert, the mode is a function of the state (slices of its first
    coordinate), so a latent policy can learn it. Returns the dataset and each mode.
    """
    rng = np.random.default_rng(seed)
    if n_modes <= obs_dim:
        centres = np.eye(n_modes, obs_dim)
    else:
        centres = rng.normal(size=(n_modes, obs_dim))
    states = rng.normal(size=(n, obs_dim)).astype(np.float32)
    edges = np.quantile(states[:, 0], np.linspace(0, 1, n_modes + 1)[1:-1])
    modes = np.digitize(states[:, 0], edges)
    deltas = centres[modes] + noise * rng.normal(size=(n, obs_dim))
    next_states = (states + deltas).astype(np.float32)
    episodes = (np.arange(n) // 50).astype(np.int32)
    meta = DatasetMetadata(
        env_id=None,
        size=n,
        obs_shape=(obs_dim,),
        n_episodes=int(episodes[-1]) + 1,
        has_actions=with_actions,
        n_actions=n_modes,
        source="synthetic",
    )
    actions = modes.astype(np.int64) if with_actions else None
    return Dataset(Transitions(states, next_states, episodes), meta, actions), modes


class FixedDynamicsModel(LatentModel):
    """A latent model whose G predicts one fixed delta per latent action, whatever the state."""

    def __init__(self, deltas: np.ndarray) -> None:
        n_latents, obs_dim = deltas.shape
        super().__init__(obs_dim, n_latents)
        self.fixed = torch.as_tensor(deltas, dtype=torch.float32)

    def predict_deltas(self, code: torch.Tensor, weights: Weights | None = None) -> torch.Tensor:
        return self.fixed.expand(code.shape[0], -1, -1)


def collapse(collapsed: bool) -> CollapseVerdict:
    """A collapse verdict that is collapsed or healthy, and nothing more."""
    return CollapseVerdict(
        state="collapsed" if collapsed else "healthy",
        collapsed=collapsed,
        ever_collapsed=collapsed,
        collapsed_fraction=0.9 if collapsed else 0.0,
        flagged_fraction=0.9 if collapsed else 0.0,
        longest_streak=100 if collapsed else 0,
        final_unique_latents=1 if collapsed else 3,
        mean_unique_latents_end=1.0 if collapsed else 3.0,
        steps=1000,
        threshold=1,
        window=500,
        verdict="test",
    )


def summary_of(
    config: SweepConfig,
    finals: dict[str, list[float]],
    collapsed: dict[str, int] | None = None,
    expert: float = -110.0,
    random: float = -200.0,
) -> SweepSummary:
    """A sweep whose group ``key`` finished with these final returns (one per seed, each its
    remaps' mean); the first ``collapsed[key]`` seeds collapsed. Groups not named did not
    run. For tests of what reads sweeps: checks, claims, reports."""
    members = []
    for group in config.groups():
        for i, value in enumerate(finals.get(group.key, [])):
            members.append(
                MemberRecord(
                    group=group.key,
                    method=group.method,
                    expert=group.expert.label,
                    seed=i,
                    status="succeeded",
                    latents=3,
                    final_return=value,
                    final_returns=[value],
                    expert_return=expert,
                    random_return=random,
                    normalized_score=(value - random) / (expert - random),
                    collapse=collapse(i < (collapsed or {}).get(group.key, 0)),
                )
            )
    return aggregate(config, members)
