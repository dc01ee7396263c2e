"""The ensemble trains each seed as the single-run loops of ilpo.training.single would,
independently."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ilpo import native
from ilpo.config import CollapseConfig, LatentConfig, PretrainConfig
from ilpo.networks.vector import LatentModel, seeded_latent_model
from ilpo.testing import synthetic_dataset
from ilpo.training.callbacks import Callback
from ilpo.training.ensemble import (
    LatentEnsemble,
    learn_latent_policy_ensemble,
    pretrain_ensemble,
    resolve_device,
)
from ilpo.training.single import learn_latent_policy, pretrain
from ilpo.training.sinks import MemorySink, NullSink

SEEDS = [3, 0]  # not in order: member i is seeds[i], whatever the order
OBS, Z = 4, 3
# 480 transitions, batch 32: 15 steps per epoch; 8 epochs = 120 steps, 10 windows of 12;
# pre-training 45 steps
LATENT = LatentConfig(epochs=8)
PRETRAIN = PretrainConfig(epochs=3)
COLLAPSE = CollapseConfig(window=5)
LOG_EVERY = 12
# The comparison runs in float64: batched and single matrix products round differently, and
# in float32 that noise (1e-7) can flip a near-tie of Eq. 5's argmin or of Adam's normalised
# step of an element with a near-zero gradient, after which the two runs legitimately part.
# In float64 the noise is 1e-16, so the metrics and weights must agree far more tightly.
DTYPE = torch.float64
RTOL, ATOL = 1e-8, 1e-10


@pytest.fixture(autouse=True)
def _one_thread():
    # As the pipeline runs (RunConfig.threads): small matrices, one thread is fastest.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def data():
    dataset, modes = synthetic_dataset(n=480, obs_dim=OBS, n_modes=Z, noise=0.05)
    return dataset.transitions, modes


def assert_same_points(single: MemorySink, member: MemorySink) -> None:
    """Same steps, same metric names in the same order, values to float tolerance."""
    assert [s for s, _ in single.points] == [s for s, _ in member.points]
    for (step, a), (_, b) in zip(single.points, member.points, strict=True):
        assert list(a) == list(b), step
        np.testing.assert_allclose(list(b.values()), list(a.values()), rtol=RTOL, atol=ATOL)


def assert_same_weights(model: LatentModel, member: LatentModel) -> None:
    expected, got = model.state_dict(), member.state_dict()
    assert list(expected) == list(got)
    for key, tensor in expected.items():
        assert got[key].shape == tensor.shape and got[key].is_contiguous()
        assert got[key].dtype == tensor.dtype
        torch.testing.assert_close(got[key], tensor, rtol=RTOL, atol=ATOL)


def test_members_start_bit_identical_to_the_single_runs_models() -> None:
    ensemble = LatentEnsemble.from_seeds(SEEDS, OBS, Z)
    for i, seed in enumerate(SEEDS):
        expected = seeded_latent_model(seed, OBS, Z).state_dict()
        for key, tensor in ensemble.member(i).state_dict().items():
            assert torch.equal(tensor, expected[key]), key
    # member() leaves torch's global RNG alone
    torch.manual_seed(5)
    before = torch.rand(1)
    torch.manual_seed(5)
    ensemble.member(0)
    assert torch.equal(torch.rand(1), before)


@pytest.mark.parametrize(
    "method",
    [
        "ilpo",  # plain latent learning
        # pre-training, then plain latent learning: each part is what one default case
        # checks (the pre-training and its hand-over in "guided", the latent phase in "ilpo")
        pytest.param("ilpo-mp", marks=pytest.mark.slow),
        "guided",  # pre-training, then latent learning with Eq. 10's guidance term
    ],
)
def test_each_member_trains_as_the_single_run_with_its_seed(data, method: str) -> None:
    transitions, labels = data
    # Given the single runs of each seed, pre-trained first for the mode-prior methods
    singles, single_sinks = [], []
    for seed in SEEDS:
        model, sink = seeded_latent_model(seed, OBS, Z).to(DTYPE), MemorySink()
        if method != "ilpo":
            pretrain(
                model, transitions, labels, PRETRAIN, seed=seed, sink=sink, callback=Callback(),
                log_every=LOG_EVERY,
            )  # fmt: skip
        learn_latent_policy(
            model, transitions, LATENT, COLLAPSE, seed=seed, sink=sink, callback=Callback(),
            log_every=LOG_EVERY, guidance_labels=labels if method == "guided" else None,
        )  # fmt: skip
        singles.append(model)
        single_sinks.append(sink)
    # When the same seeds train as one ensemble
    ensemble = LatentEnsemble.from_seeds(SEEDS, OBS, Z).to(DTYPE)
    sinks = [MemorySink() for _ in SEEDS]
    common = {"seeds": SEEDS, "sinks": sinks, "callbacks": [Callback()] * len(SEEDS)}
    if method != "ilpo":
        pretrain_ensemble(ensemble, transitions, labels, PRETRAIN, log_every=LOG_EVERY, **common)
    outcomes = learn_latent_policy_ensemble(
        ensemble, transitions, LATENT, COLLAPSE, log_every=LOG_EVERY,
        guidance_labels=labels if method == "guided" else None, **common,
    )  # fmt: skip
    # Then every member's metric stream and final weights are the single run's
    for i in range(len(SEEDS)):
        assert_same_points(single_sinks[i], sinks[i])
        assert_same_weights(singles[i], ensemble.member(i))
        assert outcomes[i].stopped is None and outcomes[i].detector is not None
    keys = sinks[0].metric_keys()
    assert {"latent/unique_latents", "latent/usage/2", "latent/min_wins/0"} <= keys
    assert ("latent/loss_pretrain" in keys) == (method == "guided")
    assert ("pretrain/label_accuracy" in keys) == (method != "ilpo")


@pytest.mark.parametrize("native_on", [True, False])  # ilpo.native's loops, torch's products
def test_in_float32_each_member_trains_as_the_single_run_to_float32_rounding(
    data, native_on: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The float64 test above takes torch's path; ilpo.native's compiled forward and backward
    are float32 only: the same comparison there, at float32's tolerance (120 steps of ILPO;
    with guidance, seed 3 parts at a near tie after a few dozen steps, on either path)."""
    monkeypatch.setenv("ILPO_NATIVE", "1" if native_on else "0")
    native.library.cache_clear()
    transitions, _ = data
    singles, single_sinks = [], []
    for seed in SEEDS:
        model, sink = seeded_latent_model(seed, OBS, Z), MemorySink()
        learn_latent_policy(
            model, transitions, LATENT, COLLAPSE, seed=seed, sink=sink, callback=Callback(),
            log_every=LOG_EVERY,
        )  # fmt: skip
        singles.append(model)
        single_sinks.append(sink)
    ensemble = LatentEnsemble.from_seeds(SEEDS, OBS, Z)
    sinks = [MemorySink() for _ in SEEDS]
    learn_latent_policy_ensemble(
        ensemble, transitions, LATENT, COLLAPSE, seeds=SEEDS, sinks=sinks,
        callbacks=[Callback()] * len(SEEDS), log_every=LOG_EVERY,
    )  # fmt: skip
    native.library.cache_clear()
    for i in range(len(SEEDS)):
        assert [s for s, _ in single_sinks[i].points] == [s for s, _ in sinks[i].points]
        for (_, a), (_, b) in zip(single_sinks[i].points, sinks[i].points, strict=True):
            np.testing.assert_allclose(list(b.values()), list(a.values()), rtol=1e-4, atol=1e-6)
        for key, tensor in singles[i].state_dict().items():
            drift = (ensemble.member(i).state_dict()[key] - tensor).abs().max()
            assert drift <= 1e-4 * tensor.abs().max(), key  # measured: up to 3e-5 either way


