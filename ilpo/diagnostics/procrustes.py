"""Procrustes disparity between pairwise-distance matrices (paper Table 1, Fig. 7).

The disparity has exactly the meaning of ``scipy.spatial.procrustes(A, B)`` applied to two
n x n matrices whose columns are the "points": centre each column, scale each matrix to unit
Frobenius norm, align B to A by the optimal rotation and scale; what is left is

    disparity = 1 - (||A_c^T B_c||_* / (||A_c||_F ||B_c||_F))^2      (nuclear norm ||.||_*).

Distances are the 2-norm for states and transitions; for actions or cluster labels the
inequality matrix (1 where the labels differ). The paper's equality matrix gives the same
disparity: 1 1^T is removed by the centring and the sign by the rotation.

Two paths (see docs/analysis.md):

- dense, for small n: builds both n x n matrices and an n x n SVD, like scipy (O(n^3));
- low rank, exact, for any n: when one side is a label matrix B = 1 1^T - Y Y^T, then
  B_c = -Y_c Y^T, L_c^T A_c = L_c^T A, and the nonzero singular values of A_c^T B_c are those
  of (A Y_c) diag(c)^(1/2), an n x k matrix. Only A Y (and A 1) are needed: accumulated tile by
  tile of the distance matrix, each tile computed on the fly, so no n x n matrix ever exists.
  Products with the finest of several nested partitions give every coarser one by summing
  columns, so one pass over the distances serves a whole dendrogram sweep.

Everything is accumulated in float64; the two paths agree with scipy to ~1e-12.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

#: Rows/columns per tile of the distance matrix: 256^2 float64 (512 KiB) stays in cache.
DEFAULT_BLOCK = 256
#: Largest n the dense path accepts (an n x n SVD: ~3 s at 2,000, ~1 min at 5,000).
DENSE_LIMIT = 6000

_NO_SPREAD = "Input matrices must contain >1 unique points"  # scipy's message, same condition


# --------------------------------------------------------------------------------------- dense


def distance_matrix(points: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of ``points`` (trailing dims flattened)."""
    pts = _points(points)
    return _cdist(pts, pts)


def inequality_matrix(labels: np.ndarray) -> np.ndarray:
    """1.0 where two labels differ, 0.0 where they are equal (the action 'distance')."""
    lab = _labels(labels)
    return (lab[:, None] != lab[None, :]).astype(np.float64)


def procrustes_disparity(a: np.ndarray, b: np.ndarray) -> float:
    """Dense reference: the disparity ``scipy.spatial.procrustes(a, b)`` returns."""
    m1 = np.array(a, dtype=np.float64, copy=True)
    m2 = np.array(b, dtype=np.float64, copy=True)
    if m1.ndim != 2 or m1.shape != m2.shape:
        raise ValueError(f"need two 2-D matrices of one shape, got {m1.shape} and {m2.shape}")
    if m1.size == 0:
        raise ValueError("Input matrices must be >0 rows and >0 cols")
    m1 -= m1.mean(axis=0)
    m2 -= m2.mean(axis=0)
    n1, n2 = np.linalg.norm(m1), np.linalg.norm(m2)
    if n1 == 0 or n2 == 0:
        raise ValueError(_NO_SPREAD)
    nuclear = np.linalg.svd((m1 / n1).T @ (m2 / n2), compute_uv=False).sum()
    return float(1.0 - nuclear**2)


# ----------------------------------------------------------------------------------- low rank


