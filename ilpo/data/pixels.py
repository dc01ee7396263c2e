"""Pixel datasets: the vector expert's own trajectories rendered as images, and their reduction.

The paper's Pong from pixels uses "the same expert dataset as the vector Pong experiment,
but now observations are in pixel space" (Sec. 6.1). So a pixel dataset is never recorded
by a pixel expert: ``render_pixel_dataset`` takes a vector recording (``ilpo.data.datasets``) and
draws every state with the environment's own renderer (``ilpo.environments.pong.render_state``):

- frames are 64x64 grey uint8 (the size ``ilpo/PongPixels-v0`` observes: the 2x2 ball stays
  visible, and a conv step costs a quarter of 128x128); an observation is a stack of the
  previous and the current frame (``FRAME_STACK`` = 2, channels last, oldest first): one
  frame cannot show where the ball moves, which the vector state tells by its previous ball
  position. The first state of an episode repeats its frame, as the environment does at reset.
- ``states`` and ``next_states`` are (N, 64, 64, 2) uint8 (16 KiB per transition, compressed
  on disk to a few hundred bytes: mostly black); the episodes and actions are the vector
  recording's; the vector states are kept beside them under ``vector_states`` and
  ``vector_next_states`` for diagnostics (renderer checks, comparing priors) only.

The mode prior of ILPO-MP clusters transitions. Raw delta images (8,192 values, almost all
zero) are reduced first by one fixed, documented map (``reduce_transitions``): mean-pool
4x4 (64x64 -> 16x16 per channel, values in the model's [-2, 2] delta scale), then PCA to
``PCA_COMPONENTS`` = 50 dimensions fitted on all the transitions. Both passes stream over
chunks, so memory stays O(N x 50 + chunk x 8192), never an N x 8192 float matrix.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ilpo.config import DatasetConfig
from ilpo.data.datasets import (
    Dataset,
    DatasetError,
    Transitions,
    cached_dataset_path,
    get_dataset,
    load_dataset,
    save_dataset,
)
from ilpo.environments.registry import env_info

#: The image environment of each vector environment whose recordings can be rendered.
PIXEL_TWINS: dict[str, str] = {
    "ilpo/Pong-v0": "ilpo/PongPixels-v0",
    "ilpo/Wimblepong-v0": "ilpo/WimblepongPixels-v0",
}
POOL = 4
"""Side of the mean-pooling window of the prior's reduction (64x64 -> 16x16)."""
PCA_COMPONENTS = 50
"""Dimensions the pooled transitions are projected to before Ward clustering."""
CHUNK = 2048
"""Transitions per chunk of the streamed reduction (memory only, not results)."""


def _renderer(vector_env: str) -> Callable[[np.ndarray], np.ndarray]:
    if vector_env == "ilpo/Pong-v0":
        from ilpo.environments.pong import render_state

        return render_state
    if vector_env == "ilpo/Wimblepong-v0":
        from ilpo.environments.wimblepong import render_state as render_wimblepong

        return render_wimblepong
    raise ValueError(
        f"no renderer for {vector_env!r}: pixel datasets are rendered from {', '.join(PIXEL_TWINS)}"
    )


def render_frames(vector_env: str, vectors: np.ndarray) -> np.ndarray:
    """(N, d) vector observations -> (N, H, W, 1) uint8 frames, one per row."""
    render = _renderer(vector_env)
    first = render(vectors[0])
    out = np.empty((len(vectors), *first.shape), dtype=np.uint8)
    for i, v in enumerate(vectors):
        out[i] = render(v)
    return out


def stack_indices(episodes: np.ndarray, frame_stack: int) -> np.ndarray:
    """(N, frame_stack) row indices of the frames of each state's stack, oldest first.

    Frame j of state i is state i - (frame_stack - 1 - j) of the same episode, clamped to the
    episode's first state (the environment's reset stack repeats the first frame).
    """
    n = len(episodes)
    rows = np.arange(n)
    starts = np.r_[True, episodes[1:] != episodes[:-1]] if n else np.zeros(0, bool)
    first = np.maximum.accumulate(np.where(starts, rows, 0))  # first row of i's episode
    back = np.arange(frame_stack - 1, -1, -1)  # frame_stack - 1, ..., 0
    return np.maximum(rows[:, None] - back[None, :], first[:, None])