def _latent_weights(data_per_member, seeds: list[int]) -> list[dict[str, torch.Tensor]]:
    ensemble = LatentEnsemble.from_seeds(seeds, OBS, Z)
    learn_latent_policy_ensemble(
        ensemble, data_per_member, LatentConfig(epochs=2), COLLAPSE, seeds=seeds,
        sinks=[NullSink()] * len(seeds), callbacks=[Callback()] * len(seeds), log_every=10,
    )  # fmt: skip
    return [ensemble.member(i).state_dict() for i in range(len(seeds))]


def test_perturbing_one_members_data_leaves_the_others_bit_identical(data) -> None:
    transitions, _ = data
    perturbed = dataclasses.replace(transitions, next_states=transitions.next_states * 3.0 + 1.0)
    base = _latent_weights([transitions, transitions, transitions], [0, 1, 2])
    changed = _latent_weights([perturbed, transitions, transitions], [0, 1, 2])
    assert not torch.equal(base[0]["gen_out.weight"], changed[0]["gen_out.weight"])
    for i in (1, 2):
        for key, tensor in base[i].items():
            assert torch.equal(tensor, changed[i][key]), (i, key)


class StopAt(Callback):
    def __init__(self, step: int) -> None:
        self.step, self.ended = step, False

    def on_step(self, phase: str, step: int, total: int) -> bool:
        return step < self.step

    def on_phase_end(self, phase: str) -> None:
        self.ended = True


