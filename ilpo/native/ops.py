"""``ilpo.native``'s loops on torch tensors: the checks before a C loop reads them, the
calls, and whether a pass takes them (``takes``) or which path a run took (``report``).

Each loop is single-threaded and goes network by network (seed by seed), each independent of
the others: with T torch threads the stacked networks are split into T contiguous spans, one
call per span, on a pool of threads (ctypes lets go of the GIL during a call). The results are
the same bits as one call's: each network's arithmetic does not depend on the split.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from itertools import pairwise

import torch
from torch import nn

from ilpo import native as _loader
from ilpo.native import _PTR, NativeReport, library, loaded
from ilpo.networks.vector import (
    ARN_HIDDEN,
    ActionRemapper,
    LatentModel,
    PairLinear,
    VectorEncoder,
)


def takes(*tensors: torch.Tensor) -> bool:
    """Whether these loops take a pass over ``tensors``: all float32 on the CPU, and compiled."""
    cpu32 = all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)
    return cpu32 and library() is not None


_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def knows_latent_model(model: nn.Module) -> bool:
    """Whether latent.c implements ``model``'s architecture: a ``LatentModel`` (not a subclass)
    with one hidden encoder layer and one hidden generator layer (the paper's, of any widths).
    For any other, the ensemble computes in torch."""
    return (
        type(model) is LatentModel
        and len(model.encoder.layers) == 2
        and model.generator == ("gen_fc2", "gen_out")
        and _linear_only(model)
    )


def knows_arn(arn: nn.Module) -> bool:
    """Whether greedy.c and update.c implement ``arn``'s architecture: an ``ActionRemapper``
    (not a subclass) with one hidden encoder layer and two layers before its output (the
    paper's, of any widths)."""
    return (
        type(arn) is ActionRemapper
        and len(arn.encoder.layers) == 2
        and len(arn.head) == len(ARN_HIDDEN) + 1
        and _linear_only(arn)
    )


def _linear_only(module: nn.Module) -> bool:
    """No layers but the linear ones the sources know (the LeakyReLUs are ``leaky``'s, of
    ``LEAKY_SLOPE``, which the sources are compiled with)."""
    known = (nn.Linear, PairLinear, VectorEncoder, LatentModel, ActionRemapper)
    return all(isinstance(m, known) for m in module.modules())


def spans(n: int, threads: int | None = None) -> list[tuple[int, int]]:
    """``n`` stacked networks in at most ``threads`` (torch's count) contiguous spans."""
    k = max(1, min(torch.get_num_threads() if threads is None else threads, n))
    bounds = [round(i * n / k) for i in range(k + 1)]
    return [(a, b) for a, b in pairwise(bounds) if b > a]


def _over_spans(n: int, call: Callable[[int, int], int]) -> int:
    """``call(a, b)`` (a C loop over networks a..b-1, its return code) for each span, in
    parallel where there are several; the first nonzero return code, else 0."""
    global _pool
    parts = spans(n)
    if len(parts) == 1:
        return call(*parts[0])
    with _pool_lock:
        if _pool is None or _pool._max_workers < len(parts):
            _pool = ThreadPoolExecutor(len(parts), thread_name_prefix="ilpo-native")
        pool = _pool
    codes = list(pool.map(lambda span: call(*span), parts))
    return next((rc for rc in codes if rc != 0), 0)


def report(device: str | torch.device = "cpu") -> NativeReport:
    """The path a run on ``device`` with torch's current thread count takes: ``native`` (which
    build) or ``torch`` (and why)."""
    found = loaded()
    if found is None:
        return NativeReport(path="torch", reason=_loader._why_not)
    built = NativeReport(
        path="native", variant=found.variant, sha256=found.sha256, origin=found.origin
    )
    if torch.device(device).type != "cpu":
        return built.model_copy(update={"path": "torch", "reason": f"device {device}"})
    return built.model_copy(update={"threads": torch.get_num_threads()})


def _ptr(t: torch.Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


def _tensor(
    t: torch.Tensor, shape: tuple[int, ...], dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """``t`` as a contiguous CPU tensor of ``shape``: the C loops trust the sizes they get."""
    if t.device.type != "cpu" or t.dtype != dtype or tuple(t.shape) != shape:
        got = f"{t.dtype} {tuple(t.shape)} on {t.device}"
        raise ValueError(f"expected a CPU {dtype} tensor of shape {shape}, got {got}")
    return t.detach().contiguous()


def _dense(
    params: Mapping[str, torch.Tensor], name: str, size: int, fan_in: int
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """A stacked layer's (weight (size, in, out), bias (size, 1, out), out), checked."""
    weight = params[f"{name}.weight"]
    out = weight.shape[-1]
    return (
        _tensor(weight, (size, fan_in, out)),
        _tensor(params[f"{name}.bias"], (size, 1, out)),
        out,
    )


# greedy.c's order of an ArnStack's parameters (the z table comes between fc1's bias and the
# rest); "fc1.state" and "fc1.z" are fc1's two row blocks (S, H2, H3) of its (S, 2 H2, H3)
# weight, [state code | embed(z)], which the sources read in place
GREEDY_ORDER = (
    "encoder.fc1.weight", "encoder.fc1.bias", "encoder.fc2.weight", "encoder.fc2.bias",
    "fc1.state", "fc1.bias", "z_embed.weight", "z_embed.bias", "fc1.z",
    "fc2.weight", "fc2.bias", "out.weight", "out.bias",
)  # fmt: skip


def _check_range(name: str, values: torch.Tensor, bound: int) -> None:
    if values.numel() and (int(values.min()) < 0 or int(values.max()) >= bound):
        raise ValueError(f"{name} must lie in [0, {bound})")


def _arn_params(
    params: Mapping[str, torch.Tensor], n: int, d: int
) -> tuple[tuple[int, ...], dict[str, torch.Tensor]]:
    """The layer sizes (D, H1, H2, H3, H4, actions, latents) of N stacked ARNs on D-dimensional
    states (``ArnStack``'s parameters) and those parameters, each checked and contiguous."""
    checked, size = {}, d
    for name in ("encoder.fc1", "encoder.fc2", "fc1", "fc2", "out"):
        # fc1 takes [code, embed(z)]: twice the code's width
        weight, bias, out = _dense(params, name, n, 2 * size if name == "fc1" else size)
        checked[f"{name}.weight"], checked[f"{name}.bias"] = weight, bias
        size = out
    h1, h2, h3, h4 = (
        checked[f"{name}.weight"].shape[-1] for name in ("encoder.fc1", "encoder.fc2", "fc1", "fc2")
    )
    n_actions = size
    n_latents = params["z_embed.weight"].shape[1]
    checked["z_embed.weight"] = _tensor(params["z_embed.weight"], (n, n_latents, h2))
    checked["z_embed.bias"] = _tensor(params["z_embed.bias"], (n, 1, h2))
    return (d, h1, h2, h3, h4, n_actions, n_latents), checked


def _blocks(tensors: Mapping[str, torch.Tensor], h2: int) -> dict[str, torch.Tensor]:
    """``tensors`` with fc1's weight (or its gradient) also as its two row blocks, views."""
    fc1 = tensors["fc1.weight"]
    return {**tensors, "fc1.state": fc1[:, :h2], "fc1.z": fc1[:, h2:]}


def arn_greedy(
    params: Mapping[str, torch.Tensor],
    states: torch.Tensor,
    latents: torch.Tensor,
    z_table: torch.Tensor | None = None,
) -> torch.Tensor:
    """argmax_a ARN(s, z) for (N, R, D) states and (N, R) latents of N stacked ARNs
    (``ArnStack``'s parameters): (N, R) int64. ``z_table``: the stack's ``z_table()`` while its
    weights stay fixed (greedy episodes); without it each row's z term is computed."""
    lib = library()
    assert lib is not None, "check library() first"
    n, r, d = states.shape
    states = _tensor(states, (n, r, d))
    dims, p = _arn_params(params, n, d)
    n_latents, h3 = dims[-1], dims[3]
    table = None if z_table is None else _tensor(z_table, (n, n_latents, h3))
    latents = _tensor(latents, (n, r), torch.int64)
    _check_range("latents", latents, n_latents)
    actions = torch.empty((n, r), dtype=torch.int64)
    if actions.numel() == 0:
        return actions
    before, after = GREEDY_ORDER[:6], GREEDY_ORDER[6:]  # greedy.c's order, the table between
    p = _blocks(p, dims[2])
    rc = _over_spans(n, lambda i, j: lib.arn_greedy(
        j - i, r, *dims, _ptr(states[i:j]), _ptr(latents[i:j]),
        *[_ptr(p[name][i:j]) for name in before], None if table is None else _ptr(table[i:j]),
        *[_ptr(p[name][i:j]) for name in after], _ptr(actions[i:j]),
    ))  # fmt: skip
    if rc != 0:
        raise MemoryError("arn_greedy: out of memory")
    return actions


# update.c's order of an ArnStack's parameters (its enum; fc1's blocks as in GREEDY_ORDER)
UPDATE_ORDER = (
    "encoder.fc1.weight", "encoder.fc1.bias", "encoder.fc2.weight", "encoder.fc2.bias",
    "z_embed.weight", "z_embed.bias", "fc1.z", "fc1.state", "fc1.bias",
    "fc2.weight", "fc2.bias", "out.weight", "out.bias",
)  # fmt: skip


def arn_loss_grads(
    params: Mapping[str, torch.Tensor],
    grads: Mapping[str, torch.Tensor],
    states: torch.Tensor,
    actions: torch.Tensor,
    latents: torch.Tensor,
) -> torch.Tensor:
    """Each of N stacked ARNs' mean cross-entropy of pi(a | s, z) on its batch of (N, B, D)
    states, (N, B) actions and latents: (N,); its gradient is written into ``grads``
    (contiguous CPU tensors shaped as ``params``, as ``ArnStack.loss_and_grads`` fills them)."""
    lib = library()
    assert lib is not None, "check library() first"
    n, b, d = states.shape
    states = _tensor(states, (n, b, d))
    dims, checked = _arn_params(params, n, d)
    for name, p in checked.items():
        g = grads[name]
        if g.shape != p.shape or g.dtype != p.dtype or not g.is_contiguous() or g.is_cuda:
            raise ValueError(f"{name}'s gradient must be a contiguous CPU tensor shaped as it")
    actions = _tensor(actions, (n, b), torch.int64)
    latents = _tensor(latents, (n, b), torch.int64)
    _check_range("actions", actions, dims[-2])
    _check_range("latents", latents, dims[-1])
    if b == 0:
        raise ValueError("an ARN update needs a batch of at least one row")
    losses = torch.empty(n)
    checked, grads = _blocks(checked, dims[2]), _blocks(grads, dims[2])
    rc = _over_spans(n, lambda i, j: lib.arn_loss_grads(
        j - i, b, *dims,
        _pointers([checked[name][i:j] for name in UPDATE_ORDER]),
        _pointers([grads[name][i:j] for name in UPDATE_ORDER]),
        _ptr(states[i:j]), _ptr(actions[i:j]), _ptr(latents[i:j]), _ptr(losses[i:j]),
    ))  # fmt: skip
    if rc != 0:
        raise MemoryError("arn_loss_grads: out of memory")
    return losses


def _pointers(tensors: Sequence[torch.Tensor]) -> ctypes.Array:
    return (_PTR * len(tensors))(*[t.data_ptr() for t in tensors])


def _latent_dims(params: Sequence[torch.Tensor], states: torch.Tensor) -> tuple[int, ...]:
    """(S, B, D, H1, C, Z, G1, G2) of a latent ensemble's stacked parameters (in
    ``LatentModel.named_parameters`` order) and (S, B, D) states, all checked."""
    s, b, d = states.shape
    h1, c, z = params[0].shape[-1], params[2].shape[-1], params[4].shape[-1]
    g1, g2 = params[8].shape[-1], params[11].shape[-1]
    shapes = [
        (d, h1), (1, h1), (h1, c), (1, c), (c, z), (1, z), (z, c), (1, c), (c, g1), (c, g1),
        (1, g1), (g1, g2), (1, g2), (g2, d), (1, d),
    ]  # fmt: skip
    if len(params) != len(shapes):
        raise ValueError(f"expected {len(shapes)} stacked parameters, got {len(params)}")
    for p, shape in zip(params, shapes, strict=True):
        _tensor(p, (s, *shape))
    return s, b, d, h1, c, z, g1, g2


def latent_forward(
    params: Sequence[torch.Tensor], states: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """S stacked latent models (``LatentModel.named_parameters`` order) on (S, B, D) states:
    policy logits (S, B, |Z|) and predicted deltas (S, B, |Z|, D)."""
    lib = library()
    assert lib is not None, "check library() first"
    s, b, d, _, _, z, _, _ = dims = _latent_dims(params, states)
    params = [p.detach().contiguous() for p in params]
    states = _tensor(states, (s, b, d))
    logits, out = torch.empty(s, b, z), torch.empty(s, b, z, d)
    rc = _over_spans(s, lambda i, j: lib.latent_forward(
        j - i, *dims[1:], _pointers([p[i:j] for p in params]), _ptr(states[i:j]),
        _ptr(logits[i:j]), _ptr(out[i:j]),
    ))  # fmt: skip
    if rc != 0:
        raise MemoryError("latent_forward: out of memory")
    return logits, out


@dataclass(frozen=True)
class LatentStep:
    """What ``latent_step`` computed for S seeds (its gradients are in the ``grads`` given)."""

    logits: torch.Tensor
    """(S, B, |Z|) policy logits"""
    probs: torch.Tensor
    """(S, B, |Z|) their softmax"""
    predictions: torch.Tensor
    """(S, B, |Z|, D) the generator's predicted deltas"""
    winners: torch.Tensor
    """(S, B) int64: the best prediction's z (Eq. 5)"""
    losses: torch.Tensor
    """(S, 4) float64 batch means: L_min (Eq. 5), L_exp (Eq. 6), and Eq. 9's dynamics and
    policy terms (zero without labels)"""


def latent_step(
    params: Sequence[torch.Tensor],
    grads: Sequence[torch.Tensor],
    states: torch.Tensor,
    deltas: torch.Tensor,
    labels: torch.Tensor | None,
    coefficients: tuple[float, float, float],
) -> LatentStep:
    """One training step's forward, objective and backward for S stacked latent models.

    The objective of seed s is ``c_min L_min + c_exp L_exp + c_pre L_pre`` on its batch of
    (S, B, D) states and deltas, with (S, B) cluster labels for L_pre (Eq. 9; guided ILPO-MP's
    Eq. 10 is c_pre = 1 - e/N) or None. Each parameter's gradient is written into ``grads``
    (same shapes), every element of it.
    """
    lib = library()
    assert lib is not None, "check library() first"
    s, b, d, _, _, z, _, _ = dims = _latent_dims(params, states)
    params = [p.detach().contiguous() for p in params]
    for p, g in zip(params, grads, strict=True):
        if g.shape != p.shape or not g.is_contiguous() or g.dtype != torch.float32:
            raise ValueError(f"a gradient buffer of shape {tuple(g.shape)} for {tuple(p.shape)}")
    states, deltas = _tensor(states, (s, b, d)), _tensor(deltas, (s, b, d))
    if labels is not None:
        labels = _tensor(labels, (s, b), torch.int64)
        _check_range("labels", labels, z)
    c = torch.tensor(coefficients, dtype=torch.float64)
    logits, probs, out = torch.empty(s, b, z), torch.empty(s, b, z), torch.empty(s, b, z, d)
    winners, losses = torch.empty(s, b, dtype=torch.int64), torch.empty(s, 4, dtype=torch.float64)
    rc = _over_spans(s, lambda i, j: lib.latent_step(
        j - i, *dims[1:], _pointers([p[i:j] for p in params]), _ptr(states[i:j]),
        _ptr(deltas[i:j]), None if labels is None else _ptr(labels[i:j]), _ptr(c),
        _pointers([g[i:j] for g in grads]), _ptr(logits[i:j]), _ptr(probs[i:j]),
        _ptr(out[i:j]), _ptr(winners[i:j]), _ptr(losses[i:j]),
    ))  # fmt: skip
    if rc != 0:
        raise MemoryError("latent_step: out of memory")
    return LatentStep(logits, probs, out, winners, losses)
