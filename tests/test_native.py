"""The compiled loops (ilpo.native) give torch's greedy actions and ARN gradients, and never
are a must."""

from __future__ import annotations

import copy
import ctypes
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from app_fixtures import missing_service

from ilpo import native
from ilpo.losses import expectation_loss, min_loss, pretrain_loss
from ilpo.networks.vector import ActionRemapper
from ilpo.remapping.batched import ArnStack
from ilpo.training.ensemble import LatentEnsemble


@pytest.fixture(autouse=True)
def _fresh_library() -> Iterator[None]:
    native.library.cache_clear()  # each test sees its own environment variables
    # the loops serve one torch thread only (native.takes): the tests here check them
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
    native.library.cache_clear()


def no_prebuilt(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Nothing built ahead of time is found: library() compiles (or not) into the cache."""
    monkeypatch.delenv("ILPO_NATIVE_PATH", raising=False)
    monkeypatch.setattr(native, "PREBUILT_DIR", tmp_path / "no-prebuilt")


def compiled() -> bool:
    if shutil.which("cc") is None:
        # optional for users; under scripts/test.sh (whose setup compiles box2d with it) a failure
        missing_service("no C compiler (cc): the compiled loop is optional")
    assert native.library() is not None, "cc is there, so greedy.c and update.c must compile"
    return True


def stack(n: int, obs_dim: int, n_latents: int, n_actions: int, seed: int = 0) -> ArnStack:
    torch.manual_seed(seed)
    return ArnStack([ActionRemapper(obs_dim, n_latents, n_actions) for _ in range(n)])


@pytest.mark.parametrize(
    ("obs_dim", "n_latents", "n_actions", "rows"),
    [(2, 3, 3, 1), (4, 2, 2, 2), (8, 5, 4, 3), (6, 3, 3, 1)],
)
def test_compiled_greedy_actions_are_torchs(
    obs_dim: int, n_latents: int, n_actions: int, rows: int
) -> None:
    compiled()
    arns = stack(7, obs_dim, n_latents, n_actions)
    states = torch.randn(7, rows, obs_dim) * 3
    latents = torch.randint(n_latents, (7, rows))
    with torch.no_grad():
        logits = arns(states, latents)
    expected = logits.argmax(dim=-1)
    margin = logits.topk(2, dim=-1).values.diff(dim=-1).abs()
    assert margin.min() > 1e-5  # no near tie, where the two orders of summation could disagree
    for table in (arns.z_table().detach(), None):  # a fixed stack's table, or per row
        assert torch.equal(native.arn_greedy(arns.params, states, latents, table), expected)


def test_trainable_stacks_and_views_of_a_stack_are_read_in_place() -> None:
    compiled()
    arns = stack(6, 4, 3, 2)
    for p in arns.parameters():
        p.requires_grad_(True)  # as during remapping
    part = arns.select(torch.arange(2, 5))
    states, latents = torch.randn(3, 1, 4), torch.randint(3, (3, 1))
    with torch.no_grad():
        expected = part(states, latents).argmax(dim=-1)
    assert torch.equal(part.greedy_actions(states, latents), expected)


def test_bad_input_is_refused_before_the_c_loop_reads_it() -> None:
    compiled()
    arns = stack(3, 4, 3, 2)
    states, latents = torch.randn(3, 1, 4), torch.randint(3, (3, 1))
    with pytest.raises(ValueError, match="shape"):
        native.arn_greedy(arns.params, torch.randn(3, 1, 5), latents)  # obs_dim 5, not 4
    with pytest.raises(ValueError, match="shape"):
        native.arn_greedy(arns.params, torch.randn(4, 1, 4), latents)  # 4 networks, not 3
    with pytest.raises(ValueError, match="int64"):
        native.arn_greedy(arns.params, states, latents.int())
    with pytest.raises(ValueError, match=r"lie in \[0, 3\)"):
        native.arn_greedy(arns.params, states, torch.full((3, 1), 3))
    with pytest.raises(ValueError, match="float32"):
        native.arn_greedy(arns.params, states.double(), latents)
    empty = native.arn_greedy(
        arns.params, torch.randn(3, 0, 4), torch.zeros((3, 0), dtype=torch.int64)
    )
    assert empty.shape == (3, 0)


def torch_loss_and_grads(
    arns: ArnStack, states: torch.Tensor, actions: torch.Tensor, latents: torch.Tensor
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Autograd's answer: each network's mean cross-entropy, and the gradient of their sum."""
    params = {name: p.detach().clone().requires_grad_(True) for name, p in arns.params.items()}
    twin = copy.copy(arns)
    twin.params = params
    logits = twin(states, latents)
    losses = F.cross_entropy(logits.transpose(1, 2), actions, reduction="none").mean(dim=1)
    losses.sum().backward()
    return losses.detach(), {name: p.grad for name, p in params.items()}  # type: ignore[misc]


@pytest.mark.parametrize(
    ("obs_dim", "n_latents", "n_actions", "batch"),
    # the paper's MountainCar batch; rows, latents and actions off the kernel's blocks of 8 and
    # 6; more than 8 latents and actions (their vector paths)
    [(2, 3, 3, 32), (4, 2, 2, 7), (8, 5, 9, 13), (6, 11, 3, 1), (3, 9, 17, 40)],
)
@pytest.mark.parametrize("native_on", [True, False])  # the compiled loop, torch's by hand
def test_the_update_gives_autograds_losses_and_gradients(
    obs_dim: int, n_latents: int, n_actions: int, batch: int, native_on: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    if native_on:
        compiled()
    else:
        monkeypatch.setenv("ILPO_NATIVE", "0")
        assert native.library() is None
    arns = stack(5, obs_dim, n_latents, n_actions)
    for p in arns.parameters():
        p.requires_grad_(True)  # as during remapping
    states = torch.randn(5, batch, obs_dim) * 3
    actions = torch.randint(n_actions, (5, batch))
    latents = torch.randint(n_latents, (5, batch))
    expected, expected_grads = torch_loss_and_grads(arns, states, actions, latents)
    losses = arns.loss_and_grads(states, actions, latents)
    torch.testing.assert_close(losses, expected, rtol=1e-5, atol=1e-6)
    for name, p in arns.params.items():
        torch.testing.assert_close(p.grad, expected_grads[name], rtol=1e-4, atol=1e-6, msg=name)


def test_bad_input_is_refused_before_the_compiled_update_reads_it() -> None:
    compiled()
    arns = stack(3, 4, 3, 2)
    grads = {name: torch.zeros_like(p) for name, p in arns.params.items()}
    states, actions, latents = torch.randn(3, 5, 4), torch.randint(2, (3, 5)), torch.ones(3, 5)
    latents = latents.long()
    with pytest.raises(ValueError, match="shape"):
        native.arn_loss_grads(arns.params, grads, torch.randn(3, 5, 6), actions, latents)
    with pytest.raises(ValueError, match=r"actions must lie in \[0, 2\)"):
        native.arn_loss_grads(arns.params, grads, states, torch.full((3, 5), 2), latents)
    with pytest.raises(ValueError, match=r"latents must lie in \[0, 3\)"):
        native.arn_loss_grads(arns.params, grads, states, actions, latents - 2)
    with pytest.raises(ValueError, match="int64"):
        native.arn_loss_grads(arns.params, grads, states, actions.int(), latents)
    with pytest.raises(ValueError, match=r"fc2\.weight's gradient"):
        bad = dict(grads, **{"fc2.weight": grads["fc2.weight"].transpose(1, 2)})
        native.arn_loss_grads(arns.params, bad, states, actions, latents)
    with pytest.raises(ValueError, match="at least one row"):
        empty = torch.zeros((3, 0), dtype=torch.int64)
        native.arn_loss_grads(arns.params, grads, torch.randn(3, 0, 4), empty, empty)
    assert all(not g.any() for g in grads.values())  # nothing was written


@dataclass(frozen=True)
class BaselineBuild:
    cache: Path
    first: native.Loaded
    """What the first library() call, on an empty cache, loaded."""


@pytest.fixture(scope="module")
def baseline_build(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BaselineBuild]:
    """The baseline variant (x86-64: SSE2, no FMA; what a CPU with no extension at all
    runs) compiled once into an empty cache, for the two tests below: one compile, not two."""
    compiled()
    cache = tmp_path_factory.mktemp("baseline-cache")
    with pytest.MonkeyPatch.context() as patch:
        baseline(patch, cache)
        native.library.cache_clear()
        assert native.library() is not None
        first = native.loaded()
        assert first is not None
        native.library.cache_clear()
    yield BaselineBuild(cache, first)


def baseline(monkeypatch: pytest.MonkeyPatch, cache: Path) -> None:
    """No prebuilt library, ``cache`` as the cache, and a CPU with no extension at all."""
    no_prebuilt(monkeypatch, cache)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    monkeypatch.setattr(native, "cpu_flags", frozenset)


def test_it_compiles_once_into_the_cache(
    baseline_build: BaselineBuild, monkeypatch: pytest.MonkeyPatch
) -> None:
    (built,) = (baseline_build.cache / "ilpo-studio" / "native").glob("ilpo-native-*.so")
    first = baseline_build.first
    assert first.origin == "compiled" and first.path == built
    baseline(monkeypatch, baseline_build.cache)
    stamp = built.stat().st_mtime_ns
    native.library.cache_clear()
    assert native.library() is not None
    assert built.stat().st_mtime_ns == stamp  # loaded, not compiled again
    assert native.loaded().origin == "prebuilt"  # type: ignore[union-attr]
    assert native.loaded().path == built  # type: ignore[union-attr]


def test_a_build_without_march_native_gives_the_same(
    baseline_build: BaselineBuild, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The baseline variant (x86-64: SSE2, no FMA), which any CPU of the architecture runs,
    builds loops that agree too: a CPU without AVX2 and FMA loads it."""
    baseline(monkeypatch, baseline_build.cache)
    native.library.cache_clear()
    assert native.library() is not None
    assert native.loaded().variant == native.variants()[-1].name  # type: ignore[union-attr]
    assert baseline_build.first.variant == native.variants()[-1].name
    arns = stack(4, 3, 9, 5)
    for p in arns.parameters():
        p.requires_grad_(True)
    states, actions = torch.randn(4, 11, 3), torch.randint(5, (4, 11))
    latents = torch.randint(9, (4, 11))
    expected, expected_grads = torch_loss_and_grads(arns, states, actions, latents)
    torch.testing.assert_close(arns.loss_and_grads(states, actions, latents), expected)
    for name, p in arns.params.items():
        torch.testing.assert_close(p.grad, expected_grads[name], rtol=1e-4, atol=1e-6, msg=name)
    with torch.no_grad():
        greedy = arns(states[:, :1], latents[:, :1]).argmax(dim=-1)
    assert torch.equal(arns.greedy_actions(states[:, :1], latents[:, :1]), greedy)


@pytest.mark.parametrize(
    ("variable", "value"),
    [("ILPO_NATIVE", "0"), ("CC", "no-such-compiler"), ("CC", "false")],  # off, none, failing
)
def test_without_the_compiled_loop_torch_gives_the_same_actions(
    variable: str, value: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    no_prebuilt(monkeypatch, tmp_path)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # nothing compiled before
    monkeypatch.setenv(variable, value)
    assert native.library() is None
    assert native.report().path == "torch"
    arns = stack(5, 4, 3, 2)
    states, latents = torch.randn(5, 1, 4), torch.randint(3, (5, 1))
    with torch.no_grad():
        expected = arns(states, latents).argmax(dim=-1)
    assert torch.equal(arns.greedy_actions(states, latents), expected)


@pytest.mark.parametrize(
    ("obs_dim", "n_latents", "batch", "width"),
    # the paper's batch; rows and latents off the kernel's blocks; more than 8 latents
    [(2, 3, 32, 128), (4, 2, 7, 16), (8, 11, 13, 24)],
)
@pytest.mark.parametrize(
    "objective",
    ["latent", "guided", "pretrain"],  # Eqs. 5 + 6; + 0.7 x Eq. 9 (Eq. 10); Eq. 9 alone
)
def test_compiled_latent_step_gives_autograds_losses_and_gradients(
    obs_dim: int, n_latents: int, batch: int, width: int, objective: str
) -> None:
    compiled()
    ensemble = LatentEnsemble.from_seeds([0, 1, 2], obs_dim, n_latents, width=width)
    params = [ensemble.params[name.replace(".", "__")].detach() for name in ensemble.names]
    states, deltas = torch.randn(3, batch, obs_dim), torch.randn(3, batch, obs_dim)
    labels = torch.randint(n_latents, (3, batch))
    # the stacked layers through autograd (LatentEnsemble's encode and heads) and
    # ilpo.losses as the reference
    twin = copy.deepcopy(ensemble)
    code = twin.encode(states)
    logits, predictions = twin.policy_logits(code), twin.predict_deltas(code)
    probs = logits.softmax(dim=-1)
    l_min, winners = min_loss(deltas, predictions)
    l_exp = expectation_loss(deltas, probs, predictions)
    dyn, pol = pretrain_loss(deltas, predictions, labels, probs)
    coefficients = {"latent": (1.0, 1.0, 0.0), "guided": (1.0, 1.0, 0.7)}.get(
        objective, (0.0, 0.0, 1.0)
    )
    c_min, c_exp, c_pre = coefficients
    (c_min * l_min + c_exp * l_exp + c_pre * (dyn + pol)).sum().backward()
    grads = [torch.full_like(p, float("nan")) for p in params]  # every element is written
    step = native.latent_step(
        params, grads, states, deltas, None if objective == "latent" else labels, coefficients
    )
    close = {"rtol": 1e-5, "atol": 1e-5}
    torch.testing.assert_close(step.logits, logits.detach(), **close)
    torch.testing.assert_close(step.probs, probs.detach(), **close)
    torch.testing.assert_close(step.predictions, predictions.detach(), **close)
    assert torch.equal(step.winners, winners)
    terms = [l_min, l_exp] + ([dyn, pol] if objective != "latent" else [0 * dyn, 0 * pol])
    expected = torch.stack([t.detach() for t in terms], dim=1).double()
    torch.testing.assert_close(step.losses, expected, **close)
    for name, got in zip(ensemble.names, grads, strict=True):
        want = twin.params[name.replace(".", "__")].grad
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5, msg=name)
    # the forward alone, as LatentEnsemble.forward runs it without gradients
    with torch.no_grad():
        alone = ensemble(states)
    torch.testing.assert_close(alone[0], logits.detach(), **close)
    torch.testing.assert_close(alone[1], predictions.detach(), **close)


# ---------------------------------------------------------------- built ahead of time

REPO = Path(__file__).resolve().parents[1]
GREEDY_CHECK = """
import sys, torch
torch.set_num_threads(1)
from ilpo import native
from ilpo.networks.vector import ActionRemapper
from ilpo.remapping.batched import ArnStack
torch.manual_seed(0)
arns = ArnStack([ActionRemapper(4, 3, 2) for _ in range(5)])
states, latents = torch.randn(5, 1, 4), torch.randint(3, (5, 1))
with torch.no_grad():
    expected = arns(states, latents).argmax(dim=-1)
if native.library() is not None:
    assert torch.equal(native.arn_greedy(arns.params, states, latents), expected)
assert torch.equal(arns.greedy_actions(states, latents), expected)
print(native.report().model_dump_json())
"""


def without_compiler(tmp_path: Path, prebuilt: Path) -> dict[str, str]:
    """An environment whose PATH has no C compiler, an empty cache, and ``prebuilt`` on the
    library's search path."""
    bare = tmp_path / "bin"  # nothing on PATH: no cc, gcc, clang (python runs by its path)
    bare.mkdir(exist_ok=True)
    return {
        **os.environ,
        "PATH": str(bare),
        "CC": "cc",
        "XDG_CACHE_HOME": str(tmp_path / "empty-cache"),
        "ILPO_NATIVE_PATH": str(prebuilt),
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }


def load_without_compiler(tmp_path: Path, prebuilt: Path) -> dict[str, str]:
    env = without_compiler(tmp_path, prebuilt)
    done = subprocess.run(
        [sys.executable, "-c", GREEDY_CHECK],
        env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_prebuilt_library_loads_with_no_compiler_on_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    compiled()
    built = native.loaded()
    assert built is not None
    prebuilt = tmp_path / "prebuilt"
    prebuilt.mkdir()
    shutil.copy(built.path, prebuilt / built.path.name)  # as `build` names it
    report = load_without_compiler(tmp_path, prebuilt)
    assert report["path"] == "native" and report["origin"] == "prebuilt"
    assert report["sha256"] == built.sha256 and report["variant"] == built.variant
    # and without it, the same environment takes torch's path (nothing to compile with);
    # library() reads the environment on each (uncached) call, so this process serves
    for name, value in without_compiler(tmp_path, tmp_path / "nothing-here").items():
        monkeypatch.setenv(name, value)
    native.library.cache_clear()
    assert native.library() is None
    arns = stack(5, 4, 3, 2)
    states, latents = torch.randn(5, 1, 4), torch.randint(3, (5, 1))
    with torch.no_grad():
        expected = arns(states, latents).argmax(dim=-1)
    assert torch.equal(arns.greedy_actions(states, latents), expected)
    report = native.report().model_dump()
    assert report["path"] == "torch"
    assert report["reason"] == "no prebuilt library and no C compiler"


def test_the_cpu_picks_the_variant_and_never_one_it_cannot_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both variants found: AVX2 + FMA loads the AVX2 one, a CPU without them the baseline
    (the files are empty: a load attempt of the wrong one would fail, not silently pass)."""
    no_prebuilt(monkeypatch, tmp_path)
    monkeypatch.setattr(platform, "machine", lambda: "x86_64")
    prebuilt = tmp_path / "prebuilt"
    prebuilt.mkdir()
    for variant in native.X86_64:
        (prebuilt / native.file_name(variant)).write_bytes(b"")
    monkeypatch.setenv("ILPO_NATIVE_PATH", str(prebuilt))
    monkeypatch.setenv("CC", "no-such-compiler")
    opened: list[str] = []

    def fake_open(path: Path, variant: native.Variant, origin: str) -> native.Loaded:
        opened.append(variant.name)
        return native.Loaded(ctypes.CDLL(None), path, variant.name, origin, "0" * 16)

    monkeypatch.setattr(native, "_open", fake_open)
    for flags, expected in [
        ("fpu sse2 avx avx2 fma bmi2", "avx2"),
        ("fpu sse2 avx fma", "x86-64"),  # FMA without AVX2 (e.g. some AMD parts)
        ("fpu sse2", "x86-64"),
    ]:
        monkeypatch.setattr(native, "cpu_flags", lambda f=flags: frozenset(f.split()))
        native.library.cache_clear()
        assert native.loaded().variant == expected  # type: ignore[union-attr]
    assert opened == ["avx2", "x86-64", "x86-64"]


def test_cpu_flags_are_the_kernels_own() -> None:
    flags = native.cpu_flags()
    if platform.machine() == "x86_64":
        assert "sse2" in flags  # every x86-64 CPU has it
    assert native.runnable(native.variants()[-1])  # the baseline runs everywhere


@pytest.mark.parametrize("threads", [2, 3, 8])  # 8 > 5 networks: one span each
def test_with_more_threads_the_seeds_are_split_and_the_bits_stay(threads: int) -> None:
    """Parallel over seeds: each span's networks compute as in one call, to the bit."""
    compiled()
    arns = stack(5, 4, 3, 2)
    states, actions, latents = (
        torch.randn(5, 7, 4),
        torch.randint(2, (5, 7)),
        torch.randint(3, (5, 7)),
    )
    model = LatentEnsemble.from_seeds([0, 1, 2, 3, 4], 4, 3, width=16)
    params = [model.params[name.replace(".", "__")].detach() for name in model.names]
    deltas, labels = torch.randn(5, 7, 4), torch.randint(3, (5, 7))
    results = []
    for n in (1, threads):
        torch.set_num_threads(n)
        assert native.takes(states) and native.report().path == "native"
        assert native.report().threads == n
        assert len(native.spans(5)) == min(n, 5)
        grads = {k: torch.zeros_like(v) for k, v in arns.params.items()}
        losses = native.arn_loss_grads(arns.params, grads, states, actions, latents)
        greedy = native.arn_greedy(arns.params, states, latents)
        latent_grads = [torch.zeros_like(p) for p in params]
        step = native.latent_step(params, latent_grads, states, deltas, labels, (1.0, 0.5, 0.25))
        results.append((losses, grads, greedy, latent_grads, step))
    torch.set_num_threads(1)
    (l1, g1, a1, lg1, s1), (l2, g2, a2, lg2, s2) = results
    assert torch.equal(l1, l2) and torch.equal(a1, a2)
    assert all(torch.equal(g1[k], g2[k]) for k in g1)
    assert all(torch.equal(x, y) for x, y in zip(lg1, lg2, strict=True))
    for name in ("logits", "probs", "predictions", "winners", "losses"):
        assert torch.equal(getattr(s1, name), getattr(s2, name)), name
    assert native.report("cuda").path == "torch"


def dockerfile_build_command() -> list[str]:
    """The build stage's `RUN python -m ilpo.native build ...` line, as argv."""
    text = (REPO / "Dockerfile").read_text()
    build_stage = text.split("FROM ", 2)[1]  # the first stage, up to the runtime's FROM
    (line,) = [x for x in build_stage.splitlines() if "-m ilpo.native build" in x]
    return shlex.split(line.removeprefix("RUN "))


def test_the_docker_build_stage_compiles_the_kernels_where_the_runtime_looks() -> None:
    argv = dockerfile_build_command()
    assert argv[:4] == ["python", "-m", "ilpo.native", "build"]
    # no DIR: the installed package's prebuilt/, inside the venv the runtime stage copies
    assert argv[4:] == []
    text = (REPO / "Dockerfile").read_text()
    assert "COPY --from=build /opt/venv /opt/venv" in text
    assert native.PREBUILT_DIR in native.search_path()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_docker_build_command_builds_what_loads_without_a_compiler(tmp_path: Path) -> None:
    """The Dockerfile's build command itself (DIR given, not to write into the checkout),
    then a process with no compiler loads its result."""
    compiled()
    argv = [sys.executable, *dockerfile_build_command()[1:], str(tmp_path / "prebuilt")]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    built = sorted(Path(p).name for p in done.stdout.split())
    assert built == sorted(native.file_name(v) for v in native.variants())
    report = load_without_compiler(tmp_path, tmp_path / "prebuilt")
    assert report["path"] == "native" and report["origin"] == "prebuilt"


@pytest.mark.slow
@pytest.mark.timeout(1800)  # two sanitized builds, then this file's tests at ASan's pace
def test_the_native_tests_pass_under_address_and_undefined_behaviour_sanitizers(
    tmp_path: Path,
) -> None:
    """Every variant built with -fsanitize=address,undefined (any report aborts), then this
    file's tests run on them in a child pytest (ASan's runtime preloaded: python is not built
    with it)."""
    compiled()
    compiler = shutil.which(os.environ.get("CC", "cc"))
    assert compiler is not None
    runtime = subprocess.run(
        [compiler, "-print-file-name=libasan.so"], capture_output=True, text=True, check=True
    ).stdout.strip()
    if not Path(runtime).is_file():
        missing_service(f"{compiler} has no AddressSanitizer runtime")
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
    sanitized = tmp_path / "sanitized"
    native.build(sanitized, extra_flags=flags)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "ILPO_NATIVE_PATH": str(sanitized),
        "LD_PRELOAD": runtime,
        # python and torch leak by design at exit, and torch's own code is not instrumented
        "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1:halt_on_error=1",
        "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
    }
    check = subprocess.run(
        [sys.executable, "-c", "from ilpo import native; print(native.loaded().path)"],
        env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert check.returncode == 0, check.stderr
    assert Path(check.stdout.strip()).parent == sanitized
    done = subprocess.run(
        [
            sys.executable, "-m", "pytest", "-q", "-x", "-n", "0", "-p", "no:cacheprovider",
            str(Path(__file__)), "-m", "not slow",
        ],
        env=env, capture_output=True, text=True, timeout=1500, check=False, cwd=REPO,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    assert "passed" in done.stdout and " failed" not in done.stdout


def test_summaries_name_the_path_and_old_ones_still_read() -> None:
    from ilpo.summary import SUMMARY_VERSION, read_summary

    old = read_summary('{"version": 2, "status": "succeeded", "final_return": 9.5}')
    assert old.native is None and old.final_return == 9.5  # written before the field
    torch.set_num_threads(1)
    new = read_summary(
        f'{{"version": {SUMMARY_VERSION}, "native": {native.report().model_dump_json()}}}'
    )
    assert new.native == native.report()