@dataclass(frozen=True)
class DistanceProducts:
    """A @ one-hot(labels) for the Euclidean distance matrix A of some points, and its norms.

    ``products[i]`` is A Y_i (n x g_i) for the i-th label set passed to ``distance_products``;
    ``row_sums`` is A 1 and ``frob_sq`` is ||A||_F^2. That is all any distance-vs-labels
    disparity needs (the module docstring says why).
    """

    n: int
    frob_sq: float
    row_sums: np.ndarray
    products: tuple[np.ndarray, ...]
    counts: tuple[np.ndarray, ...]

    @property
    def centred_frob_sq(self) -> float:
        """||A_c||_F^2 = ||A||^2 - n ||mean(A)||^2; A is symmetric, so column means = A 1 / n."""
        return float(self.frob_sq - self.row_sums @ self.row_sums / self.n)

    def disparity(self, index: int = 0, mapping: np.ndarray | None = None) -> float:
        """Disparity between A and the inequality matrix of label set ``index``.

        With ``mapping`` (length g_index), of the coarser labels ``mapping[labels]``: the
        products of a fine partition serve every partition made of its groups.
        """
        prod, counts = self.products[index], self.counts[index]
        if mapping is not None:
            mapping = np.asarray(mapping, dtype=np.int64)
            if mapping.shape != (prod.shape[1],) or mapping.min(initial=0) < 0:
                raise ValueError(f"mapping must hold {prod.shape[1]} group indices >= 0")
            merge = np.zeros((prod.shape[1], int(mapping.max()) + 1))
            merge[np.arange(prod.shape[1]), mapping] = 1.0
            prod, counts = prod @ merge, counts @ merge
        keep = counts > 0  # an empty group adds a zero column: no effect on any term
        prod, counts = prod[:, keep], counts[keep]
        norm_a = self.centred_frob_sq
        norm_b = _label_frob_sq(counts, self.n)
        if norm_a <= 0 or norm_b <= 0:
            raise ValueError(_NO_SPREAD)
        # (A Y_c) diag(c)^(1/2) with A Y_c = A Y - (A 1) c^T / n  (Y_c: centred one-hot)
        w = (prod - np.outer(self.row_sums, counts / self.n)) * np.sqrt(counts)
        nuclear = _nuclear_norm(w)
        return float(1.0 - nuclear**2 / (norm_a * norm_b))

    def disparities(self, index: int, mappings: Sequence[np.ndarray]) -> list[float]:
        """``disparity(index, mapping)`` for every mapping, from one thin QR.

        With ``A Y_c = Q R`` (n x g, R g x g) the matrix of a coarser partition is
        ``(A Y_c) M diag(c M)^(1/2) = Q (R M diag(c M)^(1/2))`` (M: its g x k merge matrix),
        so its singular values are those of the g x k matrix in brackets: one n x g
        factorisation instead of an n x k SVD per partition (equal to rounding).
        """
        prod, counts = self.products[index], self.counts[index]
        norm_a = self.centred_frob_sq
        g = prod.shape[1]
        centred = prod - np.outer(self.row_sums, counts / self.n)
        r = np.linalg.qr(centred, mode="r")
        out = []
        for mapping in mappings:
            mapping = np.asarray(mapping, dtype=np.int64)
            if mapping.shape != (g,) or mapping.min(initial=0) < 0:
                raise ValueError(f"mapping must hold {g} group indices >= 0")
            merge = np.zeros((g, int(mapping.max()) + 1))
            merge[np.arange(g), mapping] = 1.0
            coarse = counts @ merge
            keep = coarse > 0
            norm_b = _label_frob_sq(coarse[keep], self.n)
            if norm_a <= 0 or norm_b <= 0:
                raise ValueError(_NO_SPREAD)
            w = (r @ merge[:, keep]) * np.sqrt(coarse[keep])
            out.append(float(1.0 - _nuclear_norm(w) ** 2 / (norm_a * norm_b)))
        return out


def distance_products(
    points: np.ndarray,
    label_sets: Sequence[np.ndarray],
    block_size: int = DEFAULT_BLOCK,
    workers: int = 1,
) -> DistanceProducts:
    """One pass over the distance matrix of ``points``: A Y for every label set at once.

    Tiles (I, J) with J >= I of A are computed on the fly from the Gram identity on centred
    float64 points and used twice (A_IJ and A_JI = A_IJ^T). The points are taken in the
    order of their joint group (the tuple of their labels in every set), so the columns of a
    tile fall into one or a few runs of one group, and A_IJ Y_J is a row sum per run (a
    matrix-vector product) instead of a product with every label column: the pass costs
    n^2/2 distances (a small matmul and a square root each) plus about n^2 additions, with
    O(n G + block^2) memory per worker thread (G joint groups; numpy releases the GIL).
    The products of each label set are sums of group columns.
    """
    pts = _points(points)
    n = pts.shape[0]
    if block_size < 1 or workers < 1:
        raise ValueError(f"block_size and workers must be >= 1, got {block_size}, {workers}")
    sets = [_labels(lab, n) for lab in label_sets]
    if sets:
        joint, group = np.unique(np.stack(sets, axis=1), axis=0, return_inverse=True)
        group = group.reshape(-1)
    else:
        joint, group = np.zeros((1, 0), dtype=np.int64), np.zeros(n, dtype=np.int64)
    n_groups = joint.shape[0]
    # Identical points of one group are one row and column of weight w (their count): their
    # distances are exact zeros, the others' sums the same.
    keys, first, inverse, weight = np.unique(
        np.column_stack([group.astype(np.float64), pts]),
        axis=0, return_index=True, return_inverse=True, return_counts=True,
    )  # fmt: skip
    inverse = inverse.reshape(-1)
    key_group = keys[:, 0].astype(np.int64)  # sorted: the keys' runs of one group
    m = keys.shape[0]

    # Centring makes |x|^2 small where points are close, so the Gram identity loses little.
    pts = pts - pts.mean(axis=0)
    sq = np.einsum("ij,ij->i", pts, pts)
    # d2 = [x, |x|^2, 1] . [-2y, 1, |y|^2]: one matmul per tile, no elementwise adds.
    left = np.hstack([pts, sq[:, None], np.ones((n, 1))])[first]
    right = np.hstack([-2.0 * pts, np.ones((n, 1)), sq[:, None]])[first]
    weight = weight.astype(np.float64)
    runs = [_block_runs(key_group[b0 : b0 + block_size]) for b0 in range(0, m, block_size)]
    tiles = [(i0, j0) for i0 in range(0, m, block_size) for j0 in range(i0, m, block_size)]
    # BLAS threads only fight over these small products (and stall badly on a busy machine):
    # one thread each, parallelism (if any) over tiles.
    with threadpool_limits(limits=1, user_api="blas"):
        if workers <= 1 or len(tiles) < 2:
            out = _accumulate_tiles(tiles, left, right, weight, runs, block_size, n_groups)
        else:
            chunks = [tiles[w::workers] for w in range(workers)]
            with ThreadPoolExecutor(max_workers=workers) as pool:
                parts = list(
                    pool.map(
                        lambda c: _accumulate_tiles(
                            c, left, right, weight, runs, block_size, n_groups
                        ),
                        chunks,
                    )
                )
            out = np.sum(parts, axis=0)
    by_group = out.T[inverse]  # back to every point, in the points' order

    # sum_ij |x_i - x_j|^2 = 2 n sum_i |x_i|^2 - 2 |sum_i x_i|^2: exact, no pass needed.
    total = pts.sum(axis=0)
    frob_sq = float(2.0 * n * sq.sum() - 2.0 * total @ total)
    products, counts = [], []
    for s, lab in enumerate(sets):
        width = int(lab.max()) + 1
        to_label = np.zeros((n_groups, width))
        to_label[np.arange(n_groups), joint[:, s]] = 1.0
        products.append(by_group @ to_label)
        counts.append(np.bincount(lab, minlength=width).astype(np.float64))
    return DistanceProducts(
        n=n,
        frob_sq=frob_sq,
        row_sums=by_group.sum(axis=1),
        products=tuple(products),
        counts=tuple(counts),
    )


