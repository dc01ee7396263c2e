"""Exact Ward linkage of many points: reciprocal nearest neighbours, found on a k-d tree.

``fastcluster.linkage_vector(X, method="ward")`` compares every pair of clusters: O(n^2 d)
time (8 to 15 s for the 50,000 transitions of an analysis). Ward's linkage is *reducible*:
when a and b are nearer each other than either is to i, the merged cluster is no nearer to i
than the nearer of a and b (Lance-Williams). Hence every pair of reciprocal nearest
neighbours (RNN: each is the other's nearest cluster) is a merge of the one Ward hierarchy,
whatever else merges first, and a merge never brings a third cluster nearer to i than i's
own nearest neighbour (Murtagh 1983; the nearest-neighbour chain rests on the same facts).

``ward_linkage`` therefore merges *all* RNN pairs at once, round after round:

- Ward's dissimilarity of clusters i, j is ``s_i s_j / (s_i + s_j) |c_i - c_j|^2`` (sizes s,
  centroids c), half the squared merge height. It is at least ``f(s_i, s_min) |c_i - c_j|^2``
  with ``s_min`` the smallest active size, so the k Euclidean nearest centroids (a scipy k-d
  tree of the active centroids) settle the nearest cluster of i as soon as that bound at the
  k-th of them is above the best candidate; otherwise k grows, and brute force ends it.
- Only clusters whose nearest neighbour was merged are searched again, and most of them not
  even that: the merged cluster is their nearest when it is nearer than their second nearest
  (a lower bound that no merge can lower, by reducibility).
- Identical points are merged first, at height 0 (their order does not change any cluster).

Equality with fastcluster: the centroids are fastcluster's (``(c_a s_a + c_b s_b) / (s_a +
s_b)``), squared distances are summed in dimension order as it does, so both take the same
decisions wherever a decision is not a tie. *Exact* ties (float32 data can hold points at
exactly equal distances) go to the cluster in the earlier row of fastcluster's table here
(its last point's index), by its heap order in fastcluster, which mostly agree; either choice
is a valid Ward hierarchy. A near tie that is not exact (relative gap below ``TIE``) between
original points (not merged, no copies: their values ``0.5 |x - y|^2`` are the very floats
fastcluster compares) is decided by the same comparison; any other near tie, and merge
heights among the top ``TOP_GUARD`` merges within ``TIE`` of each other (whose order fixes
every cut at k <= ``TOP_GUARD``), make this give up and run fastcluster.
Below ``FAST_MIN`` points fastcluster is faster and always used.
"""

from __future__ import annotations

import fastcluster
import numpy as np
from scipy.spatial import cKDTree

#: Below this many points fastcluster is used (it is faster there).
FAST_MIN = 8192
#: Relative gap under which two candidate merges count as tied.
TIE = 1e-10
#: The top merges whose heights must be distinct (by ``TIE``): cuts at k <= TOP_GUARD.
TOP_GUARD = 256
#: Active clusters at or below which nearest neighbours are found by brute force.
_BRUTE = 2048
#: Euclidean neighbours asked for, in turn, while the size bound is not met (then brute
#: force); clusters of at least _START_SIZES[i] points start at _KS[i + 1].
_KS = (4, 16, 64, 256)
_START_SIZES = (2, 8, 32)
#: Rounds after which fastcluster takes over (a safeguard: 50,000 points take about 100).
_MAX_ROUNDS = 5000
#: Candidates kept per cluster for the next search.
_CACHE = 8
#: Entries per brute-force block (memory).
_CHUNK = 1 << 21

_NONE = np.iinfo(np.int64).max


class NearTie(Exception):
    """Two candidate merges are within ``TIE`` without being equal: fastcluster decides."""


