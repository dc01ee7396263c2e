"""Action remapping labels transitions with the right latent and learns from the environment."""

from __future__ import annotations

import numpy as np
import torch

from ilpo.config import RemapConfig
from ilpo.networks.vector import LatentModel
from ilpo.remapping.single import label_latent, remap_actions
from ilpo.testing import FixedDynamicsModel
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import MemorySink


def test_z_star_is_the_latent_whose_prediction_explains_the_transition() -> None:
    # Given G predicting +x for z=0, -x for z=1 and +y for z=2
    model = FixedDynamicsModel(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]))
    s = torch.tensor([0.5, 0.5])
    # When transitions are labelled, then z* is the closest predicted next state
    assert label_latent(model, s, s + torch.tensor([0.9, 0.1])) == 0
    assert label_latent(model, s, s + torch.tensor([-1.2, 0.2])) == 1
    assert label_latent(model, s, s + torch.tensor([0.1, 0.8])) == 2


def test_remapping_runs_its_budget_and_evaluates_on_schedule() -> None:
    torch.manual_seed(0)
    model = LatentModel(4, 2)
    sink = MemorySink()
    config = RemapConfig(steps=100, eval_every=25, batch_size=8)
    result = remap_actions(
        model, "CartPole-v1", config, seed=0, sink=sink, callback=Callback(), log_every=10
    )
    assert [s for s, _ in result.return_curve] == [0, 25, 50, 75, 100]
    assert sum(result.zstar_counts) == 100
    assert [s for s, _ in sink.series("eval/return")] == [0, 25, 50, 75, 100]
    assert sink.series("remap/loss")  # ARN trained once 8 samples existed
    # the latent model stays frozen during remapping
    assert all(not p.requires_grad for p in model.parameters())
