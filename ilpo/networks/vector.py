"""Networks of ILPO (Edwards et al. 2019) as the ILPO-MP paper ports them to PyTorch.

- ``LatentModel``: a shared state encoder, the latent policy pi(z|s) and the latent forward
  dynamics G(s, z), which predicts the delta Delta = s' - s for every z in one batched pass.
- ``ActionRemapper`` (ARN): pi(a | s, z) with its own fresh encoder.

Every linear layer is Xavier-uniform with zero bias (paper A.1: the initialisation matters).
The encoder is a separate module so that an image encoder can take its place.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

NGF = 128  # width of the original ILPO networks
CODE = 2 * NGF  # width of the state code


def xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases on every linear layer."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, PairLinear):
            m.reset_parameters()


class PairLinear(nn.Module):
    """Linear(in_a + in_b -> out) on the concatenation [a, b] of every pair of rows.

    The weight is kept as its two column blocks so that the B states and |Z| latents are
    each multiplied once and broadcast, instead of concatenating B x |Z| pairs: the same
    function, at the cost of B + |Z| rows. Separate parameters (not slices of one weight)
    keep the backward pass free of full-size zero-filled slice gradients.
    """

    def __init__(self, in_a: int, in_b: int, out: int) -> None:
        super().__init__()
        self.weight_a = nn.Parameter(torch.empty(out, in_a))
        self.weight_b = nn.Parameter(torch.empty(out, in_b))
        self.bias = nn.Parameter(torch.empty(out))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Xavier-uniform over the whole (out, in_a + in_b) matrix, as for one Linear layer.
        full = torch.empty(self.weight_a.shape[0], self.weight_a.shape[1] + self.weight_b.shape[1])
        nn.init.xavier_uniform_(full)
        with torch.no_grad():
            self.weight_a.copy_(full[:, : self.weight_a.shape[1]])
            self.weight_b.copy_(full[:, self.weight_a.shape[1] :])
            self.bias.zero_()

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """(B, in_a) and (Z, in_b) -> (B, Z, out)."""
        return F.linear(a, self.weight_a)[:, None, :] + F.linear(b, self.weight_b, self.bias)[None]


def leaky(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, 0.2)


class VectorEncoder(nn.Module):
    """Linear(obs -> 128), LeakyReLU(0.2), Linear(128 -> 256): the state code."""

    def __init__(self, obs_dim: int, width: int = NGF) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, width)
        self.fc2 = nn.Linear(width, 2 * width)
        self.out_dim = 2 * width

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.fc2(leaky(self.fc1(states.flatten(1))))


class LatentModel(nn.Module):
    """Latent policy pi(z|s) and latent dynamics G(s, z) on one shared encoder."""

    def __init__(self, obs_dim: int, n_latents: int, width: int = NGF) -> None:
        super().__init__()
        if n_latents < 2:
            raise ValueError("a latent model needs at least 2 latent actions")
        self.obs_dim = obs_dim
        self.n_latents = n_latents
        self.encoder = VectorEncoder(obs_dim, width)
        code = self.encoder.out_dim
        self.policy_head = nn.Linear(code, n_latents)
        self.z_embed = nn.Linear(n_latents, code)  # one-hot z -> 256
        self.gen_fc1 = PairLinear(code, code, code)  # [LeakyReLU(code), LeakyReLU(embed(z))] -> 256
        self.gen_fc2 = nn.Linear(code, width)
        self.gen_out = nn.Linear(width, obs_dim)
        xavier_init(self)

    def encode(self, states: torch.Tensor) -> torch.Tensor:
        return self.encoder(states)

    def policy_logits(self, code: torch.Tensor) -> torch.Tensor:
        return self.policy_head(leaky(code))

    def predict_deltas(self, code: torch.Tensor) -> torch.Tensor:
        """G(s, z) for every z in one batched pass: (B, 256) codes -> (B, |Z|, obs_dim)."""
        h_state = leaky(code)  # (B, 256)
        # A one-hot through a linear layer selects a weight column: embed(z) for all z at once.
        h_z = leaky(self.z_embed.weight.t() + self.z_embed.bias)  # (|Z|, 256)
        x = leaky(self.gen_fc2(leaky(self.gen_fc1(h_state, h_z))))
        return self.gen_out(x)  # (B, |Z|, obs_dim)

    def forward(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (policy logits (B, |Z|), predicted deltas (B, |Z|, obs_dim))."""
        code = self.encode(states)
        return self.policy_logits(code), self.predict_deltas(code).reshape(
            states.shape[0], self.n_latents, -1
        )

    @torch.no_grad()
    def greedy_latent(self, states: torch.Tensor) -> torch.Tensor:
        """argmax_z pi(z|s)."""
        return self.policy_logits(self.encode(states)).argmax(dim=1)


def seeded_latent_model(seed: int, obs_dim: int, n_latents: int, width: int = NGF) -> LatentModel:
    """The initial ``LatentModel`` of training seed ``seed``.

    torch's global RNG is reseeded right before the layers are built, so the initialisation
    depends on the seed alone, not on what consumed the RNG before (loading the shipped
    expert to record a dataset builds layers too). ``ilpo.training.ensemble`` relies on this.
    """
    torch.manual_seed(seed)
    return LatentModel(obs_dim, n_latents, width)


class ActionRemapper(nn.Module):
    """ARN pi(a | s, z): its own encoder, z one-hot -> 256, then 64, 32, n_actions."""

    def __init__(self, obs_dim: int, n_latents: int, n_actions: int, width: int = NGF) -> None:
        super().__init__()
        self.n_latents = n_latents
        self.encoder = VectorEncoder(obs_dim, width)
        code = self.encoder.out_dim
        self.z_embed = nn.Linear(n_latents, code)
        self.fc1 = nn.Linear(2 * code, 64)
        self.fc2 = nn.Linear(64, 32)
        self.out = nn.Linear(32, n_actions)
        xavier_init(self)

    def forward(self, states: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """Action logits for states (B, obs) and integer latents (B,)."""
        h_state = leaky(self.encoder(states))
        h_z = leaky(self.z_embed(F.one_hot(latents, self.n_latents).to(states.dtype)))
        x = leaky(self.fc1(torch.cat([h_state, h_z], dim=1)))
        return self.out(leaky(self.fc2(x)))
