"""Compiled loops for the batched engines: stacked ARNs' greedy passes and updates, stacked
latent models' training steps.

Batched remapping steps 300 action remapping networks at once (``ilpo.remapping.batched``):

- ``greedy.c``: greedy actions with one row per network (a greedy episode, the acting step). A
  batched matrix product packs each network's weight matrix before using it once; this loop
  streams each matrix once for all rows of its network, with the layers, the z lookup and the
  argmax in one call. On 300 MountainCar ARNs (one thread, AVX2): a greedy step of one row each
  4.6 ms instead of torch's 6.4, the acting step (z term per row) 6.5 instead of 9.6. With
  more rows per network (final episodes) it was measured within ~15% of a batched product, and
  it takes every greedy pass it can.
- ``update.c``: each ARN's cross-entropy and its gradient on its replay batch of 32 rows, one
  network at a time while its weights and activations stay in the cache, all products through
  one register-blocked kernel (``kernels.h``). On 300 MountainCar ARNs: 52 ms instead of
  torch's 84 to 110 (``ArnStack.loss_and_grads``); Adam stays torch's.

And for the latent phase's ensemble (``ilpo.training.ensemble``):

- ``latent.c``: a training step of S stacked latent models (``LatentEnsemble.compiled_step``):
  each seed's forward, its losses (Eqs. 5, 6, 9 and Eq. 10's weighting) and its backward in
  one pass while its weights and activations stay in the cache, through the same kernel; Adam
  stays torch's. 12 MountainCar models, batch 32: forward and backward 10.6 ms instead of
  torch's 15.2; with the losses in the same pass the whole step ~13 ms instead of ~16.

Each is an accelerator for the architecture it implements (``knows_latent_model``,
``knows_arn``: the paper's layers, any widths); the stacked modules
(``ilpo.networks.stacked``) compute every other in torch. The three are compiled on first use
with the system's C compiler (``$CC``, else ``cc``; ``-O3 -march=native``, and
``-DLEAKY_SLOPE`` from ``ilpo.networks.vector.LEAKY_SLOPE``) into one library in
``$XDG_CACHE_HOME/ilpo-studio/native`` (``~/.cache`` by default), under a name that hashes the
sources, the flags, the compiler and the CPU. Where there is no
compiler, it fails, or ``ILPO_NATIVE=0``, ``library()`` is None and the callers compute the
same with torch. Each sums in its own order: results agree to float rounding (an argmax can
differ only at a near tie).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import torch
from torch import nn

from ilpo.networks.vector import (
    ARN_HIDDEN,
    LEAKY_SLOPE,
    ActionRemapper,
    LatentModel,
    PairLinear,
    VectorEncoder,
)

log = logging.getLogger(__name__)
SOURCES = tuple(Path(__file__).with_name(n) for n in ("greedy.c", "update.c", "latent.c"))
HEADERS = (Path(__file__).with_name("kernels.h"),)
_FLAGS = (["-O3", "-march=native"], ["-O3"])  # -march=native is unknown to a few compilers

_SIZE, _PTR = ctypes.c_long, ctypes.c_void_p


def _defines() -> list[str]:
    """What the sources take from Python: the networks' LeakyReLU slope, from its one
    definition."""
    return [f"-DLEAKY_SLOPE={LEAKY_SLOPE!r}f"]


def enabled() -> bool:
    """False where ``ILPO_NATIVE=0``: torch computes everything these loops do."""
    return os.environ.get("ILPO_NATIVE", "1") != "0"


def takes(*tensors: torch.Tensor) -> bool:
    """Whether these loops take a pass over ``tensors``: all float32 on the CPU, and compiled."""
    cpu32 = all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)
    return cpu32 and library() is not None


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


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ilpo-studio" / "native"


def _cpu() -> str:
    """What -march=native compiles for: the CPU's model and flags."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    keys = ("model name", "flags", "Features", "CPU part")
    return "\n".join(sorted({line for line in lines if line.split(":")[0].strip() in keys}))


def _compile(compiler: str, target: Path) -> bool:
    target.parent.mkdir(parents=True, exist_ok=True)
    for flags in _FLAGS:
        # Several workers may compile at once: each in its own directory, then one atomic rename.
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            objects = [Path(tmp) / f"{source.stem}.o" for source in SOURCES]
            commands = [
                [compiler, *flags, *_defines(), "-fPIC", "-c", "-o", str(obj), str(source)]
                for source, obj in zip(SOURCES, objects, strict=True)
            ]
            # the sources at once: a few seconds each
            jobs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True) for cmd in commands]
            errors = [job.communicate(timeout=120)[1] for job in jobs]
            if all(job.returncode == 0 for job in jobs):
                library = Path(tmp) / target.name
                cmd = [compiler, "-shared", "-o", str(library), *map(str, objects), "-lm"]
                done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
                if done.returncode == 0:
                    os.replace(library, target)
                    return True
                errors = [done.stderr]
            log.debug("%s %s failed: %s", compiler, " ".join(flags), "".join(errors).strip())
    return False


@cache
def library() -> ctypes.CDLL | None:
    """The compiled ``SOURCES`` (compiled on first use), or None: use torch."""
    if not enabled():
        return None
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        log.info("no C compiler: the batched engines run in torch")
        return None
    try:
        version = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, timeout=30
        ).stdout
        texts = [source.read_text() for source in (*SOURCES, *HEADERS)]
        key = hashlib.sha256("\0".join([*texts, *_defines(), version, _cpu()]).encode())
        target = _cache_dir() / f"arn-{key.hexdigest()[:16]}.so"
        if not target.exists() and not _compile(compiler, target):
            log.warning("compiling %s failed: the batched engines run in torch", SOURCES)
            return None
        lib = ctypes.CDLL(str(target))
    except (OSError, subprocess.SubprocessError) as err:
        log.warning("no compiled loops (%s): the batched engines run in torch", err)
        return None
    lib.arn_greedy.restype = ctypes.c_int
    lib.arn_greedy.argtypes = [_SIZE] * 9 + [_PTR] * 17
    lib.arn_loss_grads.restype = ctypes.c_int
    lib.arn_loss_grads.argtypes = [_SIZE] * 9 + [_PTR] * 6
    lib.latent_forward.restype = lib.latent_step.restype = ctypes.c_int
    lib.latent_forward.argtypes = [_SIZE] * 8 + [_PTR] * 4
    lib.latent_step.argtypes = [_SIZE] * 8 + [_PTR] * 11
    return lib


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
    rc = lib.arn_greedy(
        n, r, *dims, _ptr(states), _ptr(latents), *[_ptr(p[name]) for name in before],
        _ptr(table), *[_ptr(p[name]) for name in after], _ptr(actions),
    )  # fmt: skip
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
    rc = lib.arn_loss_grads(
        n, b, *dims,
        _pointers([checked[name] for name in UPDATE_ORDER]),
        _pointers([grads[name] for name in UPDATE_ORDER]),
        _ptr(states), _ptr(actions), _ptr(latents), _ptr(losses),
    )  # fmt: skip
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
    rc = lib.latent_forward(*dims, _pointers(params), _ptr(states), _ptr(logits), _ptr(out))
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
    rc = lib.latent_step(
        *dims, _pointers(params), _ptr(states), _ptr(deltas), _ptr(labels), _ptr(c),
        _pointers(grads), _ptr(logits), _ptr(probs), _ptr(out), _ptr(winners), _ptr(losses),
    )  # fmt: skip
    if rc != 0:
        raise MemoryError("latent_step: out of memory")
    return LatentStep(logits, probs, out, winners, losses)
