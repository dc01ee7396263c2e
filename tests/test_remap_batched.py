"""Batched remapping runs exactly the runs that remap_actions runs one by one."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import ilpo.remapping.batched as remap_batched_module
from ilpo import native
from ilpo.config import RemapConfig
from ilpo.environments.vector import ARRAY_ENVS
from ilpo.networks.vector import ActionRemapper, LatentModel
from ilpo.remapping.batched import (
    ArnStack,
    LatentStack,
    final_evaluation_batched,
    greedy_episodes,
    remap_batched,
)
from ilpo.remapping.single import RemapResult, final_evaluation, remap_actions
from ilpo.training.callbacks import Callback, TrainingStopped
from ilpo.training.sinks import MemorySink

# two evaluations (mid-run and at the end) and two final episodes: the greedy episodes are
# most of the cost here (MountainCar's run all 200 steps)
CONFIG = RemapConfig(steps=120, eval_every=60, batch_size=8, final_episodes=2)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    # As run_pipeline does (RunConfig.threads): the networks are small, threads only contend.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def latent_models(obs_dim: int, latents: list[int]) -> list[LatentModel]:
    models = []
    for m, n_latents in enumerate(latents):
        torch.manual_seed(100 + m)
        models.append(LatentModel(obs_dim, n_latents))
    return models


def assert_same_run(batched: RemapResult, single: RemapResult) -> None:
    assert batched.return_curve == single.return_curve
    assert batched.zstar_counts == single.zstar_counts
    assert batched.train_episode_returns == single.train_episode_returns
    assert isinstance(batched.arn, ActionRemapper) and not batched.arn.training
    # Stacked products add in another order; Adam's normalised steps (lr 2e-3) carry such
    # rounding differences along, so the weights agree to a tenth of one step.
    ours, theirs = batched.arn.state_dict(), single.arn.state_dict()
    for name in theirs:
        torch.testing.assert_close(ours[name], theirs[name], rtol=1e-3, atol=2e-4, msg=name)


@pytest.mark.parametrize(
    ("env_id", "obs_dim", "latents", "chunk_bytes", "compiled"),
    [
        ("CartPole-v1", 4, [2, 3], None, True),  # the |Z| = 3 model is in a group of its own
        ("ilpo/MountainCarStochastic-v0", 2, [3], None, True),
        ("ilpo/MountainCarStochastic-v0", 2, [3], None, False),  # greedy passes in torch
        ("CartPole-v1", 4, [2, 2, 2], 1, True),  # greedy episodes a model at a time
    ],
)
def test_batched_runs_equal_remap_actions_run_by_run(
    env_id: str, obs_dim: int, latents: list[int], chunk_bytes: int | None, compiled: bool,
    monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest,
) -> None:  # fmt: skip
    # ilpo.native's compiled greedy loop where cc is found, torch's passes without it
    monkeypatch.setenv("ILPO_NATIVE", "1" if compiled else "0")
    native.library.cache_clear()
    request.addfinalizer(native.library.cache_clear)
    if chunk_bytes is not None:
        monkeypatch.setattr(remap_batched_module, "GREEDY_CHUNK_BYTES", chunk_bytes)
    models = latent_models(obs_dim, latents)
    seeds = [[m, m + 100_003] for m in range(len(models))]
    sinks = [MemorySink() for _ in models]
    results = remap_batched(models, env_id, CONFIG, seeds, sinks=sinks, log_every=10)
    finals = final_evaluation_batched(
        models, [[r.arn for r in row] for row in results], env_id, CONFIG.final_episodes,
        seeds=seeds,
    )  # fmt: skip

    for m, model in enumerate(models):
        for r, seed in enumerate(seeds[m]):
            sink = MemorySink()
            single = remap_actions(
                model, env_id, CONFIG, seed=seed, sink=sink, callback=Callback(), log_every=10
            )
            assert_same_run(results[m][r], single)
            assert finals[m][r] == final_evaluation(
                model, single.arn, env_id, CONFIG.final_episodes, seed=seed, callback=Callback()
            )
            if r == 0:  # the first run of each model streams the same metrics
                assert sinks[m].metric_keys() == sink.metric_keys()
                for key in sink.metric_keys():
                    ours, theirs = sinks[m].series(key), sink.series(key)
                    assert [s for s, _ in ours] == [s for s, _ in theirs], key
                    np.testing.assert_allclose(
                        [v for _, v in ours], [v for _, v in theirs], rtol=1e-4, err_msg=key
                    )
    # each run has its own ARN, not a shared one
    assert not torch.equal(results[0][0].arn.fc1.weight, results[0][1].arn.fc1.weight)


def test_greedy_episodes_in_chunks_equal_one_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    models = latent_models(4, [3, 3, 3, 3, 3])
    torch.manual_seed(7)
    arns = ArnStack([ActionRemapper(4, 3, 2) for _ in range(10)])  # 2 per model
    seeds = list(range(500, 520))  # 2 episodes per ARN
    whole = greedy_episodes("CartPole-v1", LatentStack(models), arns, seeds)
    assert len(set(whole.tolist())) > 3  # episodes of different lengths: a mix-up would show
    for chunk_bytes in (1, 1_200_000):  # one model, then two per chunk (5 = 2 + 2 + 1)
        monkeypatch.setattr(remap_batched_module, "GREEDY_CHUNK_BYTES", chunk_bytes)
        chunked = greedy_episodes("CartPole-v1", LatentStack(models), arns, seeds)
        np.testing.assert_array_equal(chunked, whole)


def test_arn_stack_computes_each_arn_and_writes_weights_back() -> None:
    torch.manual_seed(0)
    arns = [ActionRemapper(4, 3, 2) for _ in range(3)]
    stack = ArnStack(arns)
    states, z = torch.randn(3, 5, 4), torch.randint(3, (3, 5))
    with torch.no_grad():
        expected = torch.stack([arn(states[n], z[n]) for n, arn in enumerate(arns)])
        torch.testing.assert_close(stack(states, z), expected)
    copies = [ActionRemapper(4, 3, 2) for _ in range(3)]
    stack.copy_to(copies)
    for arn, copy in zip(arns, copies, strict=True):
        for p, q in zip(arn.state_dict().values(), copy.state_dict().values(), strict=True):
            torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_arn_stack_hand_written_gradients_are_autograds() -> None:
    torch.manual_seed(1)
    stack = ArnStack([ActionRemapper(4, 3, 2).double() for _ in range(3)], trainable=True)
    states = torch.randn(3, 8, 4, dtype=torch.float64)
    actions, z = torch.randint(2, (3, 8)), torch.randint(3, (3, 8))
    logits = stack(states, z)
    expected = F.cross_entropy(logits.flatten(0, 1), actions.flatten(), reduction="none")
    expected = expected.view(3, 8).mean(dim=1)
    wanted = torch.autograd.grad(expected.sum(), stack.parameters())
    losses = stack.loss_and_grads(states, actions, z)
    torch.testing.assert_close(losses, expected.detach())
    for name, p, grad in zip(stack.params, stack.parameters(), wanted, strict=True):
        torch.testing.assert_close(p.grad, grad, msg=name)
    stack.loss_and_grads(states, actions, z)  # the buffers are overwritten, not accumulated
    for p, grad in zip(stack.parameters(), wanted, strict=True):
        torch.testing.assert_close(p.grad, grad)


class StopAt(Callback):
    def __init__(self, step: int) -> None:
        self.step, self.seen = step, 0

    def on_step(self, phase: str, step: int, total: int) -> bool:
        self.seen = step
        return step < self.step


def test_a_callback_stops_the_whole_batch() -> None:
    models = latent_models(4, [2, 2])
    callbacks = [Callback(), StopAt(5)]
    config = RemapConfig(steps=50, eval_every=50, batch_size=4)
    with pytest.raises(TrainingStopped):
        remap_batched(models, "CartPole-v1", config, [[0], [1]], callbacks=callbacks)
    assert callbacks[1].seen == 5


def test_inputs_are_checked() -> None:
    models = latent_models(4, [2])
    with pytest.raises(ValueError, match="seed lists"):
        remap_batched(models, "CartPole-v1", CONFIG, [[0], [1]])
    with pytest.raises(ValueError, match="at least one"):
        remap_batched(models, "CartPole-v1", CONFIG, [[]])


@pytest.mark.parametrize(
    ("env_id", "obs_dim", "array"),
    [("ilpo/Pong-v0", 6, True), ("LunarLander-v3", 8, False)],
)
def test_pong_and_the_fallback_environments_give_remap_actions_runs(
    env_id: str, obs_dim: int, array: bool
) -> None:
    # Pong steps as arrays (PongVectorEnv), LunarLander as a SyncVectorEnv of make_env: both
    # give the runs remap_actions gives.
    assert (env_id in ARRAY_ENVS) == array
    (model,) = latent_models(obs_dim, [3])
    config = RemapConfig(steps=40, eval_every=20, batch_size=8, final_episodes=1)
    (results,) = remap_batched([model], env_id, config, [[7, 8]])
    (finals,) = final_evaluation_batched(
        [model], [[r.arn for r in results]], env_id, 1, seeds=[[7, 8]]
    )
    for r, seed in enumerate([7, 8]):
        single = remap_actions(
            model, env_id, config, seed=seed, sink=MemorySink(), callback=Callback(),
            log_every=20,
        )  # fmt: skip
        assert_same_run(results[r], single)
        assert finals[r] == final_evaluation(
            model, single.arn, env_id, 1, seed=seed, callback=Callback()
        )
