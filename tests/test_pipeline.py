"""The whole pipeline end to end with tiny budgets, and the ground-truth-action firewall."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ilpo.config import DatasetConfig
from ilpo.data.datasets import Dataset, record_dataset, save_dataset
from ilpo.remapping.evaluate import random_return
from ilpo.running.pipeline import run_pipeline
from ilpo.testing import tiny_run_config
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import MemorySink, read_jsonl


@pytest.mark.parametrize("method", ["ilpo", "ilpo-mp", "guided"])
def test_each_method_runs_end_to_end_on_cartpole(tmp_path: Path, method: str) -> None:
    config = tiny_run_config(method=method, remap={"final_episodes": 3})
    sink = MemorySink()
    summary = run_pipeline(config, tmp_path, sink=sink)
    assert summary.status == "succeeded"
    for name in ("summary.json", "metrics.jsonl", "latent_model.pt", "arn.pt"):
        assert (tmp_path / name).exists()
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["final_return"] == summary.final_return > 0
    assert written["latents"] == 2
    assert written["expert_return"] == pytest.approx(500.0)
    # even this tiny budget imitates: at least 1.5x the random policy's return (measured: 53
    # to 141 against 26.7 on seeds 0-2 of every method), where an agent acting at random
    # averages 22 and three random episodes exceed 40 about once in a hundred
    assert written["random_return"] == pytest.approx(random_return("CartPole-v1", 3))
    assert written["final_return"] > 1.5 * written["random_return"]
    score = (written["final_return"] - written["random_return"]) / (
        written["expert_return"] - written["random_return"]
    )
    assert written["normalized_score"] == pytest.approx(score)
    assert [p["step"] for p in written["return_curve"]] == [0, 30, 60]
    assert isinstance(written["collapse"]["collapsed"], bool)
    rows = read_jsonl(tmp_path / "metrics.jsonl")
    assert any("latent/unique_latents" in r for r in rows)
    assert any("eval/return" in r for r in rows)
    assert ("pretrain/loss_policy" in sink.metric_keys()) == (method != "ilpo")
    assert ("latent/loss_pretrain" in sink.metric_keys()) == (method == "guided")
    assert state_dict_loads(tmp_path / "latent_model.pt")


def state_dict_loads(path: Path) -> bool:
    state = torch.load(path, weights_only=True)
    return "policy_head.weight" in state


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)


def test_training_never_reads_ground_truth_actions(tmp_path: Path, monkeypatch) -> None:
    # Given one recording saved three times: with its actions, shuffled actions, and none
    data = record_dataset(DatasetConfig(env="CartPole-v1", expert="noisy", size=300, seed=5))
    rng = np.random.default_rng(0)
    variants = {
        "true": data.actions,
        "shuffled": rng.permutation(data.actions),
        "none": None,
    }
    outputs = {}
    # and any call of the diagnostics accessor fails loudly, but from the probe's own module
    read = Dataset.ground_truth_actions

    def guarded(self: Dataset) -> np.ndarray | None:
        caller = sys._getframe(1).f_globals["__name__"]
        if caller != "ilpo.diagnostics.probe":
            pytest.fail(f"{caller} read the actions")
        return read(self)

    monkeypatch.setattr(Dataset, "ground_truth_actions", guarded)
    for name, actions in variants.items():
        path = save_dataset(
            Dataset(data.transitions, data.metadata, actions), tmp_path / f"{name}.npz"
        )
        config = tiny_run_config(method="guided", dataset=str(path))
        # When each is trained with the same seed
        summary = run_pipeline(config, tmp_path / name)
        outputs[name] = (summary, _weights(tmp_path / name / "latent_model.pt"))
    # Then the learned weights and the results are identical: the actions had no influence
    ref_summary, ref_weights = outputs["true"]
    # though the probe (on by default) saw them: it scores the runs that have actions
    probed = {name: _probe_keys(tmp_path / name) for name in variants}
    assert probed == {"true": True, "shuffled": True, "none": False}
    for name in ("shuffled", "none"):
        summary, weights = outputs[name]
        assert summary.final_returns == ref_summary.final_returns
        for key, tensor in ref_weights.items():
            assert torch.equal(tensor, weights[key]), (name, key)


def _probe_keys(out: Path) -> bool:
    lines = (out / "metrics.jsonl").read_text().splitlines()
    return any("latent/probe_nmi" in json.loads(line) for line in lines)


def test_latents_auto_uses_the_cluster_count_selection(tmp_path: Path) -> None:
    from ilpo.data.datasets import load_dataset
    from ilpo.data.pixels import prior_points
    from ilpo.diagnostics.kcriteria import DESCRIPTIONS
    from ilpo.diagnostics.selection import AnalysisConfig, choose_latents

    config = tiny_run_config(method="ilpo-mp", latents="auto")
    events: list[str] = []

    class Events(Callback):
        def on_event(self, kind: str, message: str) -> None:
            events.append(message)

    summary = run_pipeline(config, tmp_path, callback=Events())
    assert summary.latents_source == "auto"
    assert summary.latents is not None and 2 <= summary.latents <= 20
    # the k of the default criterion on the run's data, announced with its evidence
    points = prior_points(load_dataset(summary.dataset.path).transitions)
    assert summary.latents == choose_latents(points).k
    criterion = DESCRIPTIONS[AnalysisConfig().criterion]
    assert any(f"|Z| = {summary.latents} by {criterion} (runner-up" in e for e in events), events
    assert summary.cluster_sizes is not None and len(summary.cluster_sizes) == summary.latents
    assert sum(summary.cluster_sizes) == config.dataset_size


def test_repeated_remapping_reports_the_mean_over_independent_runs(tmp_path: Path) -> None:
    config = tiny_run_config(remap={"repeats": 3, "final_episodes": 2})

    class Progress(Callback):
        def __init__(self) -> None:
            self.remap: list[tuple[int, int]] = []
            self.starts: list[str] = []

        def on_phase_start(self, phase: str, total: int) -> None:
            self.starts.append(phase)

        def on_step(self, phase: str, step: int, total: int) -> bool:
            if phase == "remap":
                self.remap.append((step, total))
            return True

    progress = Progress()
    sink = MemorySink()
    summary = run_pipeline(config, tmp_path, sink=sink, callback=progress)
    runs = summary.remap_runs or []
    assert len(runs) == 3 and len({r.seed for r in runs}) == 3
    assert len(summary.final_returns or []) == 6
    assert summary.final_return == pytest.approx(np.mean([r.final_return for r in runs]))
    # one remap phase of 3 x 60 steps for the caller, counted without restarting
    assert progress.starts.count("remap") == 1
    assert progress.remap[-1] == (180, 180)
    assert [s for s, _ in progress.remap] == list(range(1, 181))
    assert [s for s, _ in sink.series("eval/mean_return")] == [0, 30, 60]


def test_initialisation_does_not_depend_on_whether_the_dataset_was_recorded(tmp_path: Path) -> None:
    # Given a fresh data directory: the first run records the dataset (loading the expert
    # builds layers from torch's global RNG), the second reads it from the cache
    config = tiny_run_config(latent={"epochs": 1}, remap={"steps": 1, "eval_every": 1})
    recorded = run_pipeline(config, tmp_path / "first", data_root=tmp_path / "data")
    cached = run_pipeline(config, tmp_path / "second", data_root=tmp_path / "data")
    assert recorded.status == cached.status == "succeeded"
    # Then both end with the same latent model (one epoch from the same start): the seed
    # alone decides the initialisation
    first, second = (
        _weights(tmp_path / "first" / "latent_model.pt"),
        _weights(tmp_path / "second" / "latent_model.pt"),
    )
    for key, tensor in first.items():
        assert torch.equal(tensor, second[key]), key
