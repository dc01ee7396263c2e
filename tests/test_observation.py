"""The run's observation space: one map for the dataset, the models, remapping and evaluation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

import ilpo.remapping.batched as batched
import ilpo.remapping.evaluate as evaluate
import ilpo.remapping.single as single
from ilpo.config import RunConfig
from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import make_env
from ilpo.environments.vector import make_vector_env
from ilpo.experts.normalization import observation_map
from ilpo.running.pipeline import run_pipeline
from ilpo.testing import tiny_run_config


def test_expert_space_is_the_experts_frozen_vecnormalize() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ilpo.experts.policy import load_expert

    m = observation_map("expert", "MountainCar-v0")
    assert m is not None and m.clip == 10.0
    meta = load_expert("MountainCar-v0").meta
    venv = VecNormalize(DummyVecEnv([lambda: make_env("MountainCar-v0")]), norm_reward=False)
    venv.obs_rms.mean = np.asarray(meta["obs_mean"])
    venv.obs_rms.var = np.asarray(meta["obs_var"])
    raw = np.array([[-0.5, 0.0], [0.5, 0.07], [-1.2, -0.07]])
    assert np.allclose(m.apply(raw), venv.normalize_obs(raw), atol=1e-6)
    assert observation_map("expert", "ilpo/MountainCarStochastic-v0") == m  # the base's expert
    assert observation_map("raw", "MountainCar-v0") is None


def test_standardized_space_is_the_datasets_mean_and_std() -> None:
    states = np.array([[0.0, 1.0, 5.0], [2.0, 3.0, 5.0], [4.0, 5.0, 5.0]])
    m = observation_map("standardized", "Acrobot-v1", states)
    assert m is not None
    out = m.apply(states)
    assert np.allclose(out[:, :2].mean(axis=0), 0) and np.allclose(out[:, :2].std(axis=0), 1)
    assert np.allclose(out[:, 2], 0)  # a constant dimension: centred, not divided by 0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"observation": "normalized"}, "Input should be 'raw', 'expert' or 'standardized'"),
        ({"env": "CartPole-v1", "observation": "expert"}, "has no observation statistics"),
        ({"env": "ilpo/Wimblepong-v0", "observation": "expert"}, "has no observation statistics"),
        ({"env": "ilpo/PongPixels-v0", "observation": "standardized"}, "observe raw pixels"),
        ({"prior_features": "pca"}, "Input should be 'raw', 'standardized' or 'no-binary'"),
        ({"remap": {"protocol": "ilpo"}}, "Input should be 'separate-eval' or 'original'"),
    ],
)
def test_bad_settings_are_refused_with_the_reason(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        RunConfig(**changes)


def test_the_wrappers_apply_the_map_to_every_observation() -> None:
    m = observation_map("expert", "MountainCar-v0")
    assert m is not None
    raw_env, env = make_env("MountainCar-v0"), make_env("MountainCar-v0", observation=m)
    r, _ = raw_env.reset(seed=4)
    o, _ = env.reset(seed=4)
    assert np.array_equal(o, m.apply(r))
    for t in range(60):
        r, *_ = raw_env.step(t % 3)
        o, *_ = env.step(t % 3)
        assert np.array_equal(o, m.apply(r))
    raw_venv, venv = make_vector_env("MountainCar-v0", 2), make_vector_env("MountainCar-v0", 2, m)
    assert np.array_equal(venv.reset(seed=[1, 2])[0], m.apply(raw_venv.reset(seed=[1, 2])[0]))
    finals = 0
    for _ in range(210):  # past the 200-step limit: final observations are mapped too
        r, *_, raw_info = raw_venv.step(np.array([2, 0]))
        o, *_, info = venv.step(np.array([2, 0]))
        assert np.array_equal(o, m.apply(r))
        if "final_obs" in info:
            for i in np.flatnonzero(info["_final_obs"]):
                finals += 1
                assert np.array_equal(info["final_obs"][i], m.apply(raw_info["final_obs"][i]))
    assert finals == 2


def test_recording_remapping_and_evaluation_use_one_map(tmp_path: Path, monkeypatch) -> None:
    seen: dict[str, list[ObservationMap | None]] = {"env": [], "episodes": [], "vector": []}
    make, make_vec, episodes = evaluate.make_env, batched.make_vector_env, single.run_episodes

    def spy_env(env_id: str, seed: int | None = None, observation=None):
        seen["env"].append(observation)
        return make(env_id, seed=seed, observation=observation)

    def spy_episodes(env_id: str, act, n: int, seed: int, observation=None):
        seen["episodes"].append(observation)
        return episodes(env_id, act, n, seed, observation=observation)

    def spy_vector(env_id: str, n: int, observation=None):
        seen["vector"].append(observation)
        return make_vec(env_id, n, observation)

    monkeypatch.setattr(single, "make_env", spy_env)  # the training environment
    monkeypatch.setattr(single, "run_episodes", spy_episodes)  # the learner's evaluations
    monkeypatch.setattr(batched, "make_vector_env", spy_vector)
    config = tiny_run_config(
        env="MountainCar-v0", observation="expert", dataset_size=300,
        remap={"steps": 40, "eval_every": 20, "final_episodes": 1},
    )  # fmt: skip
    expected = observation_map("expert", "MountainCar-v0")
    from ilpo.running.pipeline import PhaseTimer, prepare_data
    from ilpo.training.callbacks import Callback

    data = prepare_data(config, tmp_path / "data", Callback(), PhaseTimer())
    assert data.observation == expected
    from ilpo.data.datasets import get_dataset

    raw, _, _ = get_dataset(config.dataset_config(), root=tmp_path / "data")
    assert expected is not None
    assert np.array_equal(data.transitions.states, expected.apply(raw.transitions.states))
    assert np.array_equal(data.transitions.next_states, expected.apply(raw.transitions.next_states))
    assert data.probe is not None  # the probe's random slice of states, as the model sees them
    mapped = {tuple(row) for row in expected.apply(raw.transitions.states).tolist()}
    assert all(tuple(row) in mapped for row in data.probe.states.numpy().tolist())
    summary = run_pipeline(config, tmp_path / "single", data_root=tmp_path / "data")
    assert summary.status == "succeeded"
    # Training env, evaluation episodes along the curve and the final episodes: one map.
    # (The expert's and the random references act on raw states: the expert normalises itself.)
    assert seen["env"] == [expected]
    assert len(seen["episodes"]) == 4 and all(m == expected for m in seen["episodes"])

    from ilpo.running.group import run_group

    summaries = run_group(
        config, [0, 1], [tmp_path / "g0", tmp_path / "g1"], data_root=tmp_path / "data"
    )
    assert all(s.status == "succeeded" for s in summaries)
    assert len(seen["vector"]) >= 2 and all(m == expected for m in seen["vector"])
