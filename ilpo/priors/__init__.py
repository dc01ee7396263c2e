"""The ILPO-MP mode prior: agglomerative Ward clustering of transitions Delta = s' - s (Sec. 4.2).

The dendrogram is built once (``ilpo.priors.ward.ward_linkage``: exact Ward by reciprocal nearest
neighbours on a k-d tree from 8,192 points on, ``fastcluster.linkage_vector`` below; O(n d)
memory, no n x n matrix) and then cut at any number of clusters.
A cut at k undoes the last k - 1 merges, so it has exactly k clusters even when merge heights
tie (``scipy``'s ``fcluster(..., 'maxclust')`` may return fewer then). Cuts at k = 2..K are
nested: each one splits one cluster of the previous, which is what lets the Procrustes sweep
(``ilpo.diagnostics``) serve every k from a single pass over the distances.

Labels are numbered by first occurrence: the cluster of sample 0 is 0, the next cluster met
in sample order is 1, and so on, so a cut is deterministic for given data.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def as_points(data: np.ndarray, name: str = "data") -> np.ndarray:
    """A float64 (n, d) copy of ``data`` (trailing dimensions flattened), checked for NaN/inf."""
    arr = np.asarray(data)
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim < 2 or arr.shape[0] == 0 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty (n, d) array, got shape {arr.shape}")
    points = np.array(arr.reshape(arr.shape[0], -1), dtype=np.float64, copy=True, order="C")
    if not np.isfinite(points).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return points


def _check_k(k: int, n: int) -> int:
    if isinstance(k, bool) or not isinstance(k, int | np.integer):
        raise ValueError(f"number of clusters must be an integer, got {k!r}")
    k = int(k)
    if k < 2:
        raise ValueError(f"number of clusters k={k} is below 2: one cluster is no mode prior")
    if k > n:
        raise ValueError(f"number of clusters k={k} exceeds the {n} samples")
    return k


def first_occurrence_labels(labels: np.ndarray) -> np.ndarray:
    """Renumbers ``labels`` 0..m-1 in order of first occurrence (int64)."""
    uniq, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq), dtype=np.int64)
    return rank[inverse.reshape(-1)]


class Dendrogram:
    """Ward dendrogram of the rows of an (n, d) array, cut at any number of clusters."""

    def __init__(self, data: np.ndarray) -> None:
        points = as_points(data)
        if points.shape[0] < 2:
            raise ValueError(f"clustering needs at least 2 samples, got {points.shape[0]}")
        self.n: int = int(points.shape[0])
        # Imported here: the linkage needs fastcluster and scipy.spatial (~0.5 s), and every
        # training run imports this module though only a run with a mode prior ever clusters.
        from ilpo.priors.ward import ward_linkage

        self.linkage: np.ndarray = ward_linkage(points)
        # Children of merge i (node n + i) as Python ints: the top-down walk below is a loop.
        self._children: np.ndarray = self.linkage[:, :2].astype(np.int64)

    def _top_clusters(self, k: int) -> list[int]:
        """Node ids of the k clusters left after undoing the last k - 1 merges."""
        n = self.n
        nodes = {2 * n - 2}
        for undone in range(1, k):
            merge = n - 1 - undone  # the merge whose node is split next
            nodes.remove(n + merge)
            nodes.update(int(c) for c in self._children[merge])
        return sorted(nodes)

    def _fine_labels(self, k: int) -> np.ndarray:
        """Raw (not yet renumbered) cluster index of every sample at the cut with k clusters."""
        n = self.n
        owner = np.full(2 * n - 1, -1, dtype=np.int64)
        for idx, node in enumerate(self._top_clusters(k)):
            owner[node] = idx
        children = self._children.tolist()
        # Merges below the cut, last first: a node's owner is known before its children's.
        for merge in range(n - k - 1, -1, -1):
            own = owner[n + merge]
            a, b = children[merge]
            owner[a] = own
            owner[b] = own
        return owner[:n]

    def nested_cuts(self, k_max: int) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """The cut at ``k_max`` and how every coarser cut is made of its clusters.

        Returns ``(fine, maps)``: ``fine`` are the labels at ``k_max`` (first occurrence) and
        ``maps[k]`` (k = 1..k_max) an array of length ``k_max`` with ``labels_k = maps[k][fine]``,
        also numbered by first occurrence.
        """
        k_max = _check_k(k_max, self.n)
        n = self.n
        raw = self._fine_labels(k_max)
        fine = first_occurrence_labels(raw)
        # Node id of each fine cluster, in the renumbered order.
        top = np.array(self._top_clusters(k_max), dtype=np.int64)
        node_of_fine = np.empty(k_max, dtype=np.int64)
        node_of_fine[fine] = top[raw]
        # Redo the last merges one by one (k_max -> 1 clusters), tracking each fine cluster's node.
        assign = node_of_fine.copy()
        maps: dict[int, np.ndarray] = {k_max: np.arange(k_max, dtype=np.int64)}
        for k in range(k_max, 1, -1):
            merge = n - k  # joining two of the k clusters gives the cut at k - 1
            a, b = self._children[merge]
            assign[(assign == a) | (assign == b)] = n + merge
            # Fine clusters are numbered by first occurrence, so numbering the coarse ones by
            # their first fine member numbers them by first occurrence in the data too.
            maps[k - 1] = first_occurrence_labels(assign)
        return fine, maps

    def cut(self, k: int) -> np.ndarray:
        """Labels 0..k-1 (int64) of the n samples at the cut with exactly k clusters."""
        k = _check_k(k, self.n)
        return first_occurrence_labels(self._fine_labels(k))

    def cuts(self, ks: Iterable[int]) -> dict[int, np.ndarray]:
        """Labels for several k; one top-down walk at the largest k serves all of them."""
        ks = [_check_k(k, self.n) for k in ks]
        if not ks:
            return {}
        fine, maps = self.nested_cuts(max(ks))
        return {k: maps[k][fine] for k in ks}


def cluster_labels(deltas: np.ndarray, k: int) -> np.ndarray:
    """ILPO-MP pseudo-labels z^1 (Algorithm 1): Ward clusters of the transitions, 0..k-1."""
    points = as_points(deltas, "deltas")
    _check_k(k, points.shape[0])
    return Dendrogram(points).cut(k)


def binary_dimensions(states: np.ndarray) -> np.ndarray:
    """Indices of the state dimensions that only take the values 0 and 1 (contact flags)."""
    flat = np.asarray(states).reshape(len(states), -1)
    return np.flatnonzero(np.all((flat == 0) | (flat == 1), axis=0))


def prior_features(
    points: np.ndarray, features: str = "raw", states: np.ndarray | None = None
) -> np.ndarray:
    """What the mode prior clusters, from the prior's points (vector deltas s' - s).

    ``raw``: the points as they are (Alg. 1); ``standardized``: each dimension divided by its
    standard deviation (on raw MountainCar deltas the action barely moves the Ward clusters);
    ``no-binary``: standardized, without the dimensions whose states are 0/1 (``states``
    given; LunarLander's leg flags make junk clusters).
    """
    if features == "raw":
        return points
    if features not in ("standardized", "no-binary"):
        raise ValueError(
            f"unknown prior features {features!r}; one of raw, standardized, no-binary"
        )
    x = np.asarray(points, dtype=np.float64).reshape(len(points), -1)
    if features == "no-binary":
        if states is None:
            raise ValueError("prior features 'no-binary' need the states to find 0/1 dimensions")
        keep = np.setdiff1d(np.arange(x.shape[1]), binary_dimensions(states))
        if keep.size == 0:
            raise ValueError("prior features 'no-binary': every dimension is binary")
        x = x[:, keep]
    std = x.std(axis=0)
    return (x - x.mean(axis=0)) / np.where(std > 0, std, 1.0)
