"""Recording, the dataset file format and its validation."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ilpo.config import DatasetConfig
from ilpo.data.datasets import (
    DatasetError,
    get_dataset,
    list_cached,
    load_dataset,
    record_dataset,
    save_dataset,
)
from ilpo.testing import synthetic_dataset


@pytest.fixture(scope="module")
def cartpole_noisy():
    return record_dataset(
        DatasetConfig(env="CartPole-v1", expert="noisy", noise=0.5, size=700, seed=3)
    )


def test_recording_keeps_episodes_contiguous_and_never_crosses_a_reset(cartpole_noisy) -> None:
    t = cartpole_noisy.transitions
    same_episode = t.episodes[1:] == t.episodes[:-1]
    # within an episode s'_i is s_{i+1}; at a boundary the next state is a fresh reset
    assert np.array_equal(t.next_states[:-1][same_episode], t.states[1:][same_episode])
    assert not np.allclose(t.next_states[:-1][~same_episode], t.states[1:][~same_episode])
    assert cartpole_noisy.metadata.n_episodes > 1
    assert len(cartpole_noisy) == 700


def test_noisy_expert_takes_random_actions_at_about_the_configured_rate() -> None:
    det = record_dataset(DatasetConfig(env="CartPole-v1", expert="deterministic", size=600, seed=1))
    noisy = record_dataset(
        DatasetConfig(env="CartPole-v1", expert="noisy", noise=1.0, size=600, seed=1)
    )
    assert det.metadata.episode_return_mean is None or det.metadata.episode_return_mean > 400
    # with noise 1.0 every action is random: CartPole falls within a few dozen steps
    assert noisy.metadata.n_episodes > 10
    assert set(np.unique(noisy.actions)) == {0, 1}


def test_save_and_load_round_trip(tmp_path: Path, cartpole_noisy) -> None:
    path = save_dataset(cartpole_noisy, tmp_path / "d.npz")
    loaded = load_dataset(path, env_id="CartPole-v1")
    assert np.array_equal(loaded.transitions.states, cartpole_noisy.transitions.states)
    assert np.array_equal(loaded.ground_truth_actions(), cartpole_noisy.actions)
    assert loaded.metadata.expert == "noisy"
    assert loaded.metadata.noise == 0.5


def test_dataset_without_actions_is_valid(tmp_path: Path) -> None:
    dataset, _ = synthetic_dataset(n=100, with_actions=False)
    loaded = load_dataset(save_dataset(dataset, tmp_path / "own.npz"))
    assert loaded.ground_truth_actions() is None
    assert loaded.metadata.has_actions is False


def _write(path: Path, **arrays) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _valid_arrays(n: int = 10) -> dict:
    meta = {
        "format": "ilpo-dataset",
        "version": 1,
        "size": n,
        "obs_shape": [4],
        "env_id": "CartPole-v1",
    }
    return {
        "states": np.zeros((n, 4), np.float32),
        "next_states": np.ones((n, 4), np.float32),
        "episodes": np.zeros(n, np.int32),
        "metadata": np.array(json.dumps(meta)),
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("states"), "missing arrays states"),
        (lambda a: a.update(next_states=np.ones((9, 4), np.float32)), "differ"),
        (lambda a: a.update(states=np.full((10, 4), np.nan, np.float32)), "NaN"),
        (lambda a: a.update(episodes=np.arange(10)[::-1].astype(np.int32)), "non-decreasing"),
        (lambda a: a.update(metadata=np.array("not json")), "JSON"),
        (lambda a: a.update(actions=np.full(10, 7)), "outside"),
        (
            lambda a: a.update(
                states=np.zeros((10, 3), np.float32), next_states=np.zeros((10, 3), np.float32)
            ),
            "obs_shape",
        ),
    ],
)
def test_malformed_files_fail_with_a_message_naming_the_problem(
    tmp_path: Path, change, message
) -> None:
    arrays = _valid_arrays()
    change(arrays)
    path = _write(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DatasetError, match=message):
        load_dataset(path, env_id="CartPole-v1")


def test_truncated_file_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "ok.npz", **_valid_arrays())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"truncated|readable"):
        load_dataset(path)


def test_pickled_object_arrays_are_never_loaded(tmp_path: Path) -> None:
    arrays = _valid_arrays()
    arrays["states"] = np.array([object()] * 10, dtype=object)
    path = _write(tmp_path / "pickle.npz", **arrays)
    with pytest.raises(DatasetError, match=r"safely|dtype"):
        load_dataset(path)


def test_dataset_of_another_environment_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "cp.npz", **_valid_arrays())
    with pytest.raises(DatasetError, match="recorded on CartPole-v1"):
        load_dataset(path, env_id="Acrobot-v1")


def test_not_a_zip_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.npz"
    path.write_text("hello")
    with pytest.raises(DatasetError):
        load_dataset(path)
    assert not zipfile.is_zipfile(path)


def test_cache_records_once_and_lists(tmp_path: Path) -> None:
    config = DatasetConfig(env="CartPole-v1", size=200, seed=11)
    first, path, recorded = get_dataset(config, root=tmp_path)
    second, path2, recorded2 = get_dataset(config, root=tmp_path)
    assert recorded and not recorded2 and path == path2
    assert np.array_equal(first.transitions.states, second.transitions.states)
    listed = list_cached(tmp_path)
    assert [m["size"] for m in listed] == [200]
