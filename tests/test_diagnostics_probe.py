"""The ground-truth probe: the same scores in both loops, no influence on training, and a
real signal (a policy that learned the modes scores higher than at its start); the lead
script on a constructed metrics.jsonl."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from experiments.collapse_lead import replay
from ilpo.config import CollapseConfig, LatentConfig
from ilpo.data.datasets import Dataset
from ilpo.diagnostics.probe import action_probe
from ilpo.networks.vector import seeded_latent_model
from ilpo.testing import synthetic_dataset
from ilpo.training.callbacks import Callback
from ilpo.training.ensemble import LatentEnsemble, learn_latent_policy_ensemble
from ilpo.training.single import learn_latent_policy
from ilpo.training.sinks import MemorySink

SEEDS = [1, 0]
OBS, Z = 4, 3
LATENT = LatentConfig(epochs=6)
COLLAPSE = CollapseConfig(window=5, probe_every=30, probe_size=200)


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return synthetic_dataset(n=480, obs_dim=OBS, n_modes=Z, noise=0.05)[0]


def _single(dataset: Dataset, seed: int, probe: bool) -> tuple[MemorySink, dict[str, torch.Tensor]]:
    model, sink = seeded_latent_model(seed, OBS, Z).double(), MemorySink()
    learn_latent_policy(
        model, dataset.transitions, LATENT, COLLAPSE, seed=seed, sink=sink, callback=Callback(),
        log_every=10, probe=action_probe(dataset, COLLAPSE.probe_size) if probe else None,
    )  # fmt: skip
    return sink, model.state_dict()


def _probe_points(sink: MemorySink) -> list[tuple[int, float, float]]:
    return [
        (step, m["latent/probe_nmi"], m["latent/probe_purity"])
        for step, m in sink.points
        if "latent/probe_nmi" in m
    ]


def test_probe_scores_alike_in_both_loops_and_never_changes_training(dataset: Dataset) -> None:
    torch.set_num_threads(1)
    singles = [_single(dataset, seed, probe=True) for seed in SEEDS]
    ensemble = LatentEnsemble.from_seeds(SEEDS, OBS, Z).double()
    sinks = [MemorySink() for _ in SEEDS]
    learn_latent_policy_ensemble(
        ensemble, dataset.transitions, LATENT, COLLAPSE, seeds=SEEDS, sinks=sinks,
        callbacks=[Callback()] * 2, log_every=10, probe=action_probe(dataset, COLLAPSE.probe_size),
    )  # fmt: skip
    for (single, _), member in zip(singles, sinks, strict=True):
        expected, got = _probe_points(single), _probe_points(member)
        # one score every 30 steps (at the windows ending at 30, 60, ...) and the last step
        assert [s for s, _, _ in expected] == [30, 60, 90] and len(got) == len(expected)
        np.testing.assert_allclose(np.array(got), np.array(expected), rtol=1e-9)
    # the probe only reads the model: the weights are those of a run without it
    _, without = _single(dataset, SEEDS[0], probe=False)
    for key, tensor in singles[0][1].items():
        assert torch.equal(tensor, without[key]), key
    # and the probe measures something: the synthetic modes are the actions
    nmi = [v for _, v, _ in _probe_points(singles[0][0])]
    assert max(nmi) > 0.3


def test_no_probe_without_actions() -> None:
    dataset = synthetic_dataset(n=100, with_actions=False)[0]
    assert action_probe(dataset, 50) is None
    assert action_probe(synthetic_dataset(n=100)[0], 0) is None


def test_collapse_lead_on_a_constructed_run(tmp_path: Path) -> None:
    # windows every 10 steps, |Z| = 2: uniform usage until step 100, then only z = 0; the
    # unique-latent detector flags at step 160
    rows = []
    for step in range(10, 210, 10):
        collapsed = step > 100
        usage = [1.0, 0.0] if collapsed else [0.5, 0.5]
        rows.append(
            {
                "step": step,
                "latent/loss_min": 0.1,
                "latent/usage/0": usage[0],
                "latent/usage/1": usage[1],
                "latent/min_wins/0": usage[0],
                "latent/min_wins/1": usage[1],
                "latent/collapsed": float(step >= 160),
            }
        )
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    config = CollapseConfig(patience=2, warmup=0, dead_after=30)
    lead = replay(path, config)
    assert lead.unique_flag == 160 and lead.n_latents == 2
    # one latent in use (exp(H) = 1 <= 1.5) from the window at 110: flagged at 120
    assert lead.first_flag["perplexity"] == 120 and lead.lead("perplexity") == 40
    # z = 1 last chosen at step 100: dead (idle >= 30) at 130, flagged 2 windows later (140)
    assert lead.first_flag["dead_latents"] == 140 and lead.lead("dead_latents") == 20
    assert "dead_latents" in lead.derived and lead.first_flag["mutual_information"] is None