def render_pixel_dataset(vector: Dataset, frame_stack: int = 2) -> Dataset:
    """The same transitions as images: see the module docstring."""
    meta = vector.metadata
    if meta.env_id not in PIXEL_TWINS:
        raise ValueError(
            f"dataset of {meta.env_id!r} cannot be rendered: pixel datasets come from "
            f"{', '.join(PIXEL_TWINS)} recordings"
        )
    if frame_stack < 1:
        raise ValueError(f"frame_stack must be at least 1, got {frame_stack}")
    tr = vector.transitions
    if tr.states.ndim != 2:
        raise ValueError(f"expected vector states (N, d), got {tr.states.shape}")
    s_frames = render_frames(meta.env_id, tr.states)  # (N, H, W, 1)
    n_frames = render_frames(meta.env_id, tr.next_states)
    idx = stack_indices(tr.episodes, frame_stack)
    # (N, stack, H, W, 1) -> (N, H, W, stack): channels last, oldest first.
    states = np.moveaxis(s_frames[idx, ..., 0], 1, -1)
    # The next stack drops the oldest frame and appends the rendered next state.
    next_states = np.concatenate([states[..., 1:], n_frames], axis=-1)
    pixel_env = PIXEL_TWINS[meta.env_id]
    metadata = replace(
        meta,
        env_id=pixel_env,
        obs_shape=tuple(states.shape[1:]),
        source=f"rendered from {meta.env_id}",
        frame_stack=frame_stack,
    )
    return Dataset(
        transitions=Transitions(states, next_states, tr.episodes.copy()),
        metadata=metadata,
        actions=vector.actions,
        vector_states=np.asarray(tr.states, dtype=np.float32),
        vector_next_states=np.asarray(tr.next_states, dtype=np.float32),
    )


def pixel_dataset_path(config: DatasetConfig, frame_stack: int, root: Path | None = None) -> Path:
    """Cache file of the rendering of ``config``'s vector recording (same digest, same seed)."""
    vector_path = cached_dataset_path(config, root)
    twin = PIXEL_TWINS[config.env].replace("/", "_")
    return vector_path.with_name(f"{twin}-stack{frame_stack}-from-{vector_path.name}")


def get_pixel_dataset(
    config: DatasetConfig, frame_stack: int = 2, root: Path | None = None
) -> tuple[Dataset, Path, bool]:
    """The pixel dataset of the vector recording ``config`` (an ``ilpo/Pong-v0`` config), from
    the cache or rendered (and the vector data recorded) on first use.

    Returns (data, path, rendered).
    """
    if config.env not in PIXEL_TWINS:
        raise ValueError(
            f"{config.env!r} has no image twin: pixel datasets are rendered from "
            f"{', '.join(PIXEL_TWINS)} recordings"
        )
    pixel_env = PIXEL_TWINS[config.env]
    path = pixel_dataset_path(config, frame_stack, root)
    if path.exists():
        try:
            return load_dataset(path, env_id=pixel_env), path, False
        except DatasetError:
            path.unlink(missing_ok=True)  # a damaged cache entry is rendered again
    vector, _, _ = get_dataset(config, root)
    dataset = render_pixel_dataset(vector, frame_stack)
    if dataset.metadata.obs_shape != env_info(pixel_env).obs_shape:
        raise DatasetError(
            f"frame_stack={frame_stack} gives observations {dataset.metadata.obs_shape}, "
            f"but {pixel_env} observes {env_info(pixel_env).obs_shape}"
        )
    save_dataset(dataset, path)
    return dataset, path, True


# ------------------------------------------------------------------------ the prior's reduction


def is_pixel_data(transitions: Transitions) -> bool:
    """Image observations (H, W, C) of uint8: the datasets this module makes."""
    return transitions.states.ndim == 4 and transitions.states.dtype == np.uint8