def test_a_callback_stops_only_its_member(data) -> None:
    transitions, _ = data
    ensemble = LatentEnsemble.from_seeds([0, 1], OBS, Z)
    callbacks = [StopAt(20), Callback()]
    sinks = [MemorySink(), MemorySink()]
    outcomes = learn_latent_policy_ensemble(
        ensemble, transitions, LatentConfig(epochs=3), COLLAPSE, seeds=[0, 1], sinks=sinks,
        callbacks=callbacks, log_every=10,
    )  # fmt: skip
    assert outcomes[0].stopped == "stopped by callback during latent at step 20"
    assert outcomes[1].stopped is None and ensemble.active == [1]
    assert [s for s, _ in sinks[0].points] == [10, 20]
    assert [s for s, _ in sinks[1].points][-1] == 45
    assert not callbacks[0].ended
    # the stopped member keeps its weights of step 20: the single run stopped there agrees
    single = seeded_latent_model(0, OBS, Z)  # (float32: 20 steps stay within 1e-5)
    with pytest.raises(Exception, match="step 20"):
        learn_latent_policy(
            single, transitions, LatentConfig(epochs=3), COLLAPSE, seed=0, sink=NullSink(),
            callback=StopAt(20), log_every=10,
        )  # fmt: skip
    for key, tensor in single.state_dict().items():
        torch.testing.assert_close(ensemble.member(0).state_dict()[key], tensor, atol=1e-5, rtol=0)
    # and a phase after that does not run it at all
    later = learn_latent_policy_ensemble(
        ensemble, transitions, LatentConfig(epochs=1), COLLAPSE, seeds=[0, 1], sinks=sinks,
        callbacks=callbacks, log_every=10,
    )  # fmt: skip
    assert later[0].stopped == outcomes[0].stopped and later[0].detector is None
    assert [s for s, _ in sinks[0].points] == [10, 20]


def test_device_must_exist() -> None:
    assert resolve_device("cpu").type == "cpu"
    with pytest.raises(ValueError, match="use 'cpu' or 'cuda'"):
        resolve_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            LatentEnsemble.from_seeds([0], OBS, Z, device="cuda")


def test_only_plain_latent_models_stack() -> None:
    from ilpo.testing import FixedDynamicsModel

    with pytest.raises(TypeError, match="plain LatentModels"):
        LatentEnsemble([FixedDynamicsModel(np.eye(3, OBS))])
