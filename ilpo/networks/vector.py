"""Networks of ILPO (Edwards et al. 2019) as the ILPO-MP paper ports them to PyTorch.

- ``LatentModel``: a shared state encoder, the latent policy pi(z|s) and the latent forward
  dynamics G(s, z), which predicts the delta Delta = s' - s for every z in one batched pass.
- ``ActionRemapper`` (ARN): pi(a | s, z) with its own fresh encoder.

Every linear layer is Xavier-uniform with zero bias (paper A.1: the initialisation matters).
The encoder is a separate module so that an image encoder can take its place.

Each forward pass is written once, here, against ``Weights``: the module's own layers by
default (``ModuleWeights``), or S modules' weights stacked on a leading dimension
(``ilpo.networks.stacked.StackedWeights``), which is how the ensemble and batched remapping
evaluate S seeds in one pass. Every op below broadcasts over leading dimensions for that.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from ilpo.networks import LEAKY_SLOPE

NGF = 128  # width of the original ILPO networks
CODE = 2 * NGF  # width of the state code
ARN_HIDDEN = (64, 32)  # the ARN's layers after [code, embed(z)] (the original ILPO's)
"""The negative slope of every LeakyReLU of these networks; ``ilpo.native`` is compiled with it."""


def xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases on every linear layer."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, PairLinear):
            m.reset_parameters()


def leaky(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, LEAKY_SLOPE)


class Weights:
    """The parameters a forward pass reads, by layer name (as in ``named_parameters``): a
    subclass says where a layer's parameters are (``layer``) and how a layer applies
    (``apply``, ``table``) in its layout."""

    def layer(self, name: str) -> Mapping[str, torch.Tensor]:
        """The parameters of layer ``name`` by their own names (``weight``, ``bias``, ...)."""
        raise NotImplementedError

    def apply(
        self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
    ) -> torch.Tensor:
        """x (..., in) through a linear map of this layout's ``weight`` and ``bias``."""
        raise NotImplementedError

    def table(self, layer: str) -> torch.Tensor:
        """``layer`` applied to every one-hot input, (..., in, out): its weight's columns plus
        its bias (a one-hot through a linear layer selects a weight column)."""
        raise NotImplementedError

    def linear(
        self,
        x: torch.Tensor,
        layer: str,
        *,
        weight: str = "weight",
        bias: str | None = "bias",
        inputs: slice | None = None,
    ) -> torch.Tensor:
        """``layer`` (a linear map, its weight ``weight`` restricted to the input features
        ``inputs``, plus ``bias``) on x (..., in) -> (..., out)."""
        p = self.layer(layer)
        w = p[weight]
        if inputs is not None:
            w = w[:, inputs]  # the input axis: (out, in) alone, (S, in, out) stacked
        return self.apply(x, w, p[bias] if bias else None)


class ModuleWeights(Weights):
    """``Weights`` of one module: its own layers, weights (out, in)."""

    def __init__(self, module: nn.Module) -> None:
        self.module = module

    def layer(self, name: str) -> Mapping[str, torch.Tensor]:
        module = self.module
        for atom in name.split(".") if name else ():
            child = module._modules[atom]  # no __getattr__: hot
            assert child is not None
            module = child
        # torch types a registered parameter as optional; these layers register none as None
        return cast(Mapping[str, torch.Tensor], module._parameters)

    def apply(
        self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
    ) -> torch.Tensor:
        return F.linear(x, weight, bias)

    def table(self, layer: str) -> torch.Tensor:
        p = self.layer(layer)
        return p["weight"].t() + p["bias"]


def _own(module: nn.Module, weights: Weights | None) -> Weights:
    return ModuleWeights(module) if weights is None else weights


def _name(prefix: str, layer: str) -> str:
    return f"{prefix}.{layer}" if prefix else layer


