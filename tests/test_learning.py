"""Results of learning at small but honest budgets (paper Sec. 5.1).

CartPole learns in seconds and runs by default. MountainCar's collapse (paper Fig. 1b) runs
by default on 2,000 transitions and three seeds trained together (the sweeps' group path);
its contrast with the mode prior needs the full 50,000-transition recording and some epochs:
``scripts/test.sh -m slow``.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from ilpo.running.group import run_group
from ilpo.running.pipeline import run_pipeline
from ilpo.testing import tiny_run_config
from ilpo.training.sinks import MemorySink


def test_ilpo_imitates_the_cartpole_expert_from_10000_transitions(tmp_path: Path) -> None:
    # Given 10,000 state-only transitions of the deterministic expert (return 500)
    config = tiny_run_config(
        dataset_size=10_000,
        latent={"epochs": 5},
        # 300 remapping steps: seed 0 scores 491.4 as with 1,000, seed 1 462.0; the greedy
        # evaluation episodes do not touch training (two curve points, the same returns).
        # 5 final episodes (each up to 500 greedy steps, a large share of this test's CPU):
        # seeds 0-3 average 482.8, 491.6, 413.0, 469.0 over them (no episode of their 10
        # below 320), far above the bar of 300; 150 remapping steps would save no CPU
        remap={"steps": 300, "eval_every": 150, "final_episodes": 5},
        log_every=20,
    )
    # When ILPO learns a latent policy and remaps it with 300 environment steps
    summary = run_pipeline(config, tmp_path)
    # Then it balances the pole far beyond a random policy, without collapse (Sec. 5.1)
    assert summary.random_return is not None and summary.random_return < 40
    assert summary.final_return is not None and summary.final_return >= 300
    assert summary.collapse is not None and summary.collapse.collapsed is False


def test_ilpo_collapses_on_deterministic_mountaincar(tmp_path: Path) -> None:
    """The paper's headline failure at a small budget: 2,000 transitions, 40 epochs (2,520
    latent steps), the default detector (one latent for 500 batches in a row). Measured on
    seeds 0-5 with this budget: all six collapsed and stayed collapsed (first collapse at steps
    66-807 of 2,520), in groups of 6 and of 3 (whose float rounding differs); at 20 epochs one
    seed of three had not. Measured again (2026-12, groups 0-2 and 3-5): first collapses at
    steps 193-1,369, seed 2 one latent only from step ~1,380 on, so 30 epochs (1,890 steps)
    would leave its last 500 batches barely collapsed: 40 is the smallest safe budget."""
    # Given the deterministic MountainCar expert's state-only data
    config = tiny_run_config(
        env="MountainCar-v0",
        method="ilpo",
        dataset_size=2000,
        latent={"epochs": 40},
        remap={"steps": 1, "eval_every": 1, "final_episodes": 1},
        log_every=20,
    )
    seeds = [0, 1, 2]
    sinks = [MemorySink() for _ in seeds]
    # When ILPO learns a latent policy from it with each seed
    summaries = run_group(config, seeds, [tmp_path / str(s) for s in seeds], sinks=sinks)
    # Then every seed collapses to one latent action and is still collapsed at the end
    for seed, summary, sink in zip(seeds, summaries, sinks, strict=True):
        assert summary.latents == 3
        assert summary.collapse is not None, seed
        assert summary.collapse.collapsed is True, (seed, summary.collapse)
        unique = [v for _, v in sink.series("latent/unique_latents")]
        assert len(unique) == 2520 // 20  # 63 batches x 40 epochs, logged every 20
        # the last 500 batches (25 logged windows of 20) all picked one latent of 3
        assert unique[-25:] == [1.0] * 25, seed
        assert summary.collapse.longest_streak >= 500, seed


def _mountaincar(tmp_path: Path, method: str, pretrain_epochs: int) -> tuple[dict, MemorySink]:
    config = tiny_run_config(
        env="MountainCar-v0",
        method=method,
        dataset_size=50_000,
        pretrain={"epochs": pretrain_epochs},
        latent={"epochs": 3},
        remap={"steps": 200, "eval_every": 100, "final_episodes": 1},
        log_every=20,
    )
    sink = MemorySink()
    return run_pipeline(config, tmp_path / method, sink=sink), sink


@pytest.mark.slow
def test_mode_prior_prevents_the_collapse_of_ilpo_on_deterministic_mountaincar(
    tmp_path: Path,
) -> None:
    # Given the deterministic MountainCar expert's data (paper Fig. 1b)
    # When ILPO and ILPO-MP learn from it with the same seed
    ilpo, ilpo_sink = _mountaincar(tmp_path, "ilpo", 0)
    mp, mp_sink = _mountaincar(tmp_path, "ilpo-mp", 20)
    # Then ILPO collapses to one latent action and stays there
    assert ilpo["collapse"]["collapsed"] is True
    ilpo_unique = [v for _, v in ilpo_sink.series("latent/unique_latents")]
    assert statistics.mean(ilpo_unique) < 1.2
    # while the mode prior keeps the latent actions apart
    mp_unique = [v for _, v in mp_sink.series("latent/unique_latents")]
    assert statistics.mean(mp_unique) >= 1.5
    assert mp["collapse"]["collapsed"] is False
