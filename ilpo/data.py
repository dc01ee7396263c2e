"""State-only datasets: recording from an expert, the file format, loading and the cache.

File format (documented in docs/dataset-format.md): one ``.npz`` archive, loaded with
``allow_pickle=False``, holding

- ``states``       float32 (N, *obs_shape): s_t
- ``next_states``  float32 (N, *obs_shape): s_{t+1}
- ``episodes``     int32 (N,): episode index of each transition, non-decreasing; no
  transition crosses a reset, so s_{t+1} of an episode's last transition is its final state
- ``actions``      int64 (N,), optional: the expert's ground-truth actions, for diagnostics
  (Table 1, labels-vs-actions) only; training never sees them
- ``metadata``     a 0-d unicode array holding a JSON object (see ``DatasetMetadata``)

Training code receives ``Transitions``, which has no actions at all.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ilpo.config import DatasetConfig
from ilpo.envs import env_info, make_env
from ilpo.paths import data_dir

__all__ = ["Dataset", "DatasetError", "Transitions", "data_dir", "load_dataset", "save_dataset"]

FORMAT_NAME = "ilpo-dataset"
FORMAT_VERSION = 1
REQUIRED_ARRAYS = ("states", "next_states", "episodes", "metadata")


class DatasetError(ValueError):
    """A dataset file that cannot be used; the message names the problem."""


def dataset_cache_dir(root: Path | None = None) -> Path:
    return (root or data_dir()) / "datasets"


@dataclass(frozen=True)
class Transitions:
    """What training sees: states and next states, never actions."""

    states: np.ndarray
    next_states: np.ndarray
    episodes: np.ndarray

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def deltas(self) -> np.ndarray:
        """Delta = s' - s, the quantity the dynamics model predicts and ILPO-MP clusters."""
        return (self.next_states.astype(np.float32) - self.states.astype(np.float32)).reshape(
            len(self), -1
        )

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(self.states.shape[1:])


@dataclass(frozen=True)
class DatasetMetadata:
    env_id: str | None
    size: int
    obs_shape: tuple[int, ...]
    n_episodes: int
    has_actions: bool
    n_actions: int | None = None
    expert: str | None = None
    """'deterministic', 'noisy', or None for a user's own data."""
    noise: float | None = None
    seed: int | None = None
    episode_return_mean: float | None = None
    """Mean return of the completed episodes while recording: the demonstrator's level."""
    source: str = "recorded"
    """recorded (our expert), minari (imported), file (a user's own)."""
    origin: str | None = None
    """Where the data came from beyond ``source``, e.g. ``minari:cartpole/expert-v0``."""
    created: float = field(default_factory=time.time)

    def to_json(self) -> str:
        data = asdict(self)
        data["obs_shape"] = list(self.obs_shape)
        data.update(format=FORMAT_NAME, version=FORMAT_VERSION)
        return json.dumps(data, sort_keys=True)


@dataclass(frozen=True)
class Dataset:
    transitions: Transitions
    metadata: DatasetMetadata
    actions: np.ndarray | None = field(default=None, repr=False)

    def ground_truth_actions(self) -> np.ndarray | None:
        """The expert's actions, for diagnostics only (Table 1). Training never calls this."""
        return self.actions

    def __len__(self) -> int:
        return len(self.transitions)


def save_dataset(dataset: Dataset, path: Path) -> Path:
    """Writes atomically (temp file + rename) so a concurrent reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {
        "states": dataset.transitions.states,
        "next_states": dataset.transitions.next_states,
        "episodes": dataset.transitions.episodes.astype(np.int32),
        "metadata": np.array(dataset.metadata.to_json()),
    }
    if dataset.actions is not None:
        arrays["actions"] = dataset.actions.astype(np.int64)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_dataset(path: str | Path, env_id: str | None = None) -> Dataset:
    """Loads and validates a dataset file; ``env_id`` checks that it fits that environment."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            names = set(npz.files)
            missing = [n for n in REQUIRED_ARRAYS if n not in names]
            if missing:
                raise DatasetError(f"{path.name}: missing arrays {', '.join(missing)}")
            arrays = {n: npz[n] for n in names}
    except DatasetError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise DatasetError(
            f"{path.name} is not a readable .npz archive (truncated?): {exc}"
        ) from exc
    except ValueError as exc:  # object arrays refused by allow_pickle=False, or bad headers
        raise DatasetError(f"{path.name}: cannot be read safely: {exc}") from exc
    return dataset_from_arrays(arrays, name=path.name, env_id=env_id)


