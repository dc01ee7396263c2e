"""The empirical choice of k: a short ILPO-MP sweep over candidate k, scored by the return.

Unlike the action-free criteria of ``ilpo.diagnostics.kcriteria`` (transitions only, seconds),
this **interacts with the environment**: every candidate k trains ILPO-MP at small budgets and
remaps its latent policy in the environment (the remapping of ILPO already acts there, Sec. 3),
and the k of the best mean final return wins. It costs a sweep (minutes to hours) and scores
k at the short budgets it ran with, which need not rank k as the full budgets do.

    ilpo choose-k --env LunarLander-v3 --candidates 4,8,12 --out runs/choose-k
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator

from ilpo.config import ExpertKind, FrozenConfig
from ilpo.diagnostics.kcriteria import KChoice, choice_from_scores
from ilpo.sweeps.runner import ExpertSpec, SweepConfig, SweepSummary, run_sweep

#: Mean returns within this fraction of (expert - random) of each other count as flat.
EMPIRICAL_FLAT = 0.05


class EmpiricalKConfig(FrozenConfig):
    """``ilpo choose-k``: pick |Z| by short ILPO-MP runs (uses the environment)."""

    env: str = "CartPole-v1"
    """Gymnasium environment id: the remapping and evaluation act in it."""
    expert: ExpertKind = "deterministic"
    """Kind of expert demonstrations."""
    noise: Annotated[float, Field(ge=0, le=1)] = 0.2
    """Random-action probability of the noisy expert."""
    candidates: Annotated[list[Annotated[int, Field(ge=2, le=256)]], Field(min_length=2)] = Field(
        default_factory=lambda: [2, 4, 8, 12]
    )
    """Candidate numbers of latent actions (comma-separated on the command line)."""
    seeds: Annotated[int, Field(ge=1, le=100)] = 1
    """Training seeds per candidate."""
    remaps: Annotated[int, Field(ge=1, le=100)] = 3
    """Remappings per latent policy (each interacts with the environment)."""
    latent_epochs: Annotated[int, Field(ge=1, le=1000)] = 3
    """Latent-policy epochs per run (the paper: 50)."""
    pretrain_epochs: Annotated[int, Field(ge=1, le=1000)] = 2
    """Pre-training epochs per run (the paper: 20)."""
    dataset_size: Annotated[int, Field(ge=1, le=10_000_000)] = 50_000
    """Transitions recorded from the expert."""
    workers: Annotated[int, Field(ge=1, le=64)] = 1
    """Worker processes of the sweep."""

    @field_validator("candidates", mode="before")
    @classmethod
    def _parse(cls, value: Any) -> Any:
        if isinstance(value, str):
            try:
                return [int(v) for v in value.replace(" ", "").split(",") if v]
            except ValueError:
                raise ValueError("write the candidates as integers, e.g. 2,4,8") from None
        return value

    @field_validator("candidates")
    @classmethod
    def _unique(cls, value: list[int]) -> list[int]:
        return sorted(set(value))

    def sweep_config(self) -> SweepConfig:
        expert = self.expert if self.expert == "deterministic" else f"noisy:{self.noise:g}"
        return SweepConfig(
            name=f"choose k: ILPO-MP, {self.env} {self.expert}, k in {self.candidates}",
            env=self.env,
            methods=["ilpo-mp"],
            experts=[ExpertSpec.model_validate(expert)],
            seeds=self.seeds,
            remaps=self.remaps,
            latents={"ilpo-mp": list(self.candidates)},
            run={
                "latent": {"epochs": self.latent_epochs},
                "pretrain": {"epochs": self.pretrain_epochs},
                "dataset_size": self.dataset_size,
            },
        )


def choice_from_sweep(summary: SweepSummary, criterion: str = "empirical") -> KChoice:
    """The k of the best mean final return among the sweep's finished ILPO-MP groups.

    Flat when the means differ by less than ``EMPIRICAL_FLAT`` of (expert - random)."""
    points: list[tuple[int, float]] = []
    refs: list[float] = []
    for g in summary.groups:
        if g.method != "ilpo-mp" or g.final_return is None or len(g.latents) != 1:
            continue
        points.append((g.latents[0], g.final_return.mean))
        if g.expert_return is not None and g.random_return is not None:
            refs.append(g.expert_return - g.random_return)
    if len(points) < 2:
        raise ValueError("the empirical choice needs at least two finished candidates")
    points.sort()
    ks, means = [k for k, _ in points], [m for _, m in points]
    scale = float(np.mean(refs)) if refs else float(np.ptp(means)) or 1.0
    return choice_from_scores(criterion, ks, means, "higher", EMPIRICAL_FLAT * abs(scale))


def empirical_choice(
    config: EmpiricalKConfig, out_dir: str | Path, data_root: Path | None = None
) -> tuple[KChoice, SweepSummary]:
    """Runs (or resumes) the sweep of ``config`` in ``out_dir`` and picks k from it."""
    summary = run_sweep(config.sweep_config(), out_dir, workers=config.workers, data_root=data_root)
    return choice_from_sweep(summary), summary
