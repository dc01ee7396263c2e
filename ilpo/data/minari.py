"""Minari datasets in and out (https://minari.farama.org), for data in the field's format.

Import: each Minari episode holds T + 1 observations and T actions; it becomes T transitions
(s_t, s_{t+1}) of one episode index, so no pair crosses a reset. The actions are kept for the
diagnostics only (training never sees them); the episodes' returns give
``episode_return_mean``. Only discrete action spaces fit ILPO's latent actions, and only
array observations (``Box``): anything else is refused with a ``DatasetError``.

Export: episode k's observations are its states followed by its last next state; its last
step is marked truncated (our format does not know whether an episode terminated). Our format
holds no rewards: Minari's required rewards are written as 0 and say nothing. Minari needs
actions, so a dataset without them cannot be exported.

``minari`` is imported lazily: the rest of ``ilpo`` works without it (``pip install
'ilpo-studio[minari]'``). Nothing is ever downloaded.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ilpo.data.datasets import Dataset, DatasetError, DatasetMetadata, Transitions

MISSING = (
    "Minari is not installed: pip install 'ilpo-studio[minari]' (or pip install 'minari[hdf5]')"
)


def _minari() -> Any:
    try:
        import minari
    except ImportError as exc:
        raise DatasetError(MISSING) from exc
    return minari


@contextlib.contextmanager
def _datasets_root(root: Path | None) -> Iterator[None]:
    """Minari finds datasets through MINARI_DATASETS_PATH: point it at ``root`` for a while."""
    if root is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _open(minari: Any, source: str, root: Path | None) -> Any:
    path = Path(source)
    if path.exists():
        data = path / "data" if (path / "data").is_dir() else path
        try:
            return minari.MinariDataset(data)
        except Exception as exc:
            raise DatasetError(f"{source} is not a readable Minari dataset: {exc}") from exc
    with _datasets_root(root):
        try:
            return minari.load_dataset(source, download=False)
        except FileNotFoundError as exc:
            where = root or os.environ.get("MINARI_DATASETS_PATH") or "~/.minari/datasets"
            raise DatasetError(
                f"no local Minari dataset {source!r} (looked in {where}; nothing is downloaded: "
                "`minari download ID` first, or give the dataset's directory)"
            ) from exc
        except Exception as exc:
            raise DatasetError(f"cannot read the Minari dataset {source!r}: {exc}") from exc


def import_minari(source: str, root: Path | None = None) -> Dataset:
    """A local Minari dataset (id under ``root``/MINARI_DATASETS_PATH, or a directory) as ours."""
    minari = _minari()
    from gymnasium import spaces

    ds = _open(minari, source, root)
    action_space, obs_space = ds.action_space, ds.observation_space
    if not isinstance(action_space, spaces.Discrete):
        raise DatasetError(
            f"{ds.spec.dataset_id}: actions are {type(action_space).__name__} "
            f"{getattr(action_space, 'shape', '')}: only discrete actions fit ILPO's latent "
            "actions (continuous control is not supported)"
        )
    if not isinstance(obs_space, spaces.Box):
        raise DatasetError(
            f"{ds.spec.dataset_id}: observations are {type(obs_space).__name__}: "
            "only array observations (Box) can become states"
        )
    states, next_states, episodes, actions, returns = [], [], [], [], []
    for k, episode in enumerate(ds.iterate_episodes()):
        obs = np.asarray(episode.observations)
        n = len(episode.actions)
        if n == 0:
            continue
        if obs.shape[0] != n + 1:
            raise DatasetError(
                f"{ds.spec.dataset_id}: episode {episode.id} has {obs.shape[0]} observations "
                f"for {n} actions (expected {n + 1})"
            )
        states.append(obs[:-1])
        next_states.append(obs[1:])
        episodes.append(np.full(n, k, dtype=np.int32))
        actions.append(np.asarray(episode.actions, dtype=np.int64) - int(action_space.start))
        returns.append(float(np.sum(episode.rewards)))
    if not states:
        raise DatasetError(f"{ds.spec.dataset_id}: no episode with at least one step")
    env_spec = ds.spec.env_spec
    s = np.concatenate(states)
    if s.dtype.kind == "f":
        s = s.astype(np.float32, copy=False)
    ns = np.concatenate(next_states).astype(s.dtype, copy=False)
    ep = np.concatenate(episodes)
    metadata = DatasetMetadata(
        env_id=env_spec.id if env_spec is not None else None,
        size=int(s.shape[0]),
        obs_shape=tuple(int(d) for d in s.shape[1:]),
        n_episodes=len(states),
        has_actions=True,
        n_actions=int(action_space.n),
        episode_return_mean=float(np.mean(returns)),
        source="minari",
        origin=f"minari:{ds.spec.dataset_id}",
    )
    return Dataset(Transitions(s, ns, ep), metadata, np.concatenate(actions))


def export_minari(
    dataset: Dataset,
    dataset_id: str,
    root: Path | None = None,
    *,
    author: str | None = None,
    description: str | None = None,
) -> Path:
    """Writes ``dataset`` as the Minari dataset ``dataset_id`` under ``root`` (or
    MINARI_DATASETS_PATH / ~/.minari/datasets); returns its directory."""
    minari = _minari()
    import gymnasium as gym
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    actions = dataset.ground_truth_actions()
    if actions is None:
        raise DatasetError(
            "this dataset has no actions: a Minari episode needs them (record it with "
            "`ilpo dataset record`, or keep it in our .npz format)"
        )
    meta = dataset.metadata
    t = dataset.transitions
    n_actions = meta.n_actions or int(actions.max()) + 1
    low, high = (-np.inf, np.inf) if t.states.dtype.kind == "f" else (0, 255)
    obs_space = spaces.Box(low, high, shape=t.obs_shape, dtype=t.states.dtype)
    buffers = []
    bounds = np.flatnonzero(np.diff(t.episodes)) + 1
    for k, idx in enumerate(np.split(np.arange(len(t)), bounds)):
        n = len(idx)
        obs = np.concatenate([t.states[idx], t.next_states[idx[-1:]]])
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=obs,
                actions=actions[idx].astype(np.int64),
                rewards=[0.0] * n,  # our format holds no rewards
                terminations=[False] * n,
                truncations=[False] * (n - 1) + [True],
                infos={},
            )
        )
    env: Any = None
    if meta.env_id is not None:
        with contextlib.suppress(gym.error.Error):
            env = gym.spec(meta.env_id)  # recorded as the dataset's env_spec
    text = description or (
        f"Exported from ILPO Studio: {meta.size} state-only transitions in {meta.n_episodes} "
        f"episodes (expert {meta.expert}, noise {meta.noise}, seed {meta.seed}); rewards are "
        "not part of that format and are stored as 0."
    )
    with _datasets_root(root), warnings.catch_warnings():
        # Minari's advice to add an author email and an eval env: nothing a user can act on here
        warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
        try:
            created = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env,
                action_space=spaces.Discrete(n_actions),
                observation_space=obs_space,
                algorithm_name=f"ilpo-studio ({meta.source})",
                author=author,
                description=text,
                jpeg_encoding=False,  # lossless: image states must come back bit for bit
            )
        except ValueError as exc:  # bad id, or a dataset of that id exists already
            raise DatasetError(f"cannot create Minari dataset {dataset_id!r}: {exc}") from exc
        from minari.storage import get_dataset_path

        path = Path(get_dataset_path(created.spec.dataset_id))
    return path