def dataset_from_arrays(
    arrays: dict[str, np.ndarray], name: str = "dataset", env_id: str | None = None
) -> Dataset:
    """Validates arrays as described in the module docstring."""
    try:
        meta_raw = json.loads(str(arrays["metadata"][()]))
    except (ValueError, TypeError, KeyError) as exc:
        raise DatasetError(f"{name}: metadata is not a JSON object: {exc}") from exc
    if not isinstance(meta_raw, dict) or meta_raw.get("format") != FORMAT_NAME:
        raise DatasetError(f"{name}: metadata does not declare format {FORMAT_NAME!r}")
    if int(meta_raw.get("version", -1)) > FORMAT_VERSION:
        raise DatasetError(
            f"{name}: format version {meta_raw.get('version')} is newer than this studio"
        )

    states, next_states, episodes = arrays["states"], arrays["next_states"], arrays["episodes"]
    for key, arr in (("states", states), ("next_states", next_states)):
        if arr.dtype.kind not in "fiu":
            raise DatasetError(f"{name}: {key} has dtype {arr.dtype}, expected numbers")
        if arr.ndim < 2 or arr.shape[0] == 0:
            raise DatasetError(f"{name}: {key} must be (N, *obs_shape) with N > 0, got {arr.shape}")
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise DatasetError(f"{name}: {key} contains NaN or infinite values")
    if states.shape != next_states.shape:
        raise DatasetError(
            f"{name}: states {states.shape} and next_states {next_states.shape} differ"
        )
    n = states.shape[0]
    if episodes.shape != (n,) or episodes.dtype.kind not in "iu":
        raise DatasetError(
            f"{name}: episodes must be {n} integers, got {episodes.shape} {episodes.dtype}"
        )
    if n > 1 and np.any(np.diff(episodes) < 0):
        raise DatasetError(f"{name}: episodes must be non-decreasing")
    actions = arrays.get("actions")
    if actions is not None:
        if actions.shape != (n,) or actions.dtype.kind not in "iu":
            raise DatasetError(
                f"{name}: actions must be {n} integers, got {actions.shape} {actions.dtype}"
            )
        if n and actions.min() < 0:
            raise DatasetError(f"{name}: actions must be >= 0")
    declared = meta_raw.get("size")
    if declared is not None and int(declared) != n:
        raise DatasetError(f"{name}: metadata says {declared} transitions, arrays hold {n}")
    obs_shape = tuple(int(d) for d in states.shape[1:])
    if meta_raw.get("obs_shape") is not None and tuple(meta_raw["obs_shape"]) != obs_shape:
        raise DatasetError(
            f"{name}: metadata obs_shape {meta_raw['obs_shape']} != arrays {obs_shape}"
        )

    recorded_env = meta_raw.get("env_id")
    if env_id is not None:
        info = env_info(env_id)
        if recorded_env is not None and recorded_env != env_id and info.expert != recorded_env:
            raise DatasetError(f"{name} was recorded on {recorded_env}, not {env_id}")
        if obs_shape != info.obs_shape:
            raise DatasetError(
                f"{name}: observations of shape {obs_shape} do not fit {env_id} {info.obs_shape}"
            )
        if actions is not None and n and actions.max() >= info.n_actions:
            raise DatasetError(
                f"{name}: action {actions.max()} is outside {env_id}'s {info.n_actions}"
            )

    metadata = DatasetMetadata(
        env_id=recorded_env,
        size=n,
        obs_shape=obs_shape,
        n_episodes=len(np.unique(episodes)),
        has_actions=actions is not None,
        n_actions=meta_raw.get("n_actions"),
        expert=meta_raw.get("expert"),
        noise=meta_raw.get("noise"),
        seed=meta_raw.get("seed"),
        episode_return_mean=meta_raw.get("episode_return_mean"),
        source=str(meta_raw.get("source", "file")),
        origin=meta_raw.get("origin"),
        created=float(meta_raw.get("created", 0.0)),
    )
    transitions = Transitions(
        states=np.ascontiguousarray(states),
        next_states=np.ascontiguousarray(next_states),
        episodes=episodes.astype(np.int32),
    )
    return Dataset(transitions=transitions, metadata=metadata, actions=actions)


