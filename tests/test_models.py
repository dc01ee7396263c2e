"""The networks have the reference architecture and initialisation."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from ilpo.networks.vector import ActionRemapper, LatentModel, leaky


def test_batched_generator_equals_concatenating_every_state_latent_pair() -> None:
    # Given a model and a batch
    torch.manual_seed(1)
    model = LatentModel(obs_dim=5, n_latents=3)
    states = torch.randn(7, 5)
    # When G is evaluated in one batched pass
    code = model.encode(states)
    batched = model.predict_deltas(code)
    # Then it equals the reference: concat [LeakyReLU(code), LeakyReLU(embed(one_hot z))] per z
    fc1 = nn.Linear(512, 256)
    with torch.no_grad():
        fc1.weight.copy_(torch.cat([model.gen_fc1.weight_a, model.gen_fc1.weight_b], dim=1))
        fc1.bias.copy_(model.gen_fc1.bias)
    for z in range(3):
        one_hot = F.one_hot(torch.full((7,), z), 3).float()
        x = torch.cat([leaky(code), leaky(model.z_embed(one_hot))], dim=1)
        ref = model.gen_out(leaky(model.gen_fc2(leaky(fc1(x)))))
        torch.testing.assert_close(batched[:, z], ref, rtol=1e-5, atol=1e-6)
    assert batched.shape == (7, 3, 5)


def test_weights_are_xavier_uniform_and_biases_zero() -> None:
    torch.manual_seed(0)
    model = LatentModel(obs_dim=4, n_latents=2)
    arn = ActionRemapper(obs_dim=4, n_latents=2, n_actions=2)
    for net in (model, arn):
        for name, p in net.named_parameters():
            if name.endswith("bias"):
                assert torch.count_nonzero(p) == 0, name
    # the pair layer is one 512 -> 256 Linear split in two: its bound uses fan 512 + 256
    bound = math.sqrt(6 / (512 + 256))
    w = torch.cat([model.gen_fc1.weight_a, model.gen_fc1.weight_b], dim=1)
    assert w.abs().max() <= bound
    assert w.abs().max() > 0.9 * bound
    fc1_bound = math.sqrt(6 / (4 + 128))
    assert model.encoder.fc1.weight.abs().max() <= fc1_bound
    # every Linear layer, the encoders' included: uniform on [-bound, bound] (a layer of
    # zeros, or one left at PyTorch's default Kaiming bound, fails), its std bound / sqrt(3)
    for net in (model, arn):
        for name, m in net.named_modules():
            if not isinstance(m, nn.Linear):
                continue
            fan_out, fan_in = m.weight.shape
            bound = math.sqrt(6 / (fan_in + fan_out))
            assert m.weight.abs().max() <= bound, name
            assert m.weight.abs().max() > 0.9 * bound, name
            assert m.weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.2), name


def test_reference_layer_sizes() -> None:
    model = LatentModel(obs_dim=8, n_latents=12)
    assert model.encoder.fc1.weight.shape == (128, 8)
    assert model.encoder.fc2.weight.shape == (256, 128)
    assert model.policy_head.weight.shape == (12, 256)
    assert model.z_embed.weight.shape == (256, 12)
    assert model.gen_fc2.weight.shape == (128, 256)
    assert model.gen_out.weight.shape == (8, 128)
    arn = ActionRemapper(obs_dim=8, n_latents=12, n_actions=4)
    assert [arn.fc1.weight.shape, arn.fc2.weight.shape, arn.out.weight.shape] == [
        (64, 512),
        (32, 64),
        (4, 32),
    ]