def ward_linkage(points: np.ndarray) -> np.ndarray:
    """Ward linkage (scipy's (n - 1) x 4 format, heights as ``fastcluster``'s) of float64
    (n, d) points: the RNN rounds from ``FAST_MIN`` points on, fastcluster below that and
    wherever the rounds meet a near tie."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.shape[0] >= FAST_MIN:
        try:
            return rnn_linkage(pts)
        except NearTie:
            pass
    return np.asarray(fastcluster.linkage_vector(pts, method="ward"))


def rnn_linkage(points: np.ndarray) -> np.ndarray:
    """Ward linkage by reciprocal-nearest-neighbour rounds (module docstring); raises
    ``NearTie`` where it cannot promise fastcluster's decisions."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    n = pts.shape[0]
    if n < 2:
        raise ValueError(f"clustering needs at least 2 samples, got {n}")
    uniq, inverse, counts = np.unique(pts, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n_uniq = uniq.shape[0]
    zero_rows, rep = _duplicate_merges(inverse, counts, n)
    last = np.zeros(n_uniq, dtype=np.int64)
    np.maximum.at(last, inverse, np.arange(n))  # the last copy of each unique point
    z_rnn = _Rounds(uniq, counts.astype(np.float64), last).run() if n_uniq > 1 else None

    z = np.empty((n - 1, 4))
    n0 = zero_rows.shape[0]
    z[:n0] = zero_rows
    if z_rnn is not None:
        a, b, value, sizes = z_rnn
        # Node ids: points keep theirs (a duplicate group is its last zero merge), merges of
        # the rounds follow the zero merges in height order.
        ids = np.concatenate([rep, n + n0 + np.arange(n_uniq - 1)])
        ia, ib = ids[a], ids[b]
        z[n0:, 0] = np.minimum(ia, ib)
        z[n0:, 1] = np.maximum(ia, ib)
        z[n0:, 2] = np.sqrt(2.0 * value)
        z[n0:, 3] = sizes
    return z


def _duplicate_merges(
    inverse: np.ndarray, counts: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Linkage rows merging identical points at height 0 (each group chained in index
    order), and the node id that stands for each unique point afterwards."""
    order = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rep = order[starts].astype(np.int64)
    dup = np.flatnonzero(counts > 1)
    if dup.size == 0:
        return np.empty((0, 4)), rep
    # Within a group of c copies: merge j (j = 1..c-1) joins copy j to the node of the
    # previous merge (the first copy for j = 1).
    lengths = counts[dup] - 1
    total = int(lengths.sum())
    group = np.repeat(np.arange(dup.size), lengths)
    within = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    node = n + np.arange(total)
    copy = order[starts[dup][group] + within + 1]
    prev = np.where(within == 0, order[starts[dup][group]], node - 1)
    rows = np.empty((total, 4))
    rows[:, 0] = np.minimum(prev, copy)
    rows[:, 1] = np.maximum(prev, copy)
    rows[:, 2] = 0.0
    rows[:, 3] = within + 2
    rep[dup] = node[np.cumsum(lengths) - 1]
    return rows, rep


class _Rounds:
    """The RNN rounds over the unique points (sizes = their multiplicities)."""

    def __init__(self, points: np.ndarray, sizes: np.ndarray, rows: np.ndarray) -> None:
        m, d = points.shape
        total = 2 * m - 1
        self.m = m
        # One array per dimension: gathers of one coordinate stay contiguous.
        self.cols = [np.empty(total) for _ in range(d)]
        for t in range(d):
            self.cols[t][:m] = points[:, t]
        self.size = np.zeros(total)
        self.size[:m] = sizes
        self.active = np.zeros(total, dtype=bool)
        self.active[:m] = True
        self.parent = np.full(total, -1, dtype=np.int64)
        self.nn = np.full(total, -1, dtype=np.int64)
        self.best = np.full(total, np.inf)
        self.second = np.full(total, np.inf)
        # The _CACHE best candidates of the last search and a lower bound of every cluster
        # that descends from none of them (for _repoint).
        self.second_id = np.full(total, -1, dtype=np.int64)
        # Original points (not merged, no copies): their values are fastcluster's floats.
        self.pristine = np.zeros(total, dtype=bool)
        self.pristine[:m] = sizes == 1
        self.cand = np.full((total, _CACHE), -1, dtype=np.int64)
        self.cand_bound = np.full(total, np.inf)
        # Exact ties go to the cluster of the smallest priority, fastcluster's row: the last
        # index among its points (that algorithm keeps a merged cluster in the row of its
        # later part). Active clusters have distinct rows, so the order is total and the
        # smallest (value, pair) is reciprocal: every round merges at least one pair.
        self.priority = np.zeros(total, dtype=np.int64)
        self.priority[:m] = rows

    # ------------------------------------------------------------------ dissimilarities

    def _value(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Ward's dissimilarity of clusters i and j (broadcast), squared distance summed in
        dimension order (as fastcluster)."""
        acc = None
        for col in self.cols:
            diff = col[i] - col[j]
            diff *= diff
            acc = diff if acc is None else np.add(acc, diff, out=acc)
        si, sj = self.size[i], self.size[j]
        assert acc is not None
        return acc * (si * sj / (si + sj))

    def _pick(
        self, vals: np.ndarray, ids: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per row: the id of the smallest value (ties: the smallest priority), that value,
        the smallest value among the other clusters and its id."""
        rows = np.arange(ids.shape[0])
        b1 = vals.min(axis=1)
        col = np.where(vals == b1[:, None], self.priority[ids], _NONE).argmin(axis=1)
        first = ids[rows, col]
        col2 = np.where(ids == first[:, None], np.inf, vals).argmin(axis=1)
        return first, b1, vals[rows, col2], ids[rows, col2]

    def _set(
        self,
        rows: np.ndarray,
        picked: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        bound: np.ndarray,
    ) -> None:
        """Stores a search: nearest, its value, the second nearest (or the bound of the
        unseen clusters, below it: no id then)."""
        first, b1, b2, second_id = picked
        self.nn[rows], self.best[rows] = first, b1
        self.second[rows] = np.minimum(b2, bound)
        self.second_id[rows] = np.where(b2 <= bound, second_id, -1)

    # ------------------------------------------------------------------ nearest clusters

    def _nearest(self, query: np.ndarray, act: np.ndarray) -> None:
        """nn, best, second (a lower bound of the second nearest) of ``query`` among ``act``."""
        if query.size == 0:
            return
        if act.size <= _BRUTE:
            self._brute(query, act)
            return
        tree = cKDTree(np.column_stack([col[act] for col in self.cols]), leafsize=32)
        s_min = float(self.size[act].min())
        # Bigger clusters need more neighbours for the size bound: they start further up.
        level = np.searchsorted(_START_SIZES, self.size[query], side="right")
        carry = query[:0]
        for step, k in enumerate(_KS):
            if k >= act.size:  # as many neighbours as clusters: brute force for the rest
                todo = np.concatenate([carry, query[level >= step]])
                break
            todo = np.concatenate([carry, query[level == step]])
            if todo.size == 0:
                continue
            dist, idx = tree.query(np.column_stack([col[todo] for col in self.cols]), k=k)
            cand = act[idx]
            vals = self._value(todo[:, None], cand)
            vals[cand == todo[:, None]] = np.inf
            # Unseen clusters are at least the k-th distance away, and at least s_min big.
            s_q = self.size[todo]
            bound = (s_q * s_min / (s_q + s_min)) * dist[:, -1] ** 2 * (1.0 - TIE)
            ok = vals.min(axis=1) < bound
            self._settle(todo[ok], vals[ok], cand[ok], bound[ok])
            carry = todo[~ok]
        else:
            todo = carry
        self._brute(todo, act)

    def _brute(self, query: np.ndarray, act: np.ndarray) -> None:
        step = max(1, _CHUNK // act.size)
        for s in range(0, query.size, step):
            q = query[s : s + step]
            vals = self._value(q[:, None], act[None, :])
            vals[act[None, :] == q[:, None]] = np.inf
            ids = np.broadcast_to(act, vals.shape)
            self._settle(q, vals, ids, np.full(q.size, np.inf))

    def _settle(
        self, rows: np.ndarray, vals: np.ndarray, ids: np.ndarray, bound: np.ndarray
    ) -> None:
        """The nearest of ``rows`` among candidates ``ids`` (values ``vals``, inf for self),
        every other cluster at least ``bound`` away; keeps the _CACHE best candidates."""
        if rows.size == 0:
            return
        self._set(rows, self._pick(vals, ids), bound)
        if vals.shape[1] > _CACHE:
            part = np.argpartition(vals, _CACHE, axis=1)
            # the (_CACHE + 1)-th best bounds the candidates not kept
            bound = np.minimum(bound, np.take_along_axis(vals, part[:, _CACHE:], axis=1)[:, 0])
            part = part[:, :_CACHE]
            vals = np.take_along_axis(vals, part, axis=1)
            ids = np.take_along_axis(ids, part, axis=1)
        kept = np.where(np.isinf(vals), -1, ids)
        self.cand[rows] = -1
        self.cand[rows, : kept.shape[1]] = kept
        self.cand_bound[rows] = bound

    # ------------------------------------------------------------------------- rounds

    def run(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Merges (a, b, Ward value, size) in height order (ids: unique points, then merges)."""
        m = self.m
        rec_a, rec_b, rec_v, rec_round = [], [], [], []
        query = np.arange(m)
        next_id, left, rnd = m, m, 0
        while left > 1:
            act = np.flatnonzero(self.active)
            self._nearest(query, act)
            partner = self.nn[act]
            mutual = (self.nn[partner] == act) & (act < partner)
            a, b = act[mutual], partner[mutual]
            if a.size == 0:  # the smallest (value, ids) pair is always reciprocal
                raise NearTie("no reciprocal pair: inconsistent dissimilarities")
            value = self.best[a]
            both = self.pristine[a] & self.pristine[b]
            for end in (a, b):
                near = self.second[end] <= value * (1.0 + TIE)
                # Exact ties (and identical centroids) go by priority. A near tie between
                # original points is decided by values computed as fastcluster computes them
                # (0.5 |x - y|^2, the same floats): by the same comparison.
                rival = self.second_id[end]
                same = both & (rival >= 0) & self.pristine[rival] & self.active[rival]
                if np.any(near & (self.second[end] != value) & (value > 0) & ~same):
                    raise NearTie("candidate merges within the tie tolerance")
            new = np.arange(next_id, next_id + a.size)
            next_id += a.size
            sa, sb = self.size[a], self.size[b]
            total = sa + sb
            for col in self.cols:
                col[new] = (col[a] * sa + col[b] * sb) / total
            self.size[new] = total
            self.priority[new] = np.maximum(self.priority[a], self.priority[b])
            self.active[a] = self.active[b] = False
            self.active[new] = True
            self.parent[a] = self.parent[b] = new
            rec_a.append(a)
            rec_b.append(b)
            rec_v.append(value)
            rec_round.append(np.full(a.size, rnd))
            left -= a.size
            rnd += 1
            if rnd > _MAX_ROUNDS:
                raise NearTie(f"{rnd} rounds: too few reciprocal pairs per round")
            query = np.concatenate([self._repoint(new), new])

        a, b = np.concatenate(rec_a), np.concatenate(rec_b)
        value, rounds = np.concatenate(rec_v), np.concatenate(rec_round)
        # Height order; equal heights: the earlier round first (children before parents).
        order = np.lexsort((rounds, value))
        top = value[order][::-1][: TOP_GUARD + 1]
        if np.any(top[:-1] <= top[1:] * (1.0 + TIE)):
            raise NearTie("near-equal heights among the top merges")
        rank = np.empty(m - 1, dtype=np.int64)
        rank[order] = np.arange(m - 1)
        ids = np.concatenate([np.arange(m), m + rank])  # creation id -> height-order id
        created = m + order
        return ids[a[order]], ids[b[order]], value[order], self.size[created]

    def _repoint(self, new: np.ndarray) -> np.ndarray:
        """After a round, the clusters whose nearest neighbour was merged: those whose new
        nearest is among (the current clusters of) their kept candidates, nearer than the
        bound of all others, take it; the rest are returned, to be searched again.

        Every current cluster either contains a kept candidate (its value is computed here)
        or was merged from clusters none of which is one: no nearer than the bound then, by
        reducibility (each merge joined reciprocal nearest neighbours)."""
        act = np.flatnonzero(self.active[: new[0]])  # older active clusters
        hit = act[self.parent[self.nn[act]] >= 0]
        if hit.size == 0:
            return hit
        cand = self.cand[hit]
        valid = cand >= 0
        while True:  # the current cluster of each candidate
            stale = valid & ~self.active[np.where(valid, cand, 0)]
            if not stale.any():
                break
            cand[stale] = self.parent[cand[stale]]
        self.cand[hit] = cand
        safe = np.where(valid, cand, hit[:, None])
        vals = self._value(hit[:, None], safe)
        vals[~valid | (safe == hit[:, None])] = np.inf
        picked = self._pick(vals, safe)
        bound = self.cand_bound[hit]
        ok = picked[1] < bound * (1.0 - TIE)
        first, b1, b2, rival = picked
        self._set(hit[ok], (first[ok], b1[ok], b2[ok], rival[ok]), bound[ok])
        return hit[~ok]
