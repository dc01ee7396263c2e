"""The compiled greedy loop (ilpo.native) gives torch's greedy actions, and never is a must."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from app_fixtures import missing_service

from ilpo import native
from ilpo.models import ActionRemapper
from ilpo.remap_batched import ArnStack


@pytest.fixture(autouse=True)
def _fresh_library() -> Iterator[None]:
    native.library.cache_clear()  # each test sees its own environment variables
    yield
    native.library.cache_clear()


def compiled() -> bool:
    if shutil.which("cc") is None:
        # optional for users; under scripts/test.sh (whose setup compiles box2d with it) a failure
        missing_service("no C compiler (cc): the compiled loop is optional")
    assert native.library() is not None, "cc is there, so greedy.c must compile"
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


def test_it_compiles_once_into_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    compiled()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    native.library.cache_clear()
    assert native.library() is not None
    (built,) = (tmp_path / "ilpo-studio" / "native").glob("greedy-*.so")
    stamp = built.stat().st_mtime_ns
    native.library.cache_clear()
    assert native.library() is not None
    assert built.stat().st_mtime_ns == stamp  # loaded, not compiled again


@pytest.mark.parametrize(
    ("variable", "value"),
    [("ILPO_NATIVE", "0"), ("CC", "no-such-compiler"), ("CC", "false")],  # off, none, failing
)
def test_without_the_compiled_loop_torch_gives_the_same_actions(
    variable: str, value: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # nothing compiled before
    monkeypatch.setenv(variable, value)
    assert native.library() is None
    arns = stack(5, 4, 3, 2)
    states, latents = torch.randn(5, 1, 4), torch.randint(3, (5, 1))
    with torch.no_grad():
        expected = arns(states, latents).argmax(dim=-1)
    assert torch.equal(arns.greedy_actions(states, latents), expected)
