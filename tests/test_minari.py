"""Minari datasets in and out (ilpo.data.minari, ``ilpo dataset import-minari / export-minari``).

Every Minari dataset here is made in the test, under a temp MINARI_DATASETS_PATH, with
Minari's own DataCollector or from our format: nothing is downloaded.
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import REPO
from fastapi.testclient import TestClient

from ilpo.cli import main as ilpo_main
from ilpo.data.datasets import (
    Dataset,
    DatasetError,
    DatasetMetadata,
    Transitions,
    load_dataset,
    save_dataset,
)

minari = pytest.importorskip("minari")

# Minari's advice to the DataCollector's author (add an email, an eval env): not ours to act on
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:minari.utils")


@pytest.fixture
def minari_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def collect(env_id: str, dataset_id: str, episodes: int, seed: int = 0) -> list[list[np.ndarray]]:
    """A Minari dataset made by Minari's DataCollector (random policy); returns each
    episode's observations as the environment produced them."""
    pytest.importorskip("jax", reason="Minari's DataCollector needs jax (minari[create])")
    env = minari.DataCollector(gym.make(env_id))
    env.action_space.seed(seed)
    seen: list[list[np.ndarray]] = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        observed = [obs]
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            observed.append(obs)
            done = terminated or truncated
        seen.append(observed)
    env.create_dataset(dataset_id=dataset_id, algorithm_name="random", author="test")
    env.close()
    return seen


def ours(episode_lengths: list[int], seed: int = 0) -> Dataset:
    """Our format, from real CartPole episodes (a random policy), cut to the given lengths."""
    env = gym.make("CartPole-v1")
    rng = np.random.default_rng(seed)
    states, nexts, eps, acts = [], [], [], []
    for k, length in enumerate(episode_lengths):
        obs, _ = env.reset(seed=seed + k)
        for _ in range(length):
            action = int(rng.integers(2))
            nxt, _, terminated, truncated, _ = env.step(action)
            states.append(obs)
            nexts.append(nxt)
            eps.append(k)
            acts.append(action)
            obs = nxt
            if terminated or truncated:
                break
    meta = DatasetMetadata(
        env_id="CartPole-v1", size=len(states), obs_shape=(4,), n_episodes=len(episode_lengths),
        has_actions=True, n_actions=2, expert="noisy", noise=1.0, seed=seed,
    )  # fmt: skip
    transitions = Transitions(
        np.array(states, np.float32), np.array(nexts, np.float32), np.array(eps, np.int32)
    )
    return Dataset(transitions, meta, np.array(acts, np.int64))