def chain(weights: Weights, layers: Sequence[str], x: torch.Tensor) -> torch.Tensor:
    """The linear ``layers`` in turn with a LeakyReLU between each two: these networks' MLPs."""
    for i, layer in enumerate(layers):
        x = weights.linear(x if i == 0 else leaky(x), layer)
    return x


def pair_linear(weights: Weights, layer: str, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``PairLinear`` ``layer`` on (..., B, in_a) and (..., Z, in_b) -> (..., B, Z, out)."""
    rows = weights.linear(a, layer, weight="weight_a", bias=None)
    return rows[..., :, None, :] + weights.linear(b, layer, weight="weight_b")[..., None, :, :]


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
        return pair_linear(ModuleWeights(self), "", a, b)


class VectorEncoder(nn.Module):
    """Linear(obs -> 128), LeakyReLU(0.2), Linear(128 -> 256): the state code.

    ``hidden_layers`` layers of ``width`` before the code layer of 2 x ``width`` (ILPO: one).
    """

    def __init__(self, obs_dim: int, width: int = NGF, hidden_layers: int = 1) -> None:
        super().__init__()
        if hidden_layers < 1:
            raise ValueError("a vector encoder needs at least one hidden layer")
        widths = [obs_dim] + [width] * hidden_layers + [2 * width]
        self.layers = tuple(f"fc{i}" for i in range(1, len(widths)))
        for name, fan_in, fan_out in zip(self.layers, widths, widths[1:], strict=False):
            setattr(self, name, nn.Linear(fan_in, fan_out))
        self.out_dim = 2 * width

    def code(
        self, states: torch.Tensor, weights: Weights | None = None, prefix: str = ""
    ) -> torch.Tensor:
        """(..., obs) states -> (..., 2 x width) codes, this encoder's layers named under
        ``prefix`` in ``weights`` (those of the module that holds it)."""
        return chain(_own(self, weights), [_name(prefix, n) for n in self.layers], states)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.code(states.flatten(1))


class LatentModel(nn.Module):
    """Latent policy pi(z|s) and latent dynamics G(s, z) on one shared encoder.

    ``generator_layers`` hidden layers of ``width`` between G's pair layer and its output
    (ILPO: one, ``gen_fc2``), named ``gen_fc2``, ``gen_fc3``, ...
    """

    def __init__(
        self,
        obs_dim: int,
        n_latents: int,
        width: int = NGF,
        *,
        encoder_layers: int = 1,
        generator_layers: int = 1,
    ) -> None:
        super().__init__()
        if n_latents < 2:
            raise ValueError("a latent model needs at least 2 latent actions")
        if generator_layers < 1:
            raise ValueError("the generator needs at least one hidden layer")
        self.obs_dim = obs_dim
        self.n_latents = n_latents
        self.encoder = VectorEncoder(obs_dim, width, encoder_layers)
        code = self.encoder.out_dim
        self.policy_head = nn.Linear(code, n_latents)
        self.z_embed = nn.Linear(n_latents, code)  # one-hot z -> 256
        self.gen_fc1 = PairLinear(code, code, code)  # [LeakyReLU(code), LeakyReLU(embed(z))] -> 256
        hidden = [f"gen_fc{i}" for i in range(2, generator_layers + 2)]
        for i, name in enumerate(hidden):
            setattr(self, name, nn.Linear(code if i == 0 else width, width))
        self.gen_out = nn.Linear(width, obs_dim)
        self.generator = (*hidden, "gen_out")
        """G's layers after its pair layer, in order."""
        xavier_init(self)

    def encode(self, states: torch.Tensor, weights: Weights | None = None) -> torch.Tensor:
        """(..., B, obs) states -> (..., B, 256) codes."""
        if weights is None:
            states = states.flatten(1)
        return self.encoder.code(states, _own(self, weights), "encoder")

    def policy_logits(self, code: torch.Tensor, weights: Weights | None = None) -> torch.Tensor:
        return _own(self, weights).linear(leaky(code), "policy_head")

    def predict_deltas(self, code: torch.Tensor, weights: Weights | None = None) -> torch.Tensor:
        """G(s, z) for every z in one batched pass: (..., B, 256) codes -> (..., B, |Z|, obs)."""
        w = _own(self, weights)
        h_state = leaky(code)  # (B, 256)
        h_z = leaky(w.table("z_embed"))  # embed(z) for all z at once: (|Z|, 256)
        return chain(w, self.generator, leaky(pair_linear(w, "gen_fc1", h_state, h_z)))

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


def seeded_latent_model(
    seed: int,
    obs_dim: int,
    n_latents: int,
    width: int = NGF,
    *,
    encoder_layers: int = 1,
    generator_layers: int = 1,
) -> LatentModel:
    """The initial ``LatentModel`` of training seed ``seed``.

    torch's global RNG is reseeded right before the layers are built, so the initialisation
    depends on the seed alone, not on what consumed the RNG before (loading the shipped
    expert to record a dataset builds layers too). ``ilpo.training.ensemble`` relies on this.
    """
    torch.manual_seed(seed)
    return LatentModel(
        obs_dim, n_latents, width, encoder_layers=encoder_layers, generator_layers=generator_layers
    )


def remap_head(
    weights: Weights,
    head: Sequence[str],
    n_latents: int,
    code: torch.Tensor,
    latents: torch.Tensor,
) -> torch.Tensor:
    """An ARN on its state codes (..., B, code) and integer latents (..., B): the ``head``
    layers on [leaky(code), leaky(embed(z))] (``z_embed``: one-hot -> code); action logits."""
    one_hot = F.one_hot(latents, n_latents).to(code.dtype)
    h_z = leaky(weights.linear(one_hot, "z_embed"))
    return chain(weights, head, torch.cat([leaky(code), h_z], dim=-1))


class ActionRemapper(nn.Module):
    """ARN pi(a | s, z): its own encoder, z one-hot -> 256, then 64, 32, n_actions.

    ``hidden``: the widths after [code, embed(z)] (ILPO: 64, 32), layers ``fc1``, ``fc2``, ...
    """

    def __init__(
        self,
        obs_dim: int,
        n_latents: int,
        n_actions: int,
        width: int = NGF,
        *,
        encoder_layers: int = 1,
        hidden: Sequence[int] = ARN_HIDDEN,
    ) -> None:
        super().__init__()
        if not hidden:
            raise ValueError("an action remapper needs at least one hidden layer")
        self.n_latents = n_latents
        self.encoder = VectorEncoder(obs_dim, width, encoder_layers)
        code = self.encoder.out_dim
        self.z_embed = nn.Linear(n_latents, code)
        widths = [2 * code, *hidden]
        names = [f"fc{i}" for i in range(1, len(widths))]
        for name, fan_in, fan_out in zip(names, widths, widths[1:], strict=False):
            setattr(self, name, nn.Linear(fan_in, fan_out))
        self.out = nn.Linear(widths[-1], n_actions)
        self.head = (*names, "out")
        """The layers on [code, embed(z)], in order."""
        xavier_init(self)

    def forward(
        self, states: torch.Tensor, latents: torch.Tensor, weights: Weights | None = None
    ) -> torch.Tensor:
        """Action logits for states (..., B, obs) and integer latents (..., B)."""
        w = _own(self, weights)
        if weights is None:
            states = states.flatten(1)
        code = self.encoder.code(states, w, "encoder")
        return remap_head(w, self.head, self.n_latents, code, latents)

    def z_table(self, weights: Weights | None = None) -> torch.Tensor:
        """fc1's z block applied to embed(z) for every z, (..., |Z|, fc1's width): a row's z
        term, looked up instead of computed where the weights stay fixed (``ilpo.native``)."""
        w = _own(self, weights)
        code = self.encoder.out_dim
        return w.linear(leaky(w.table("z_embed")), "fc1", bias=None, inputs=slice(code, None))