#: A block's runs of one group: (group, first row, one past the last row), rows relative to
#: the block's start.
_Runs = list[tuple[int, int, int]]


def _block_runs(groups: np.ndarray) -> _Runs:
    cuts = np.flatnonzero(np.diff(groups)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [groups.size]])
    return [(int(groups[a]), int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def _accumulate_tiles(
    tiles: Sequence[tuple[int, int]],
    left: np.ndarray,
    right: np.ndarray,
    weight: np.ndarray,
    runs: Sequence[_Runs],
    block_size: int,
    n_groups: int,
) -> np.ndarray:
    """Sum of A_IJ W Y_J (and A_IJ^T W Y_I) over the given upper-triangle tiles of A, with
    W the points' weights and Y the indicator of the (sorted) joint groups: weighted row
    sums of the tile over each run of J's columns, column sums over each run of I's rows
    (matrix-vector products). Returns (groups x points)."""
    n = left.shape[0]
    out = np.zeros((n_groups, n))
    starts = range(0, n, block_size)
    lefts = [left[b0 : b0 + block_size] for b0 in starts]
    rights = [right[b0 : b0 + block_size].T for b0 in starts]
    # (group, rows of the block, their weights) per run
    block_runs = [
        [(g, slice(a, b), weight[b0 + a : b0 + b]) for g, a, b in r]
        for b0, r in zip(starts, runs, strict=True)
    ]
    buffer = np.empty((block_size, block_size))
    # A negative rounding of a tiny d2 gives NaN in the square root: such a tile (rare, near
    # coincident points) is redone with the clipping that diagonal tiles always get.
    with np.errstate(invalid="ignore"):
        for i0, j0 in tiles:
            bi, bj = i0 // block_size, j0 // block_size
            lb, rb = lefts[bi], rights[bj]
            full = lb.shape[0] == block_size and rb.shape[1] == block_size
            tile = np.matmul(lb, rb, out=buffer) if full else lb @ rb
            diagonal = i0 == j0
            if diagonal:
                np.maximum(tile, 0.0, out=tile)
            np.sqrt(tile, out=tile)
            if diagonal:
                np.fill_diagonal(tile, 0.0)  # exact zeros, not sqrt(rounding)
            sums = [(g, tile[:, cols] @ w) for g, cols, w in block_runs[bj]]
            if not diagonal and any(np.isnan(s).any() for _, s in sums):
                tile = lb @ rb
                np.maximum(tile, 0.0, out=tile)
                np.sqrt(tile, out=tile)
                sums = [(g, tile[:, cols] @ w) for g, cols, w in block_runs[bj]]
            i1 = i0 + tile.shape[0]
            for g, s in sums:
                out[g, i0:i1] += s
            if not diagonal:  # A_JI Y_I: column sums over the runs of I
                j1 = j0 + tile.shape[1]
                for g, rows, w in block_runs[bi]:
                    out[g, j0:j1] += w @ tile[rows]
    return out


def distance_label_disparity(
    points: np.ndarray, labels: np.ndarray, block_size: int = DEFAULT_BLOCK, workers: int = 1
) -> float:
    """Disparity between the distance matrix of ``points`` and the labels' inequality matrix."""
    return distance_products(points, [labels], block_size, workers).disparity(0)


def label_label_disparity(a: np.ndarray, b: np.ndarray) -> float:
    """Disparity between two inequality matrices: both are low rank, so k_a x k_b algebra."""
    la = _labels(a)
    lb = _labels(b, la.shape[0])
    n = la.shape[0]
    ka, kb = int(la.max()) + 1, int(lb.max()) + 1
    table = np.bincount(la * kb + lb, minlength=ka * kb).reshape(ka, kb).astype(np.float64)
    ca, cb = table.sum(axis=1), table.sum(axis=0)
    norm_a, norm_b = _label_frob_sq(ca, n), _label_frob_sq(cb, n)
    if norm_a <= 0 or norm_b <= 0:
        raise ValueError(_NO_SPREAD)
    # A_c^T B_c = Y (N - c_a c_b^T / n) Z^T; Y, Z have orthogonal columns of norms sqrt(c).
    core = (table - np.outer(ca, cb) / n) * np.sqrt(ca)[:, None] * np.sqrt(cb)[None, :]
    nuclear = _nuclear_norm(core)
    return float(1.0 - nuclear**2 / (norm_a * norm_b))


def disparity(
    a: np.ndarray,
    b: np.ndarray,
    *,
    a_labels: bool = False,
    b_labels: bool = False,
    block_size: int = DEFAULT_BLOCK,
) -> float:
    """Disparity between the pairwise-distance matrices of two samples of the same n items.

    ``a`` and ``b`` are points (n, d) or, with ``a_labels`` / ``b_labels``, labels (n,).
    Any side that is labels takes the exact low-rank path; points vs points is dense and
    limited to n <= DENSE_LIMIT.
    """
    if a_labels and b_labels:
        return label_label_disparity(a, b)
    if a_labels or b_labels:
        pts, lab = (b, a) if a_labels else (a, b)
        return distance_label_disparity(pts, lab, block_size)
    pa, pb = _points(a), _points(b)
    if pa.shape[0] != pb.shape[0]:
        raise ValueError(f"{pa.shape[0]} and {pb.shape[0]} samples: need the same items")
    if pa.shape[0] > DENSE_LIMIT:
        raise ValueError(
            f"points vs points needs the dense O(n^3) path, limited to n <= {DENSE_LIMIT}"
        )
    return procrustes_disparity(_cdist(pa, pa), _cdist(pb, pb))


# ------------------------------------------------------------------------------------ helpers


def _cdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # imported on use: scipy.spatial costs ~0.4 s, and the CLI's parser imports this module
    from scipy.spatial.distance import cdist

    return cdist(a, b)


def _points(points: np.ndarray) -> np.ndarray:
    arr = np.asarray(points)
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"points must be numeric, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim < 2 or arr.shape[0] == 0:
        raise ValueError(f"points must be a non-empty (n, d) array, got shape {arr.shape}")
    pts = np.ascontiguousarray(arr.reshape(arr.shape[0], -1), dtype=np.float64)
    if not np.isfinite(pts).all():
        raise ValueError("points contain NaN or infinite values")
    return pts


def _labels(labels: np.ndarray, n: int | None = None) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.ndim != 1 or lab.shape[0] == 0:
        raise ValueError(f"labels must be a non-empty 1-D array, got shape {lab.shape}")
    if n is not None and lab.shape[0] != n:
        raise ValueError(f"{lab.shape[0]} labels for {n} samples")
    if lab.dtype.kind not in "iub":
        raise ValueError(f"labels must be integers, got dtype {lab.dtype}")
    lab = lab.astype(np.int64)
    if lab.min() < 0:
        raise ValueError("labels must be >= 0")
    return lab


def _label_frob_sq(counts: np.ndarray, n: int) -> float:
    """||B_c||_F^2 for an inequality matrix with group sizes ``counts``: sum c^2 - sum c^3 / n."""
    c = np.asarray(counts, dtype=np.float64)
    return float(np.sum(c**2) - np.sum(c**3) / n)


def _nuclear_norm(matrix: np.ndarray) -> float:
    # An SVD of the thin matrix itself, not of its Gram matrix: squaring would cost half the
    # digits of the small singular values.
    return float(np.linalg.svd(matrix, compute_uv=False).sum())
