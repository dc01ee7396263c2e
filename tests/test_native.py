"""The compiled loops (ilpo.native) give torch's greedy actions and ARN gradients, and never
are a must."""

from __future__ import annotations

import copy
import shutil
from collections.abc import Iterator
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
    yield
    native.library.cache_clear()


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


def test_it_compiles_once_into_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    compiled()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    native.library.cache_clear()
    assert native.library() is not None
    (built,) = (tmp_path / "ilpo-studio" / "native").glob("arn-*.so")
    stamp = built.stat().st_mtime_ns
    native.library.cache_clear()
    assert native.library() is not None
    assert built.stat().st_mtime_ns == stamp  # loaded, not compiled again


def test_a_build_without_march_native_gives_the_same(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The fallback flags (plain -O3: SSE2 on x86-64, no FMA) build loops that agree too."""
    compiled()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(native, "_FLAGS", (["-O3"],))
    native.library.cache_clear()
    assert native.library() is not None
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
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # nothing compiled before
    monkeypatch.setenv(variable, value)
    assert native.library() is None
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
