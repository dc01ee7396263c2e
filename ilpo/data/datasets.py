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
- ``vector_states``, ``vector_next_states``  float32 (N, d), optional: the underlying vector
  states of a pixel dataset rendered from a vector recording (``ilpo.data.pixels``), for
  diagnostics only

Pixel datasets (an image environment, ``EnvInfo.pixels``) hold uint8 frames (H, W, stack),
kept as uint8 in memory: models scale them per batch.

Training code receives ``Transitions``, which has no actions at all.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import zipfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ilpo.config import DatasetConfig
from ilpo.environments.registry import env_info, make_env
from ilpo.paths import data_dir

if TYPE_CHECKING:
    from ilpo.environments.observation import ObservationMap

__all__ = ["Dataset", "DatasetError", "Transitions", "data_dir", "load_dataset", "save_dataset"]

FORMAT_NAME = "ilpo-dataset"
FORMAT_VERSION = 1
REQUIRED_ARRAYS = ("states", "next_states", "episodes", "metadata")
VECTOR_ARRAYS = ("vector_states", "vector_next_states")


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
    frame_stack: int | None = None
    """Frames per observation of a pixel dataset (the last axis), None for vector data."""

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
    vector_states: np.ndarray | None = field(default=None, repr=False)
    """(N, d) underlying vector states of a rendered pixel dataset: diagnostics only."""
    vector_next_states: np.ndarray | None = field(default=None, repr=False)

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
    if dataset.vector_states is not None and dataset.vector_next_states is not None:
        arrays["vector_states"] = dataset.vector_states.astype(np.float32)
        arrays["vector_next_states"] = dataset.vector_next_states.astype(np.float32)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            # numpy's stub types ``**kwds`` as if a key could be ``allow_pickle``
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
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


