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

Built ahead of time (``python -m ilpo.native build [DIR]``: at installation, or in the Docker
image's build stage) or on first use with the system's C compiler (``$CC``, else ``cc``) into
``$XDG_CACHE_HOME/ilpo-studio/native`` (``~/.cache`` by default). Two variants on x86-64: the
baseline ISA (``-march=x86-64``: any x86-64 CPU) and AVX2 with FMA; at run time the CPU's flags
pick the best one it can run, so a library built on one CPU never crashes on another (no
``-march=native``). ``library()`` looks for a built variant (``$ILPO_NATIVE_PATH``, the
package's ``prebuilt/`` directory, the cache) before it needs a compiler: a prebuilt library
loads without one. Files are named by the sources' hash, so a stale build is never loaded.

Each loop is an accelerator for the architecture it implements (``knows_latent_model``,
``knows_arn``: the paper's layers, any widths); the stacked modules (``ilpo.networks.stacked``)
compute every other in torch. The sources are compiled with ``-DLEAKY_SLOPE`` from
``ilpo.networks.LEAKY_SLOPE``, and the slope is part of the files' hash.

Where nothing is built and there is no compiler, it fails, or ``ILPO_NATIVE=0``, ``library()``
is None and the callers compute the same with torch. With more than one torch thread the
stacked networks are split over that many threads (``ops``: parallel over seeds). Each sums
in its own order: results agree to float rounding (an argmax can differ only at a near tie),
so a run records the path it took (``report()``, ``RunSummary.native``).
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
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

from ilpo.networks import LEAKY_SLOPE
from ilpo.summary import NativeReport

log = logging.getLogger(__name__)
SOURCES = tuple(Path(__file__).with_name(n) for n in ("greedy.c", "update.c", "latent.c"))
HEADERS = (Path(__file__).with_name("kernels.h"),)
PREBUILT_DIR = Path(__file__).with_name("prebuilt")
"""Where ``python -m ilpo.native build`` puts the variants by default (inside the package)."""

_SIZE, _PTR = ctypes.c_long, ctypes.c_void_p


@dataclass(frozen=True)
class Variant:
    """One build of the sources: its compiler flags and the CPU flags it needs to run."""

    name: str
    flags: tuple[str, ...]
    needs: frozenset[str] = frozenset()


X86_64 = (
    Variant("avx2", ("-O3", "-mavx2", "-mfma"), frozenset({"avx", "avx2", "fma"})),
    Variant("x86-64", ("-O3", "-march=x86-64", "-mtune=generic")),
)
GENERIC = (Variant("generic", ("-O3",)),)


def variants() -> tuple[Variant, ...]:
    """The variants for this machine's architecture, best first."""
    x86 = platform.machine().lower() in ("x86_64", "amd64")
    return X86_64 if x86 else GENERIC


@cache  # the CPU does not change under a process
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags as Linux reports them (only those the OS enabled, e.g. AVX
    state); empty where /proc/cpuinfo is absent, so only the baseline variant runs there."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return frozenset()
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return frozenset(value.split())
    return frozenset()


def runnable(variant: Variant, flags: frozenset[str] | None = None) -> bool:
    return variant.needs <= (cpu_flags() if flags is None else flags)


def _defines() -> list[str]:
    """What the sources take from Python: the networks' LeakyReLU slope, from its one
    definition (``ilpo.networks.LEAKY_SLOPE``)."""
    return [f"-DLEAKY_SLOPE={LEAKY_SLOPE!r}f"]


def sources_hash() -> str:
    texts = [source.read_text() for source in (*SOURCES, *HEADERS)] + _defines()
    return hashlib.sha256("\0".join(texts).encode()).hexdigest()[:16]


def file_name(variant: Variant) -> str:
    return f"ilpo-native-{sources_hash()}-{variant.name}.so"


def enabled() -> bool:
    """False where ``ILPO_NATIVE=0``: torch computes everything these loops do."""
    return os.environ.get("ILPO_NATIVE", "1") != "0"


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ilpo-studio" / "native"


def search_path() -> list[Path]:
    """Where ``library()`` looks for a built variant, in order: ``$ILPO_NATIVE_PATH``
    (directories separated by ``os.pathsep``), the package's ``prebuilt/``, the cache."""
    extra = [Path(d) for d in os.environ.get("ILPO_NATIVE_PATH", "").split(os.pathsep) if d]
    return [*extra, PREBUILT_DIR, _cache_dir()]


def _compile(compiler: str, flags: Sequence[str], target: Path) -> bool:
    target.parent.mkdir(parents=True, exist_ok=True)
    # Several workers may compile at once: each in its own directory, then one atomic rename.
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        objects = [Path(tmp) / f"{source.stem}.o" for source in SOURCES]
        commands = [
            [compiler, *flags, *_defines(), "-fPIC", "-c", "-o", str(obj), str(source)]
            for source, obj in zip(SOURCES, objects, strict=True)
        ]
        # the sources at once: a few seconds each
        jobs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True) for cmd in commands]
        errors = [job.communicate(timeout=300)[1] for job in jobs]
        if all(job.returncode == 0 for job in jobs):
            library = Path(tmp) / target.name
            cmd = [compiler, *flags, "-shared", "-o", str(library), *map(str, objects), "-lm"]
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            if done.returncode == 0:
                os.replace(library, target)
                return True
            errors = [done.stderr]
        log.debug("%s %s failed: %s", compiler, " ".join(flags), "".join(errors).strip())
    return False


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc"))


def build(directory: Path | str = PREBUILT_DIR, extra_flags: Sequence[str] = ()) -> list[Path]:
    """Compiles every variant of this architecture into ``directory`` (those the compiler
    accepts; the CPU building them need not run them): the built files. ``extra_flags``
    (e.g. sanitizers) go to every compile and link. RuntimeError without a compiler or when
    the baseline variant fails."""
    compiler = _compiler()
    if compiler is None:
        raise RuntimeError(f"no C compiler ({os.environ.get('CC', 'cc')}) on PATH")
    built = []
    for variant in variants():
        target = Path(directory) / file_name(variant)
        if _compile(compiler, [*variant.flags, *extra_flags], target):
            built.append(target)
        elif not variant.needs:
            raise RuntimeError(f"{compiler} failed to build the {variant.name} variant")
        else:
            log.warning("%s cannot build the %s variant: skipped", compiler, variant.name)
    return built


@dataclass(frozen=True)
class Loaded:
    """The library ``library()`` loaded, and where it came from."""

    lib: ctypes.CDLL
    path: Path
    variant: str
    origin: str
    """``prebuilt`` (found on the search path) or ``compiled`` (just now, into the cache)."""
    sha256: str
    """The loaded file's hash (16 hex digits): which build a run used."""


_loaded: Loaded | None = None
_why_not = ""
"""Why ``library()`` is None (for ``report``)."""


def _open(path: Path, variant: Variant, origin: str) -> Loaded:
    lib = ctypes.CDLL(str(path))
    lib.arn_greedy.restype = ctypes.c_int
    lib.arn_greedy.argtypes = [_SIZE] * 9 + [_PTR] * 17
    lib.arn_loss_grads.restype = ctypes.c_int
    lib.arn_loss_grads.argtypes = [_SIZE] * 9 + [_PTR] * 6
    lib.latent_forward.restype = lib.latent_step.restype = ctypes.c_int
    lib.latent_forward.argtypes = [_SIZE] * 8 + [_PTR] * 4
    lib.latent_step.argtypes = [_SIZE] * 8 + [_PTR] * 11
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return Loaded(lib, path, variant.name, origin, digest)


def _find_or_compile() -> Loaded | None:
    global _why_not
    candidates = [v for v in variants() if runnable(v)]
    for variant in candidates:  # the best variant this CPU runs, wherever it was built
        for directory in search_path():
            path = directory / file_name(variant)
            if path.is_file():
                try:
                    return _open(path, variant, "prebuilt")
                except (OSError, AttributeError) as err:
                    log.warning("cannot load %s (%s): skipped", path, err)
    compiler = _compiler()
    if compiler is None:
        log.info("no C compiler and no prebuilt library: the batched engines run in torch")
        _why_not = "no prebuilt library and no C compiler"
        return None
    for variant in candidates:
        target = _cache_dir() / file_name(variant)
        try:
            if _compile(compiler, variant.flags, target):
                return _open(target, variant, "compiled")
        except (OSError, AttributeError, subprocess.SubprocessError) as err:
            log.warning("no compiled loops (%s)", err)
    log.warning("compiling %s failed: the batched engines run in torch", SOURCES)
    _why_not = f"{compiler} failed to compile the loops"
    return None


@cache
def library() -> ctypes.CDLL | None:
    """The compiled ``SOURCES`` (found prebuilt or compiled on first use), or None: use torch."""
    global _loaded, _why_not
    _why_not = "ILPO_NATIVE=0"
    _loaded = _find_or_compile() if enabled() else None
    return None if _loaded is None else _loaded.lib


def loaded() -> Loaded | None:
    """What ``library()`` loaded (None: torch)."""
    library()
    return _loaded


@lru_cache(maxsize=8)  # /api/health asks every few seconds; a rebuilt file is a new key
def _file_hash(path: Path, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def probe() -> NativeReport:
    """What a run's process would load, without loading or compiling anything (and without
    torch: the service's ``/api/health`` asks): the best runnable variant found built, or a
    compile on first use, or torch and why."""
    if not enabled():
        return NativeReport(path="torch", reason="ILPO_NATIVE=0")
    for variant in (v for v in variants() if runnable(v)):
        for directory in search_path():
            path = directory / file_name(variant)
            if path.is_file():
                stat = path.stat()
                digest = _file_hash(path, stat.st_mtime_ns, stat.st_size)
                return NativeReport(
                    path="native", variant=variant.name, sha256=digest, origin="prebuilt"
                )
    if _compiler() is None:
        return NativeReport(path="torch", reason="no prebuilt library and no C compiler")
    return NativeReport(path="native", origin="compiled on first use")


# The loops themselves (torch tensors in, torch tensors out) live in ``ops``: importing this
# package costs no torch import, so the service can ``probe()``.
_OPS = (
    "takes", "report", "knows_latent_model", "knows_arn", "arn_greedy", "arn_loss_grads",
    "latent_forward", "latent_step", "LatentStep", "GREEDY_ORDER", "UPDATE_ORDER", "spans",
)  # fmt: skip


def __getattr__(name: str) -> Any:
    if name in _OPS:
        from ilpo.native import ops

        return getattr(ops, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
