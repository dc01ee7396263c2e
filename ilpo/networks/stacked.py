"""S networks of one architecture as one: their parameters stacked on a leading dimension.

The ensemble (``ilpo.training.ensemble``) trains S latent models at once and batched
remapping (``ilpo.remapping.batched``) acts with M latent models and N action remapping
networks at once. Their forward passes are the modules' own (``ilpo.networks.vector``),
evaluated on ``StackedWeights``: every linear layer becomes one ``torch.baddbmm`` over the S
members (the stacked (S, in, out) weights are what makes it one call per layer: at the
paper's batch of 32 a step is mostly per-call overhead), and autograd gives the backward.
``ilpo.native``'s compiled loops take the same stacked tensors for the architectures they
implement (``ilpo.native.knows_latent_model``, ``knows_arn``).

Layout: a module's 2-D parameter (out, in) is stacked transposed as (S, in, out), a 1-D
parameter (out,) as (S, 1, out), so that a layer is ``baddbmm(bias, x, weight)``.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Mapping, Sequence
from typing import Generic, Self, TypeVar

import torch
from torch import nn

from ilpo.networks.vector import Weights


def check_same_architecture(modules: Sequence[nn.Module]) -> None:
    """One type and one set of parameter shapes: what stacking needs."""
    if not modules:
        raise ValueError("a stack needs at least one network")
    first = modules[0]
    shapes = [(n, tuple(p.shape)) for n, p in first.named_parameters()]
    for m in modules[1:]:
        if (
            type(m) is not type(first)
            or [(n, tuple(p.shape)) for n, p in m.named_parameters()] != shapes
        ):
            raise ValueError("stacked networks must share one type and one set of layer shapes")


def stack_parameters(
    modules: Sequence[nn.Module], device: torch.device | str | None = None
) -> dict[str, torch.Tensor]:
    """Every parameter of ``modules`` (one architecture), stacked in this module's layout, in
    ``named_parameters`` order; detached copies."""
    check_same_architecture(modules)
    stacked = {}
    for name, first in modules[0].named_parameters():
        slices = [m.get_parameter(name).detach() for m in modules]
        if first.dim() == 2:
            t = torch.stack([w.t() for w in slices])  # (S, in, out)
        elif first.dim() == 1:
            t = torch.stack(slices)[:, None, :]  # (S, 1, out)
        else:
            raise ValueError(f"{name}: only linear layers stack (a {first.dim()}-D parameter)")
        stacked[name] = t.to(device).contiguous() if device is not None else t.contiguous()
    return stacked


def member_state(
    params: Mapping[str, torch.Tensor], i: int, like: nn.Module
) -> dict[str, torch.Tensor]:
    """Member i of stacked parameters as the state dict of a module like ``like`` ((out, in)
    and (out,)), on the CPU, copied."""
    state = {}
    for name, shaped in like.named_parameters():
        p = params[name][i].detach()
        p = p.t() if shaped.dim() == 2 else p[0]
        state[name] = p.cpu().contiguous().clone()
    return state


class _Layer(Mapping[str, torch.Tensor]):
    """The stacked parameters of one layer, by their own names."""

    def __init__(self, params: Mapping[str, torch.Tensor], layer: str) -> None:
        self.params, self.prefix = params, f"{layer}." if layer else ""

    def __getitem__(self, key: str) -> torch.Tensor:
        return self.params[self.prefix + key]

    def __iter__(self) -> Iterator[str]:
        n = len(self.prefix)
        return (k[n:] for k in self.params if k.startswith(self.prefix) and "." not in k[n:])

    def __len__(self) -> int:
        return sum(1 for _ in self)


class StackedWeights(Weights):
    """``ilpo.networks.vector.Weights`` of S stacked networks: x is (S, ..., in)."""

    def __init__(self, params: Mapping[str, torch.Tensor]) -> None:
        self.params = params

    def layer(self, name: str) -> Mapping[str, torch.Tensor]:
        return _Layer(self.params, name)

    def apply(
        self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
    ) -> torch.Tensor:
        rows = x.reshape(x.shape[0], -1, x.shape[-1])  # (S, R, in): one product per member
        y = torch.bmm(rows, weight) if bias is None else torch.baddbmm(bias, rows, weight)
        return y.view(*x.shape[:-1], weight.shape[-1])

    def table(self, layer: str) -> torch.Tensor:
        return self.params[f"{layer}.weight"] + self.params[f"{layer}.bias"]


M = TypeVar("M", bound=nn.Module)


class Stack(Generic[M]):
    """S networks of one architecture as plain stacked tensors (``params``, this module's
    layout), evaluated through the module ``template``'s own forward pass."""

    def __init__(
        self,
        modules: Sequence[M],
        device: torch.device | str = "cpu",
        trainable: bool = False,
    ) -> None:
        self.params = stack_parameters(modules, device)
        for p in self.params.values():
            p.requires_grad_(trainable)
        with torch.random.fork_rng(devices=[]):  # a copy for its structure; it moves no RNG
            self.template: M = copy.deepcopy(modules[0]).requires_grad_(False)
        self.size = len(modules)

    @property
    def weights(self) -> StackedWeights:
        return StackedWeights(self.params)

    def parameters(self) -> list[torch.Tensor]:
        return list(self.params.values())

    def select(self, idx: torch.Tensor) -> Self:
        """The stack of members ``idx`` only (a copy, for the ones still acting)."""
        sub = copy.copy(self)
        sub.params = {name: p.detach()[idx] for name, p in self.params.items()}
        sub.size = len(idx)
        return sub

    @torch.no_grad()
    def copy_to(self, modules: Sequence[nn.Module]) -> None:
        """Writes member n back into ``modules[n]`` (ordinary, unstacked modules)."""
        for n, module in enumerate(modules):
            module.load_state_dict(member_state(self.params, n, self.template))
