"""Each training phase runs, reports what makes collapse visible, and can be stopped."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ilpo.config import CollapseConfig, LatentConfig, PretrainConfig
from ilpo.data.datasets import Transitions
from ilpo.networks.vector import LatentModel
from ilpo.testing import FixedDynamicsModel, synthetic_dataset
from ilpo.training.callbacks import Callback, TrainingStopped
from ilpo.training.single import learn_latent_policy, pretrain
from ilpo.training.sinks import MemorySink


@pytest.fixture
def data():
    dataset, modes = synthetic_dataset(n=640, obs_dim=3, n_modes=3, seed=0)
    return dataset.transitions, modes


def test_pretraining_on_true_modes_learns_the_labels(data) -> None:
    transitions, modes = data
    torch.manual_seed(0)
    model = LatentModel(3, 3)
    sink = MemorySink()
    last = pretrain(
        model, transitions, modes, PretrainConfig(epochs=6, lr=1e-3), seed=0, sink=sink,
        callback=Callback(), log_every=10,
    )  # fmt: skip
    accuracy = sink.series("pretrain/label_accuracy")
    # the first window (steps 1-10) is still far from the labels (0.55-0.65 on seeds 0-3,
    # chance 1/3); 6 epochs later pi picks the labelled mode of more than 90% of samples
    assert accuracy[0][1] < 0.75
    assert accuracy[-1][1] > 0.9
    assert accuracy[-1][1] > accuracy[0][1] + 0.2
    assert last["pretrain/loss_dynamics"] < sink.series("pretrain/loss_dynamics")[0][1]
    assert {
        "pretrain/loss_policy",
        "pretrain/unique_latents",
        "pretrain/usage/2",
    } <= sink.metric_keys()


def test_latent_learning_reports_every_loss_term_and_latent_usage(data) -> None:
    transitions, _ = data
    torch.manual_seed(0)
    model = LatentModel(3, 3)
    sink = MemorySink()
    _, detector = learn_latent_policy(
        model, transitions, LatentConfig(epochs=2), CollapseConfig(window=10), seed=0, sink=sink,
        callback=Callback(), log_every=5,
    )  # fmt: skip
    keys = sink.metric_keys()
    expected = {
        "latent/loss_min", "latent/loss_exp", "latent/loss_total", "latent/unique_latents",
        "latent/usage_entropy", "latent/policy_entropy", "latent/usage/0", "latent/min_wins/2",
        "latent/epoch", "latent/progress", "latent/collapsed",
    }  # fmt: skip
    assert expected <= keys
    assert "latent/loss_pretrain" not in keys
    steps = [s for s, _ in sink.series("latent/loss_min")]
    assert steps[-1] == 2 * 20  # 640 / 32 batches per epoch
    for _, m in sink.points:
        usage = sum(v for k, v in m.items() if k.startswith("latent/usage/"))
        assert usage == pytest.approx(1.0)
    assert detector.steps == 40


def test_guided_latent_learning_adds_a_decaying_pretrain_term(data) -> None:
    transitions, modes = data
    model = LatentModel(3, 3)
    sink = MemorySink()
    learn_latent_policy(
        model, transitions, LatentConfig(epochs=4), CollapseConfig(), seed=0, sink=sink,
        callback=Callback(), log_every=20, guidance_labels=modes,
    )  # fmt: skip
    weights = [w for _, w in sink.series("latent/guidance_weight")]
    assert weights == pytest.approx([1.0, 0.75, 0.5, 0.25])
    assert "latent/loss_pretrain" in sink.metric_keys()


def test_latent_learning_reports_eqs_5_and_6_by_value() -> None:
    """A hand-computed case: G predicts [1, 0] for z = 0 and [0, 0] for z = 1 whatever the
    state, pi is uniform (and barely moves at lr 1e-9), half the deltas are [1, 0] and half
    [0, 1], one batch per epoch.
    Eq. 5, min_z ||Delta - G(s, z)||^2: [1, 0] -> min(0, 1) = 0, [0, 1] -> min(2, 1) = 1;
    L_min = 0.5 (the max would give 1.5). Eq. 6, ||Delta - (0.5 G_0 + 0.5 G_1)||^2 with the
    expectation [0.5, 0]: 0.25 and 1.25; L_exp = 0.75."""
    n = 64
    rng = np.random.default_rng(0)
    states = rng.normal(size=(n, 2)).astype(np.float32)
    deltas = np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32)[np.arange(n) % 2]
    transitions = Transitions(states, states + deltas, np.zeros(n, dtype=np.int32))
    torch.manual_seed(0)
    model = FixedDynamicsModel(np.array([[1.0, 0.0], [0.0, 0.0]]))
    with torch.no_grad():
        model.policy_head.weight.zero_()
        model.policy_head.bias.zero_()
    sink = MemorySink()
    learn_latent_policy(
        model, transitions, LatentConfig(epochs=3, batch_size=n, lr=1e-9), CollapseConfig(),
        seed=0, sink=sink, callback=Callback(), log_every=1,
    )  # fmt: skip
    assert [v for _, v in sink.series("latent/loss_min")] == pytest.approx([0.5] * 3)
    assert [v for _, v in sink.series("latent/loss_exp")] == pytest.approx([0.75] * 3, abs=1e-6)
    assert [v for _, v in sink.series("latent/loss_total")] == pytest.approx([1.25] * 3, abs=1e-6)
    # each z wins the min for its half of the deltas
    assert sink.series("latent/min_wins/0")[0][1] == pytest.approx(0.5)


class StopAt(Callback):
    def __init__(self, step: int) -> None:
        self.step = step
        self.events: list[str] = []

    def on_step(self, phase: str, step: int, total: int) -> bool:
        return step < self.step


def test_a_callback_returning_false_stops_training(data) -> None:
    transitions, _ = data
    sink = MemorySink()
    with pytest.raises(TrainingStopped, match="latent at step 7"):
        learn_latent_policy(
            LatentModel(3, 3), transitions, LatentConfig(epochs=5), CollapseConfig(), seed=0,
            sink=sink, callback=StopAt(7), log_every=1,
        )  # fmt: skip
    assert sink.points[-1][0] == 7


class Events(Callback):
    def __init__(self) -> None:
        self.events: list[tuple[str, str]] = []

    def on_event(self, kind: str, message: str) -> None:
        self.events.append((kind, message))


def test_collapse_is_reported_as_an_event_when_the_policy_uses_one_latent(data) -> None:
    transitions, _ = data
    model = LatentModel(3, 3)
    with torch.no_grad():  # force pi to always pick z = 1, whatever the state
        model.policy_head.weight.zero_()
        model.policy_head.bias.copy_(torch.tensor([0.0, 100.0, 0.0]))
    events = Events()
    _, detector = learn_latent_policy(
        model, transitions, LatentConfig(epochs=1, lr=1e-6), CollapseConfig(window=5), seed=0,
        sink=MemorySink(), callback=events, log_every=5,
    )  # fmt: skip
    assert events.events and events.events[0][0] == "collapse"
    assert detector.verdict().collapsed is True