class StoredMetadata(BaseModel):
    """What a file's ``metadata`` JSON may hold, typed: a wrong type is a DatasetError that
    names the field, never a crash further on. Unknown fields are kept out of the way."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    format: str
    version: int = Field(0, ge=0, le=2**31)
    env_id: str | None = Field(None, max_length=100)
    size: int | None = Field(None, ge=0, le=2**62)
    obs_shape: list[Annotated[int, Field(ge=0, le=2**62)]] | None = Field(None, max_length=32)
    n_actions: int | None = Field(None, ge=1, le=2**31)
    expert: str | None = Field(None, max_length=100)
    noise: float | None = None
    seed: int | None = Field(None, ge=-(2**63), le=2**63 - 1)
    episode_return_mean: float | None = None
    source: str | None = Field("file", max_length=100)
    origin: str | None = Field(None, max_length=500)
    created: float | None = None
    frame_stack: int | None = Field(None, ge=1, le=64)


def parse_metadata(raw: str, name: str = "dataset") -> StoredMetadata:
    try:
        data = json.loads(raw)
    except ValueError as exc:
        raise DatasetError(f"{name}: metadata is not a JSON object: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise DatasetError(f"{name}: metadata does not declare format {FORMAT_NAME!r}")
    try:
        meta = StoredMetadata.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise DatasetError(f"{name}: metadata field {where}: {first['msg']}") from None
    if meta.version > FORMAT_VERSION:
        raise DatasetError(f"{name}: format version {meta.version} is newer than this studio")
    return meta


def _check_fit(
    meta: StoredMetadata,
    n: int,
    obs_shape: tuple[int, ...],
    actions_max: int | None,
    name: str,
    env_id: str | None,
    dtypes: tuple[np.dtype, np.dtype] | None = None,
) -> None:
    """The metadata against the arrays, and the whole against ``env_id``.

    ``dtypes`` are those of states and next_states (image environments need uint8)."""
    if meta.size is not None and meta.size != n:
        raise DatasetError(f"{name}: metadata says {meta.size} transitions, arrays hold {n}")
    if meta.obs_shape is not None and tuple(meta.obs_shape) != obs_shape:
        raise DatasetError(f"{name}: metadata obs_shape {meta.obs_shape} != arrays {obs_shape}")
    if env_id is not None:
        info = env_info(env_id)
        recorded = meta.env_id
        if recorded is not None and recorded != env_id and info.expert != recorded:
            raise DatasetError(f"{name} was recorded on {recorded}, not {env_id}")
        if info.pixels:
            _check_pixel_fit(name, env_id, info.obs_shape, obs_shape, dtypes)
        if obs_shape != info.obs_shape:
            raise DatasetError(
                f"{name}: observations of shape {obs_shape} do not fit {env_id} {info.obs_shape}"
            )
        if actions_max is not None and actions_max >= info.n_actions:
            raise DatasetError(
                f"{name}: action {actions_max} is outside {env_id}'s {info.n_actions}"
            )


def _check_pixel_fit(
    name: str,
    env_id: str,
    env_shape: tuple[int, ...],
    shape: tuple[int, ...],
    dtypes: tuple[np.dtype, np.dtype] | None,
) -> None:
    """Clear messages for frames that do not fit an image environment."""
    if len(shape) != 3:
        raise DatasetError(
            f"{name}: observations of shape {shape} are not images; {env_id} observes "
            f"{env_shape} uint8 frames (render a vector recording with "
            "ilpo.data.pixels.render_pixel_dataset)"
        )
    if shape[:2] == env_shape[:2] and shape[2] != env_shape[2]:
        raise DatasetError(
            f"{name}: frames stack {shape[2]} channel(s) but {env_id} observes a stack of "
            f"{env_shape[2]} (frame_stack): re-render the dataset with frame_stack={env_shape[2]}"
        )
    for key, dtype in zip(("states", "next_states"), dtypes or (), strict=False):
        if dtype != np.uint8:
            raise DatasetError(
                f"{name}: {key} has dtype {dtype}; pixel datasets for {env_id} hold uint8 "
                "frames in 0..255"
            )


def _check_vector_shapes(
    name: str, n: int, shapes: list[tuple[tuple[int, ...], np.dtype] | None]
) -> None:
    """The optional diagnostics arrays of a rendered pixel dataset."""
    if (shapes[0] is None) != (shapes[1] is None):
        raise DatasetError(f"{name}: vector_states and vector_next_states come together")
    for key, item in zip(VECTOR_ARRAYS, shapes, strict=True):
        if item is not None and (len(item[0]) != 2 or item[0][0] != n or item[1].kind != "f"):
            raise DatasetError(f"{name}: {key} must be ({n}, d) floats, got {item[0]} {item[1]}")


def _metadata(
    meta: StoredMetadata, n: int, obs_shape: tuple[int, ...], n_episodes: int, has_actions: bool
) -> DatasetMetadata:
    return DatasetMetadata(
        env_id=meta.env_id,
        size=n,
        obs_shape=obs_shape,
        n_episodes=n_episodes,
        has_actions=has_actions,
        n_actions=meta.n_actions,
        expert=meta.expert,
        noise=meta.noise,
        seed=meta.seed,
        episode_return_mean=meta.episode_return_mean,
        source=meta.source or "file",
        origin=meta.origin,
        created=meta.created or 0.0,
        frame_stack=meta.frame_stack,
    )


def dataset_from_arrays(
    arrays: dict[str, np.ndarray], name: str = "dataset", env_id: str | None = None
) -> Dataset:
    """Validates arrays as described in the module docstring."""
    try:
        raw = str(arrays["metadata"][()])
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise DatasetError(f"{name}: metadata is not a JSON object: {exc}") from exc
    meta = parse_metadata(raw, name)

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
    obs_shape = tuple(int(d) for d in states.shape[1:])
    actions_max = int(actions.max()) if actions is not None and n else None
    vectors = [arrays.get(key) for key in VECTOR_ARRAYS]
    _check_vector_shapes(name, n, [None if v is None else (v.shape, v.dtype) for v in vectors])
    dtypes = (states.dtype, next_states.dtype)
    _check_fit(meta, n, obs_shape, actions_max, name, env_id, dtypes)
    metadata = _metadata(meta, n, obs_shape, len(np.unique(episodes)), actions is not None)
    transitions = Transitions(
        states=np.ascontiguousarray(states),
        next_states=np.ascontiguousarray(next_states),
        episodes=episodes.astype(np.int32),
    )
    return Dataset(
        transitions=transitions,
        metadata=metadata,
        actions=actions,
        vector_states=vectors[0],
        vector_next_states=vectors[1],
    )


# ----------------------------------------------------------------------------- inspection

MAX_METADATA_BYTES = 1 << 20
_CHUNK_BYTES = 1 << 22


@dataclass(frozen=True)
class _Member:
    info: zipfile.ZipInfo
    shape: tuple[int, ...]
    dtype: np.dtype
    header_len: int

    @property
    def count(self) -> int:
        return int(np.prod(self.shape, dtype=object))


def _open_data(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[Any, tuple[Any, ...]]:
    """The member's stream positioned after its .npy header, and the header."""
    fh = zf.open(info)
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        header = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        header = np.lib.format.read_array_header_2_0(fh)
    else:
        fh.close()
        raise ValueError(f"unsupported .npy format version {version}")
    return fh, header


