"""The losses match hand-computed values, and gradients flow where the original lets them."""

from __future__ import annotations

import pytest
import torch

from ilpo.losses import (
    expectation_loss,
    guidance_weight,
    latent_losses,
    min_loss,
    pretrain_loss,
)
from ilpo.networks.vector import LatentModel

DELTA = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
# predictions[b, z]: sample 0 is explained exactly by z=0; sample 1 best by z=0 with error 1.
PREDICTIONS = torch.tensor([[[1.0, 0.0], [0.0, 0.0]], [[1.0, 1.0], [0.0, 3.0]]])
PROBS = torch.tensor([[0.5, 0.5], [1.0, 0.0]])


def test_min_loss_is_mean_of_per_sample_minimum_summed_over_dims() -> None:
    loss, winners = min_loss(DELTA, PREDICTIONS)
    assert loss.item() == pytest.approx((0.0 + 1.0) / 2)
    assert winners.tolist() == [0, 0]


def test_expectation_loss_uses_policy_weighted_prediction() -> None:
    # sample 0: 0.5*[1,0] + 0.5*[0,0] = [0.5, 0] -> 0.25; sample 1: [1,1] vs [0,1] -> 1
    loss = expectation_loss(DELTA, PROBS, PREDICTIONS)
    assert loss.item() == pytest.approx((0.25 + 1.0) / 2)


def test_pretrain_loss_selects_the_labelled_mode_and_regresses_the_one_hot() -> None:
    labels = torch.tensor([1, 0])
    dynamics, policy = pretrain_loss(DELTA, PREDICTIONS, labels, PROBS)
    # dynamics: ||[1,0]-[0,0]||^2 = 1 and ||[0,1]-[1,1]||^2 = 1
    assert dynamics.item() == pytest.approx(1.0)
    # policy: ||[0,1]-[.5,.5]||^2 = 0.5 and ||[1,0]-[1,0]||^2 = 0
    assert policy.item() == pytest.approx(0.25)


def test_guidance_weight_decays_linearly_from_one() -> None:
    assert guidance_weight(0, 50) == 1.0
    assert guidance_weight(25, 50) == pytest.approx(0.5)
    assert guidance_weight(49, 50) == pytest.approx(0.02)


def test_guided_total_adds_weighted_pretrain_term() -> None:
    logits = torch.log(PROBS.clamp_min(1e-9))
    labels = torch.tensor([1, 0])
    plain, _, m_plain = latent_losses(DELTA, logits, PREDICTIONS)
    guided, _, m_guided = latent_losses(DELTA, logits, PREDICTIONS, (labels, 0.5))
    assert m_plain.loss_pretrain is None
    assert m_guided.loss_pretrain == pytest.approx(1.25, abs=1e-6)
    assert guided.item() == pytest.approx(plain.item() + 0.5 * 1.25, abs=1e-6)


def test_min_loss_gradient_reaches_only_the_winning_prediction() -> None:
    predictions = PREDICTIONS.clone().requires_grad_(True)
    loss, _ = min_loss(DELTA, predictions)
    loss.backward()
    grad = predictions.grad
    assert grad is not None
    assert grad[:, 1].abs().sum() == 0  # z=1 never won
    assert grad[1, 0].abs().sum() > 0


def _grad_norms(model: LatentModel) -> dict[str, float]:
    return {
        name: 0.0 if p.grad is None else float(p.grad.abs().sum())
        for name, p in model.named_parameters()
    }


@pytest.fixture
def model_and_batch() -> tuple[LatentModel, torch.Tensor, torch.Tensor]:
    torch.manual_seed(0)
    model = LatentModel(obs_dim=3, n_latents=4)
    states = torch.randn(16, 3)
    deltas = torch.randn(16, 3)
    return model, states, deltas


def test_expectation_loss_trains_policy_and_encoder_but_not_generator(model_and_batch) -> None:
    model, states, deltas = model_and_batch
    logits, predictions = model(states)
    expectation_loss(deltas, logits.softmax(1), predictions).backward()
    grads = _grad_norms(model)
    assert grads["policy_head.weight"] > 0
    assert grads["encoder.fc1.weight"] > 0
    for name in (
        "z_embed.weight",
        "gen_fc1.weight_a",
        "gen_fc1.weight_b",
        "gen_fc2.weight",
        "gen_out.weight",
    ):
        assert grads[name] == 0, name


def test_min_loss_trains_generator_and_encoder_but_not_policy(model_and_batch) -> None:
    model, states, deltas = model_and_batch
    _, predictions = model(states)
    loss, _ = min_loss(deltas, predictions)
    loss.backward()
    grads = _grad_norms(model)
    assert grads["policy_head.weight"] == 0
    assert grads["gen_out.weight"] > 0
    assert grads["z_embed.weight"] > 0
    assert grads["encoder.fc2.weight"] > 0


def test_pretrain_policy_term_trains_only_policy_and_encoder(model_and_batch) -> None:
    model, states, deltas = model_and_batch
    logits, predictions = model(states)
    labels = torch.randint(0, 4, (16,), generator=torch.Generator().manual_seed(0))
    _, policy = pretrain_loss(deltas, predictions, labels, logits.softmax(1))
    policy.backward()
    grads = _grad_norms(model)
    assert grads["policy_head.weight"] > 0 and grads["encoder.fc1.weight"] > 0
    assert grads["gen_out.weight"] == 0 and grads["z_embed.weight"] == 0


def test_pretrain_dynamics_term_trains_only_the_labelled_mode(model_and_batch) -> None:
    model, states, deltas = model_and_batch
    code = model.encode(states)
    predictions = model.predict_deltas(code).detach().requires_grad_(True)
    labels = torch.tensor([0, 2] * 8)
    dynamics, _ = pretrain_loss(deltas, predictions, labels, torch.full((16, 4), 0.25))
    dynamics.backward()
    assert predictions.grad is not None
    touched = predictions.grad.abs().sum(dim=(0, 2)) > 0
    assert touched.tolist() == [True, False, True, False]