def pool_frames(frames: np.ndarray, pool: int = POOL) -> np.ndarray:
    """(n, H, W, C) uint8 -> (n, H/pool * W/pool * C) float32 means in the model's [-1, 1]."""
    n, h, w, c = frames.shape
    if h % pool or w % pool:
        raise ValueError(f"frames of {h}x{w} cannot be pooled by {pool}")
    # Integer sums, rows then columns (4x faster than a float mean; 16 x 255 fits uint16).
    rows = frames.reshape(n, h // pool, pool, w * c).sum(axis=2, dtype=np.uint16)
    sums = rows.reshape(n, h // pool, w // pool, pool, c).sum(axis=3, dtype=np.uint16)
    return sums.reshape(n, -1).astype(np.float32) * (1.0 / (127.5 * pool * pool)) - 1.0


@dataclass(frozen=True)
class Reduction:
    """A fitted pooled-PCA map: x -> (pool(x) - mean) @ components."""

    mean: np.ndarray
    components: np.ndarray  # (pooled_dim, n_components)
    explained_variance_ratio: float


def _chunks(n: int) -> range:
    return range(0, n, CHUNK)


def _fit_pca(
    pooled_chunk: Callable[[int, int], np.ndarray], n: int, n_components: int
) -> Reduction:
    """PCA from the streamed sum and scatter of the pooled rows (float64)."""
    total: np.ndarray | None = None
    scatter: np.ndarray | None = None
    for a in _chunks(n):
        x = pooled_chunk(a, min(a + CHUNK, n)).astype(np.float64)
        if total is None or scatter is None:
            total, scatter = np.zeros(x.shape[1]), np.zeros((x.shape[1], x.shape[1]))
        total += x.sum(axis=0)
        scatter += x.T @ x
    assert total is not None and scatter is not None
    mean = total / n
    cov = (scatter - n * np.outer(mean, mean)) / max(n - 1, 1)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values)[::-1][: min(n_components, len(values))]
    vectors = vectors[:, order]
    # Deterministic signs: each component's largest loading positive.
    flip = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])])
    vectors = vectors * np.where(flip == 0, 1.0, flip)
    trace = float(np.trace(cov))
    kept = float(np.clip(values[order], 0, None).sum())
    return Reduction(mean, vectors, kept / trace if trace > 0 else 0.0)


def _project(
    pooled_chunk: Callable[[int, int], np.ndarray], n: int, reduction: Reduction
) -> np.ndarray:
    out = np.empty((n, reduction.components.shape[1]), dtype=np.float64)
    for a in _chunks(n):
        b = min(a + CHUNK, n)
        out[a:b] = (pooled_chunk(a, b).astype(np.float64) - reduction.mean) @ reduction.components
    return out


def reduce_transitions(
    transitions: Transitions, rows: np.ndarray | None = None, n_components: int = PCA_COMPONENTS
) -> tuple[np.ndarray, Reduction]:
    """The prior's points of pixel transitions: pooled delta images, PCA to ``n_components``.

    ``rows`` (a subset, in order) restricts both the fit and the projection. Returns
    (points (n, n_components) float64, the fitted reduction).
    """
    states, nxt = transitions.states, transitions.next_states
    rows = np.arange(len(transitions)) if rows is None else np.asarray(rows)

    def pooled(a: int, b: int) -> np.ndarray:
        r = rows[a:b]
        # Mean pooling is linear: pool(s') - pool(s) = pool(s' - s), in the [-2, 2] delta scale.
        return pool_frames(nxt[r]) - pool_frames(states[r])

    reduction = _fit_pca(pooled, len(rows), n_components)
    return _project(pooled, len(rows), reduction), reduction


def reduce_states(
    transitions: Transitions, rows: np.ndarray | None = None, n_components: int = PCA_COMPONENTS
) -> tuple[np.ndarray, Reduction]:
    """The same reduction of the states themselves (states-vs-clusters, Table 1)."""
    states = transitions.states
    rows = np.arange(len(transitions)) if rows is None else np.asarray(rows)

    def pooled(a: int, b: int) -> np.ndarray:
        return pool_frames(states[rows[a:b]])

    reduction = _fit_pca(pooled, len(rows), n_components)
    return _project(pooled, len(rows), reduction), reduction


def prior_points(transitions: Transitions) -> np.ndarray:
    """What ILPO-MP clusters for its mode prior: raw deltas for vectors, reduced for images.

    The pipeline calls ``ilpo.priors.cluster_labels(prior_points(data), k)`` and
    ``select_latents(prior_points(data))`` for either kind of data.
    """
    if is_pixel_data(transitions):
        return reduce_transitions(transitions)[0]
    return transitions.deltas