def _read_headers(zf: zipfile.ZipFile, name: str) -> dict[str, _Member]:
    members: dict[str, _Member] = {}
    for info in zf.infolist():
        key = info.filename.removesuffix(".npy")
        if info.is_dir() or key == info.filename or "/" in key:
            raise DatasetError(
                f"{name}: archive member {info.filename[:100]!r} is not a .npy array"
            )
        if key in members:
            raise DatasetError(f"{name}: archive member {info.filename[:100]!r} appears twice")
        try:
            fh, (shape, _fortran, dtype) = _open_data(zf, info)
            with fh:
                header_len = fh.tell()
        except (ValueError, EOFError, OSError, zipfile.BadZipFile) as exc:
            raise DatasetError(
                f"{name}: {info.filename[:100]}: not a readable .npy: {exc}"
            ) from exc
        if dtype.hasobject:
            raise DatasetError(f"{name}: {key} is an object array (refused: nothing is unpickled)")
        member = _Member(info, tuple(int(d) for d in shape), dtype, header_len)
        declared = member.count * dtype.itemsize
        held = info.file_size - header_len
        if declared != held:
            raise DatasetError(
                f"{name}: {key} declares {member.shape} {dtype} ({declared} bytes) but holds "
                f"{held} bytes"
            )
        members[key] = member
    return members


