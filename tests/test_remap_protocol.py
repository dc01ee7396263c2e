"""Remapping protocols (separate-eval, original) and observation maps, single and batched."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import pytest
import torch

import ilpo.remapping.single as single
from ilpo.config import RemapConfig
from ilpo.experts.normalization import observation_map
from ilpo.networks.vector import LatentModel
from ilpo.remapping.batched import final_evaluation_batched, remap_batched
from ilpo.remapping.single import final_evaluation, remap_actions, restart_seed
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import MemorySink


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def model(obs_dim: int, n_latents: int = 3) -> LatentModel:
    torch.manual_seed(5)
    return LatentModel(obs_dim, n_latents)


class ResetLog(gym.Wrapper):
    def __init__(self, env: gym.Env, log: list[int | None]) -> None:
        super().__init__(env)
        self.log = log

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        self.log.append(seed)
        return self.env.reset(seed=seed, options=options)


@pytest.mark.parametrize("protocol", ["separate-eval", "original"])
def test_original_restarts_the_training_env_after_each_evaluation(
    protocol: str, monkeypatch
) -> None:
    resets: list[int | None] = []
    make = single.make_env
    monkeypatch.setattr(single, "make_env", lambda *a, **k: ResetLog(make(*a, **k), resets))
    config = RemapConfig(
        steps=100, eval_every=20, batch_size=8, final_episodes=1, protocol=protocol
    )
    result = remap_actions(
        model(2), "MountainCar-v0", config, seed=3, sink=MemorySink(), callback=Callback(),
        log_every=20,
    )  # fmt: skip
    if protocol == "original":
        assert resets == [3] + [restart_seed(3, step) for step in (20, 40, 60, 80, 100)]
    else:
        assert resets == [3]  # 100 steps: no episode of MountainCar's 200 ends
    assert [s for s, _ in result.return_curve] == [0, 20, 40, 60, 80, 100]
    assert result.train_episode_returns == []  # cut segments are no episodes


@pytest.mark.parametrize(
    ("env_id", "obs_dim", "space", "protocol"),
    [
        ("MountainCar-v0", 2, "expert", "original"),
        ("Acrobot-v1", 6, "expert", "separate-eval"),
        ("ilpo/Wimblepong-v0", 6, "raw", "original"),
    ],
)
def test_batched_remapping_equals_single_under_each_protocol_and_map(
    env_id: str, obs_dim: int, space: str, protocol: str
) -> None:
    from tests.test_remap_batched import assert_same_run

    obs_map = observation_map(space, env_id)
    net = model(obs_dim)
    # two evaluations (one mid-run, where "original" restarts the training env) and a final
    # one: an untrained agent's Acrobot evaluation runs all 500 steps, so each one counts
    config = RemapConfig(steps=60, eval_every=30, batch_size=8, final_episodes=1, protocol=protocol)
    (results,) = remap_batched([net], env_id, config, [[7, 8]], observation=obs_map)
    (finals,) = final_evaluation_batched(
        [net], [[r.arn for r in results]], env_id, 1, seeds=[[7, 8]], observation=obs_map
    )
    for r, seed in enumerate([7, 8]):
        one = remap_actions(
            net, env_id, config, seed=seed, sink=MemorySink(), callback=Callback(),
            log_every=20, observation=obs_map,
        )  # fmt: skip
        assert_same_run(results[r], one)
        assert finals[r] == final_evaluation(
            net, one.arn, env_id, 1, seed=seed, callback=Callback(), observation=obs_map
        )