def test_round_trip_ours_to_minari_to_ours(minari_root: Path, tmp_path: Path) -> None:
    # given one of our datasets on disk
    original = ours([7, 12, 5, 9])
    first = save_dataset(original, tmp_path / "ours.npz")
    # when it is exported as a Minari dataset and imported back through the CLI
    assert ilpo_main(["dataset", "export-minari", str(first), "--id", "ilpo/cp-test-v0"]) == 0
    assert (minari_root / "ilpo" / "cp-test-v0" / "data").is_dir()
    assert minari.load_dataset("ilpo/cp-test-v0").total_episodes == 4
    back = tmp_path / "back.npz"
    assert ilpo_main(["dataset", "import-minari", "ilpo/cp-test-v0", "--out", str(back)]) == 0
    # then states, next states, episodes and actions are equal, and so is the environment
    got = load_dataset(back, env_id="CartPole-v1")
    for name in ("states", "next_states", "episodes"):
        a, b = getattr(original.transitions, name), getattr(got.transitions, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert np.array_equal(original.actions, got.actions)  # type: ignore[arg-type]
    assert got.metadata.env_id == "CartPole-v1" and got.metadata.n_actions == 2
    assert got.metadata.source == "minari" and got.metadata.origin == "minari:ilpo/cp-test-v0"
    # a second export under the same id is refused, exit 2
    assert ilpo_main(["dataset", "export-minari", str(first), "--id", "ilpo/cp-test-v0"]) == 2


def test_a_datacollector_dataset_imports_with_its_episode_boundaries(
    minari_root: Path, tmp_path: Path
) -> None:
    # given a Minari dataset recorded by Minari's DataCollector (3 CartPole episodes)
    seen = collect("CartPole-v1", "test/cartpole-random-v0", episodes=3)
    # when imported from its directory (not its id)
    out = tmp_path / "imported.npz"
    source = str(minari_root / "test" / "cartpole-random-v0")
    assert ilpo_main(["dataset", "import-minari", source, "--out", out.as_posix()]) == 0
    got = load_dataset(out, env_id="CartPole-v1")
    # then each episode of T steps became T transitions of one episode index, none crossing a
    # reset, with exactly the observations the environment produced
    lengths = [len(obs) - 1 for obs in seen]
    assert np.bincount(got.transitions.episodes).tolist() == lengths
    start = 0
    for observed, n in zip(seen, lengths, strict=True):
        states = got.transitions.states[start : start + n]
        nexts = got.transitions.next_states[start : start + n]
        assert np.array_equal(states, np.array(observed[:-1]))
        assert np.array_equal(nexts, np.array(observed[1:]))
        start += n
    meta = got.metadata
    assert meta.n_episodes == 3 and meta.size == sum(lengths) and meta.has_actions
    # the random policy's return (1 per CartPole step) is the demonstrator's level
    assert meta.episode_return_mean == pytest.approx(np.mean(lengths))


def test_continuous_actions_are_refused(minari_root: Path, tmp_path: Path) -> None:
    collect("Pendulum-v1", "test/pendulum-random-v0", episodes=1)
    out = tmp_path / "x.npz"
    with pytest.raises(DatasetError, match="only discrete actions"):
        from ilpo.data.minari import import_minari

        import_minari("test/pendulum-random-v0")
    assert (
        ilpo_main(["dataset", "import-minari", "test/pendulum-random-v0", "--out", str(out)]) == 2
    )
    assert not out.exists()


def test_missing_dataset_and_actionless_export_exit_2(
    minari_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.npz"
    assert ilpo_main(["dataset", "import-minari", "nobody/nothing-v0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no local Minari dataset 'nobody/nothing-v0'" in err and "nothing is downloaded" in err
    # a dataset without actions cannot become Minari episodes
    plain = ours([6])
    path = save_dataset(Dataset(plain.transitions, plain.metadata, None), tmp_path / "p.npz")
    assert ilpo_main(["dataset", "export-minari", str(path), "--id", "ilpo/p-v0"]) == 2
    assert "has no actions" in capsys.readouterr().err


def test_without_minari_a_clear_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "minari", None)  # import minari -> ImportError
    from ilpo.data.minari import import_minari

    with pytest.raises(DatasetError, match=r"Minari is not installed: pip install"):
        import_minari("any-v0")
    # and the library and the CLI never import it on their own
    code = (
        "import sys, ilpo.data.datasets, ilpo.cli; ilpo.cli.build_parser(); "
        "assert 'minari' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_the_dataset_list_shows_where_a_dataset_came_from(
    client: TestClient, minari_root: Path
) -> None:
    # given an imported Minari dataset and one recorded by our expert, both uploaded
    from ilpo.data.minari import export_minari, import_minari

    export_minari(ours([5, 5]), "ilpo/list-v0")
    for dataset in (import_minari("ilpo/list-v0"), ours([4])):
        buf = io.BytesIO()
        path = save_dataset(dataset, minari_root.parent / f"{dataset.metadata.source}.npz")
        buf.write(path.read_bytes())
        resp = client.post(
            "/api/datasets", content=buf.getvalue(),
            headers={"Content-Type": "application/octet-stream"},
        )  # fmt: skip
        assert resp.status_code == 201, resp.text
    # then the list says where each came from
    origins = {d["origin"] for d in client.get("/api/datasets").json()}
    assert origins == {"minari:ilpo/list-v0", "expert:noisy"}