def _chunks(zf: zipfile.ZipFile, member: _Member) -> Any:
    """The member's values in flat chunks of about 4 MiB (memory bounded by the chunk)."""
    per = max(1, _CHUNK_BYTES // member.dtype.itemsize)
    left = member.count
    fh, _ = _open_data(zf, member.info)
    with fh:
        while left > 0:
            take = min(per, left)
            want = take * member.dtype.itemsize
            buf = fh.read(want)
            if len(buf) != want:
                raise DatasetError(f"{member.info.filename}: truncated")
            yield np.frombuffer(buf, dtype=member.dtype)
            left -= take


def inspect_dataset(
    path: str | Path, env_id: str | None = None, name: str | None = None
) -> DatasetMetadata:
    """Validates a dataset file like ``load_dataset`` without loading its arrays: shapes
    and dtypes from the .npy headers first (a member that is not .npy, an object array or a
    header declaring more data than the member holds is refused before anything is read),
    then the values in chunks, so memory stays small whatever the file declares. ``name``
    is the file name used in messages."""
    path = Path(path)
    name = name or path.name
    try:
        with zipfile.ZipFile(path) as zf:
            return _inspect(zf, name, env_id)
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise DatasetError(f"{name} is not a readable .npz archive (truncated?): {exc}") from exc


def _inspect(zf: zipfile.ZipFile, name: str, env_id: str | None) -> DatasetMetadata:
    members = _read_headers(zf, name)
    missing = [n for n in REQUIRED_ARRAYS if n not in members]
    if missing:
        raise DatasetError(f"{name}: missing arrays {', '.join(missing)}")
    meta_member = members["metadata"]
    if meta_member.dtype.kind != "U" or meta_member.shape != ():
        raise DatasetError(f"{name}: metadata must be a 0-d unicode array holding JSON")
    if meta_member.info.file_size > MAX_METADATA_BYTES:
        raise DatasetError(f"{name}: metadata over {MAX_METADATA_BYTES} bytes")
    with zf.open(meta_member.info) as fh:
        raw = str(np.lib.format.read_array(fh, allow_pickle=False)[()])
    meta = parse_metadata(raw, name)

    states, next_states = members["states"], members["next_states"]
    for key, m in (("states", states), ("next_states", next_states)):
        if m.dtype.kind not in "fiu":
            raise DatasetError(f"{name}: {key} has dtype {m.dtype}, expected numbers")
        if len(m.shape) < 2 or m.shape[0] == 0:
            raise DatasetError(f"{name}: {key} must be (N, *obs_shape) with N > 0, got {m.shape}")
    if states.shape != next_states.shape:
        raise DatasetError(
            f"{name}: states {states.shape} and next_states {next_states.shape} differ"
        )
    n = states.shape[0]
    episodes = members["episodes"]
    if episodes.shape != (n,) or episodes.dtype.kind not in "iu":
        raise DatasetError(
            f"{name}: episodes must be {n} integers, got {episodes.shape} {episodes.dtype}"
        )
    actions = members.get("actions")
    if actions is not None and (actions.shape != (n,) or actions.dtype.kind not in "iu"):
        raise DatasetError(
            f"{name}: actions must be {n} integers, got {actions.shape} {actions.dtype}"
        )
    # the values, chunk by chunk
    for key, m in (("states", states), ("next_states", next_states)):
        if m.dtype.kind == "f" and not all(np.isfinite(c).all() for c in _chunks(zf, m)):
            raise DatasetError(f"{name}: {key} contains NaN or infinite values")
    n_episodes, last = 0, None
    for chunk in _chunks(zf, episodes):
        values = chunk.astype(np.int64)
        if last is not None:
            values = np.concatenate(([last], values))
        steps = np.diff(values)
        if np.any(steps < 0):
            raise DatasetError(f"{name}: episodes must be non-decreasing")
        n_episodes += int(np.count_nonzero(steps)) + (1 if last is None else 0)
        last = values[-1]
    actions_max = None
    if actions is not None:
        for chunk in _chunks(zf, actions):
            if chunk.min() < 0:
                raise DatasetError(f"{name}: actions must be >= 0")
            actions_max = max(int(chunk.max()), actions_max or 0)
    obs_shape = tuple(states.shape[1:])
    vectors = [members.get(key) for key in VECTOR_ARRAYS]
    _check_vector_shapes(name, n, [None if v is None else (v.shape, v.dtype) for v in vectors])
    _check_fit(meta, n, obs_shape, actions_max, name, env_id, (states.dtype, next_states.dtype))
    return _metadata(meta, n, obs_shape, n_episodes, actions is not None)


def record_dataset(config: DatasetConfig, expert_dir: Path | None = None) -> Dataset:
    """Records ``config.size`` (s, s') pairs from the shipped expert (or the one in
    ``expert_dir``, e.g. another PPO seed), whole episodes at a time.

    Episode k is reset with seed ``config.seed * 100_003 + k``; the noisy expert draws its random
    actions from a generator seeded with ``config.seed``. The last episode is cut when the
    budget is reached (its transitions are still valid: no pair crosses a reset).
    """
    from ilpo.experts.policy import load_expert

    info = env_info(config.env)
    expert = load_expert(config.env, expert_dir)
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


def observe_transitions(transitions: Transitions, obs_map: ObservationMap | None) -> Transitions:
    """Recorded transitions in the run's space: states and next states through the one map
    (unchanged for ``raw``)."""
    if obs_map is None:
        return transitions
    return replace(
        transitions,
        states=obs_map.apply(transitions.states),
        next_states=obs_map.apply(transitions.next_states),
    )