def record_dataset(config: DatasetConfig) -> Dataset:
    """Records ``config.size`` (s, s') pairs from the shipped expert, whole episodes at a time.

    Episode k is reset with seed ``config.seed * 100_003 + k``; the noisy expert draws its random
    actions from a generator seeded with ``config.seed``. The last episode is cut when the
    budget is reached (its transitions are still valid: no pair crosses a reset).
    """
    from ilpo.experts.policy import load_expert

    info = env_info(config.env)
    expert = load_expert(config.env)
    rng = np.random.default_rng(config.seed)
    act = expert.actor(config.expert, config.noise, rng, info.n_actions)
    env = make_env(config.env, seed=config.seed)
    size = config.size
    states = np.empty((size, *info.obs_shape), dtype=np.float32)
    next_states = np.empty_like(states)
    actions = np.empty(size, dtype=np.int64)
    episodes = np.empty(size, dtype=np.int32)
    returns: list[float] = []
    i, episode = 0, 0
    try:
        while i < size:
            obs, _ = env.reset(seed=config.seed * 100_003 + episode)
            total, done = 0.0, False
            while not done and i < size:
                action = act(obs)
                nxt, reward, terminated, truncated, _ = env.step(action)
                states[i], next_states[i], actions[i], episodes[i] = obs, nxt, action, episode
                total += float(reward)
                done = terminated or truncated
                obs = nxt
                i += 1
            if done:
                returns.append(total)
            episode += 1
    finally:
        env.close()
    metadata = DatasetMetadata(
        env_id=config.env,
        size=size,
        obs_shape=info.obs_shape,
        n_episodes=episode,
        has_actions=True,
        n_actions=info.n_actions,
        expert=config.expert,
        noise=config.noise if config.expert == "noisy" else 0.0,
        seed=config.seed,
        episode_return_mean=float(np.mean(returns)) if returns else None,
        source="recorded",
    )
    return Dataset(Transitions(states, next_states, episodes), metadata, actions)


def cached_dataset_path(config: DatasetConfig, root: Path | None = None) -> Path:
    """Cache file of a recording; its name carries a digest of the expert's weights so that a
    retrained expert never reuses data of the old one."""
    from ilpo.experts import expert_digest

    stem = config.cache_name().removesuffix(".npz")
    return dataset_cache_dir(root) / f"{stem}-{expert_digest(config.env)}.npz"


def get_dataset(config: DatasetConfig, root: Path | None = None) -> tuple[Dataset, Path, bool]:
    """The cached dataset for ``config``, recorded on first use. Returns (data, path, recorded)."""
    path = cached_dataset_path(config, root)
    if path.exists():
        try:
            return load_dataset(path, env_id=config.env), path, False
        except DatasetError:
            path.unlink(missing_ok=True)  # a damaged cache entry is re-recorded
    dataset = record_dataset(config)
    save_dataset(dataset, path)
    return dataset, path, True


def list_cached(root: Path | None = None) -> list[dict[str, Any]]:
    """Metadata of the cached datasets (reads only the small metadata array)."""
    out = []
    for path in sorted(dataset_cache_dir(root).glob("*.npz")):
        try:
            with np.load(path, allow_pickle=False) as npz:
                meta = json.loads(str(npz["metadata"][()]))
        except Exception as exc:  # listing must not fail on one bad file
            meta = {"error": str(exc)}
        meta["path"] = str(path)
        meta["bytes"] = path.stat().st_size
        out.append(meta)
    return out
