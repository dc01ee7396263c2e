"""Action-free criteria for the number of clusters k = |Z| of ILPO-MP's mode prior (issue 15).

Every criterion is a pure function of the disparity curve of the Ward cuts (Sec. 6.3, Fig. 7)
or of the transitions and their nested Ward cuts, and returns a :class:`KChoice`: the chosen
k, the runner-up, a confidence margin and the warnings (flat curve, ambiguous choice, choice
at the end of the sweep). None reads the expert's actions or touches the environment, so
``ilpo run --latents auto`` may use any of them; the empirical mode that scores k by short
ILPO-MP runs is in ``ilpo.diagnostics.kempirical`` (it interacts with the environment).

- ``argmin``: the paper's rule, argmin of transitions-vs-clusters.
- ``first_local_min``: the first k whose disparity is below both neighbours.
- ``knee``: kneedle (Satopaa et al. 2011) on the running minimum of the disparity, the k after
  which more clusters buy little.
- ``stability``: mean adjusted Rand index of the Ward cuts of pairs of random 80% subsamples
  of a bounded subset, on the points they share (Ben-Hur et al. 2002; Lange et al. 2004).
- ``calinski_harabasz``: between- over within-cluster dispersion (Calinski & Harabasz 1974).
- ``silhouette``: mean silhouette on a bounded subset (Rousseeuw 1987).
- ``gap``: the gap statistic against uniform reference data in the principal-axes box
  (Tibshirani, Walther & Hastie 2001), Ward on a bounded subset.

Why these, and how they fared against the measured return (``experiments/k_selection.py``):
docs/analysis.md, "Choosing k".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from ilpo.priors import Dendrogram, as_points

KCriterion = Literal[
    "argmin", "first_local_min", "knee", "stability", "calinski_harabasz", "silhouette", "gap"
]
#: Every action-free criterion, in the order reports list them.
CRITERIA: tuple[KCriterion, ...] = (
    "argmin",
    "first_local_min",
    "knee",
    "stability",
    "calinski_harabasz",
    "silhouette",
    "gap",
)
#: The criterion of ``ilpo run --latents auto`` and the default of ``AnalysisConfig.criterion``:
#: the least mean normalised regret against the measured return-vs-k (experiments/k_selection.py
#: writes the evidence into docs/analysis.md; rerun it when the k-grid experiment grows).
DEFAULT_CRITERION: KCriterion = "calinski_harabasz"
#: A choice is ambiguous when the runner-up's score is within this fraction of the score range.
AMBIGUITY_MARGIN = 0.05
#: Subset sizes of the criteria that cost more than linear time (seconds at 50,000 transitions).
STABILITY_SAMPLES = 2000
STABILITY_PAIRS = 10
SILHOUETTE_SAMPLES = 2000
GAP_SAMPLES = 1000
GAP_REFERENCES = 10

DESCRIPTIONS: dict[str, str] = {
    "argmin": "argmin of transitions_vs_clusters",
    "first_local_min": "first local minimum of transitions_vs_clusters",
    "knee": "knee (kneedle) of the running minimum of transitions_vs_clusters",
    "stability": "most stable Ward cut under 80% subsampling (mean adjusted Rand index)",
    "calinski_harabasz": "largest Calinski-Harabasz index of the Ward cuts",
    "silhouette": "largest mean silhouette of the Ward cuts (subset)",
    "gap": "gap statistic of the Ward cuts (Tibshirani et al. 2001, subset)",
    "empirical": "best mean remapping return of a short ILPO-MP sweep (uses the environment)",
}


class KChoice(BaseModel):
    """One criterion's choice of k and its evidence (``analysis.json`` selection.criteria)."""

    model_config = ConfigDict(frozen=True)

    criterion: str
    description: str
    k: int
    runner_up: int | None
    """The best-scoring other k (with ``chosen_index``: possibly a better-scoring one)."""
    ks: list[int]
    scores: list[float]
    """The criterion's score per k (``better`` says which direction wins)."""
    better: Literal["lower", "higher"]
    margin: float
    """|score(k) - score(runner_up)| over the range of the scores: 0 a tie, 1 far apart."""
    flat: bool
    """The scores vary less than the criterion's tolerance: no k stands out."""
    ambiguous: bool
    """Flat, or the runner-up within ``AMBIGUITY_MARGIN`` of the chosen k."""
    warnings: list[str] = []


# ------------------------------------------------------------------------------- generic


def _local_optima(scores: np.ndarray, sign: float) -> list[int]:
    """Indices that are at least as good as both neighbours (plateaus: their first index)."""
    s = sign * scores  # lower is better from here on
    out = []
    for i in range(len(s)):
        left = s[i - 1] if i > 0 else np.inf
        right = s[i + 1] if i + 1 < len(s) else np.inf
        if s[i] < left and s[i] <= right:
            out.append(i)
    return out


def choice_from_scores(
    criterion: str,
    ks: Sequence[int],
    scores: Sequence[float] | np.ndarray,
    better: Literal["lower", "higher"],
    flat_tol: float,
    *,
    chosen_index: int | None = None,
    warnings: Sequence[str] = (),
) -> KChoice:
    """The best k of ``scores`` (ties: the smaller k) or ``chosen_index``, with its evidence.

    ``flat_tol``: the scores count as flat when their range is below it (the criterion's own
    scale). The runner-up is the best-scoring other k.
    """
    if not ks or len(ks) != len(scores):
        raise ValueError("need one score per k")
    s = np.asarray(scores, dtype=np.float64)
    if not np.isfinite(s).all():
        raise ValueError(f"{criterion}: scores must be finite")
    sign = 1.0 if better == "lower" else -1.0
    best = int(np.argmin(sign * s)) if chosen_index is None else int(chosen_index)
    # The runner-up is the best other k, neighbours included: a plateau (k=2, 3, 4 alike)
    # is exactly the ambiguity to report.
    others = [i for i in range(len(s)) if i != best]
    runner = min(others, key=lambda i: (sign * s[i], i)) if others else None
    spread = float(s.max() - s.min())
    margin = 0.0 if runner is None or spread <= 0 else float(abs(s[best] - s[runner]) / spread)
    flat = spread < flat_tol
    ambiguous = flat or (runner is not None and margin < AMBIGUITY_MARGIN)
    notes = list(warnings)
    span = f"k={ks[0]}..{ks[-1]}"
    if flat:
        notes.append(
            f"flat: the {criterion} scores vary by {spread:.3g} (< {flat_tol:g}) over {span}: "
            "no k stands out"
        )
    elif ambiguous and runner is not None:
        notes.append(
            f"ambiguous: k={ks[runner]} scores within {margin:.0%} of the score range of the "
            f"chosen k={ks[best]}"
        )
    if not flat and best == len(ks) - 1 and len(ks) > 2:
        notes.append(f"at the end of the sweep: k above {ks[-1]} may score better")
    return KChoice(
        criterion=criterion,
        description=DESCRIPTIONS.get(criterion, criterion),
        k=int(ks[best]),
        runner_up=None if runner is None else int(ks[runner]),
        ks=[int(k) for k in ks],
        scores=[float(v) for v in s],
        better=better,
        margin=margin,
        flat=flat,
        ambiguous=ambiguous,
        warnings=notes,
    )


# ---------------------------------------------------------------------- curve criteria

#: Disparities (0..1) that vary less than this over the sweep are flat.
DISPARITY_FLAT = 0.02


def argmin_k(ks: Sequence[int], transitions_vs_clusters: Sequence[float]) -> KChoice:
    """The paper's rule (Sec. 6.3): the k of the lowest transitions-vs-clusters disparity."""
    return choice_from_scores("argmin", ks, transitions_vs_clusters, "lower", DISPARITY_FLAT)


def first_local_min_k(ks: Sequence[int], transitions_vs_clusters: Sequence[float]) -> KChoice:
    """The first k whose disparity is below the previous one and not above the next one
    (k_min counts when the curve rises from it); the argmin for a curve falling to k_max.

    It prefers the coarsest partition that is locally optimal: fewer latents to remap."""
    d = np.asarray(transitions_vs_clusters, dtype=np.float64)
    minima = _local_optima(d, 1.0)
    index = minima[0] if minima else int(np.argmin(d))
    return choice_from_scores("first_local_min", ks, d, "lower", DISPARITY_FLAT, chosen_index=index)


def knee_k(ks: Sequence[int], transitions_vs_clusters: Sequence[float]) -> KChoice:
    """Kneedle on the running minimum m(k) = min_{j <= k} disparity(j) (best disparity with at
    most k clusters, non-increasing): both axes scaled to [0, 1], the knee is the k farthest
    above the chord from (k_min, 0) to (k_max, 1) of the normalised gain. Scores: that distance.

    When the running minimum gains less than the flat tolerance, k_min is returned, with the
    disparity itself as its scores."""
    d = np.asarray(transitions_vs_clusters, dtype=np.float64)
    x = np.asarray(ks, dtype=np.float64)
    running = np.minimum.accumulate(d)
    gain = running[0] - running[-1]
    xn = (x - x[0]) / max(x[-1] - x[0], 1.0)
    if gain < DISPARITY_FLAT:
        # Nothing to gain past k_min: k_min, judged on the disparity itself (flat only if
        # the whole curve is; k_min may also simply be the clear minimum, CartPole's k = 2).
        return choice_from_scores(
            "knee", ks, d, "lower", DISPARITY_FLAT, chosen_index=0,
            warnings=[f"more clusters never lower the disparity by {DISPARITY_FLAT:g} or more"],
        )  # fmt: skip
    diff = (running[0] - running) / gain - xn
    # The distance to the chord is what the knee maximises; its range is at most 1.
    return choice_from_scores("knee", ks, diff, "higher", DISPARITY_FLAT)


# ---------------------------------------------------------------------- point criteria


def _subset(n: int, size: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if size >= n else np.sort(rng.choice(n, size=size, replace=False))


def _nested_labels(points: np.ndarray, ks: Sequence[int]) -> dict[int, np.ndarray]:
    return Dendrogram(points).cuts(ks)


def stability_k(
    points: np.ndarray,
    ks: Sequence[int],
    *,
    samples: int = STABILITY_SAMPLES,
    pairs: int = STABILITY_PAIRS,
    fraction: float = 0.8,
    seed: int = 0,
) -> KChoice:
    """Cluster stability under resampling: for ``pairs`` pairs of random ``fraction``
    subsamples of a seeded subset of ``samples`` points, Ward on each, and per k the adjusted
    Rand index of the two cuts on the points both hold. Score: the mean ARI (1 = the same
    partition every time, ~0 = chance). Cost: 2 x pairs Ward trees of 0.8 x samples points.

    Known bias: small k are often trivially stable (any two halves split alike), so a high
    score at k_min alone is weak evidence; the margin and the runner-up say how distinct it is.
    """
    x = as_points(points, "transitions")
    rng = np.random.default_rng(seed)
    base = x[_subset(len(x), samples, rng)]
    m = len(base)
    if m < max(ks) + 2:
        raise ValueError(f"stability needs more than {max(ks) + 1} points, got {m}")
    size = max(int(fraction * m), max(ks) + 1)
    ari = np.zeros((pairs, len(ks)))
    for p in range(pairs):
        a = np.sort(rng.choice(m, size=size, replace=False))
        b = np.sort(rng.choice(m, size=size, replace=False))
        common = np.intersect1d(a, b)
        cuts_a, cuts_b = _nested_labels(base[a], ks), _nested_labels(base[b], ks)
        pos_a, pos_b = np.searchsorted(a, common), np.searchsorted(b, common)
        for j, k in enumerate(ks):
            ari[p, j] = adjusted_rand_index(cuts_a[k][pos_a], cuts_b[k][pos_b])
    return choice_from_scores("stability", ks, ari.mean(axis=0), "higher", 0.02)


def calinski_harabasz_k(points: np.ndarray, labels: dict[int, np.ndarray]) -> KChoice:
    """Calinski-Harabasz index tr(B)/(k-1) / (tr(W)/(n-k)) of each Ward cut, on all points
    (linear time). Flat when it varies by less than 5% of its largest value."""
    x = as_points(points, "transitions")
    ks = sorted(labels)
    ch = np.array(calinski_harabasz_scores(x, [labels[k] for k in ks]))
    return choice_from_scores("calinski_harabasz", ks, ch, "higher", 0.05 * float(np.abs(ch).max()))


def calinski_harabasz_scores(x: np.ndarray, partitions: Sequence[np.ndarray]) -> list[float]:
    """scikit-learn's ``calinski_harabasz_score(x, labels)`` for each partition (equal to
    rounding), from the statistics of the finest partition when the others are unions of
    its clusters (Ward cuts are): count, mean and within sum of squares of each fine cluster,
    combined as ``W_K = sum_j W_j + n_j |m_j - m_K|^2`` (no pass over the points per cut)."""
    n = x.shape[0]
    codes = [_codes(lab) for lab in partitions]
    fine, g = max(codes, key=lambda c: c[1])
    sizes = np.bincount(fine, minlength=g).astype(np.float64)
    onehot = np.zeros((n, g))
    onehot[np.arange(n), fine] = 1.0
    means = (onehot.T @ x) / sizes[:, None]
    resid = x - means[fine]
    within = np.bincount(fine, weights=np.einsum("ij,ij->i", resid, resid), minlength=g)
    mean = x.mean(axis=0)
    scores = []
    for coarse, k in codes:
        pairs = np.flatnonzero(np.bincount(fine * k + coarse, minlength=g * k))
        if pairs.size != g:  # not a union of fine clusters: the direct computation
            scores.append(_calinski_harabasz_direct(x, coarse))
            continue
        of_fine = np.empty(g, dtype=np.int64)
        of_fine[pairs // k] = pairs % k
        merge = np.zeros((g, k))
        merge[np.arange(g), of_fine] = 1.0
        n_k = sizes @ merge
        mean_k = (merge.T @ (means * sizes[:, None])) / n_k[:, None]
        spread = means - mean_k[of_fine]
        intra = float(np.sum(within + sizes * np.einsum("ij,ij->i", spread, spread)))
        dev = mean_k - mean
        extra = float(np.sum(n_k * np.einsum("ij,ij->i", dev, dev)))
        scores.append(_ch_ratio(extra, intra, n, k))
    return scores


def _calinski_harabasz_direct(x: np.ndarray, labels: np.ndarray) -> float:
    k = int(labels.max()) + 1
    mean = x.mean(axis=0)
    extra = intra = 0.0
    for c in range(k):
        members = x[labels == c]
        mean_c = members.mean(axis=0)
        extra += members.shape[0] * float(np.sum((mean_c - mean) ** 2))
        intra += float(np.sum((members - mean_c) ** 2))
    return _ch_ratio(extra, intra, x.shape[0], k)


def _ch_ratio(extra: float, intra: float, n: int, k: int) -> float:
    if not 1 < k < n:
        raise ValueError(
            f"Number of labels is {k}. Valid values are 2 to n_samples - 1 (inclusive)"
        )
    return float(1.0 if intra == 0.0 else extra * (n - k) / (intra * (k - 1.0)))


def silhouette_k(
    points: np.ndarray,
    labels: dict[int, np.ndarray],
    *,
    samples: int = SILHOUETTE_SAMPLES,
    seed: int = 0,
) -> KChoice:
    """Mean silhouette (b - a) / max(a, b) of each Ward cut of all points, evaluated on a
    seeded subset of ``samples`` points (one distance matrix for every k)."""
    x = as_points(points, "transitions")
    ks = sorted(labels)
    idx = _subset(len(x), samples, np.random.default_rng(seed))
    sub = x[idx]
    sq = (sub**2).sum(axis=1)
    dist = np.sqrt(np.clip(sq[:, None] + sq[None, :] - 2 * sub @ sub.T, 0.0, None))
    np.fill_diagonal(dist, 0.0)
    # Sums of distances to the clusters of the finest cut, once: a coarser cut's are sums of
    # its columns (Ward cuts are nested).
    codes = {k: _codes(labels[k][idx]) for k in ks}
    fine, g = max(codes.values(), key=lambda c: c[1])
    to_fine = _onehot(fine, g)
    per_fine = dist @ to_fine
    scores = []
    for k in ks:
        lab, width = codes[k]
        if width < 2:  # the subset missed all but one cluster
            scores.append(-1.0)
            continue
        pairs = np.flatnonzero(np.bincount(fine * width + lab, minlength=g * width))
        if pairs.size == g:
            merge = np.zeros((g, width))
            merge[pairs // width, pairs % width] = 1.0
            sums = per_fine @ merge
        else:
            sums = dist @ _onehot(lab, width)
        scores.append(float(silhouette_samples(dist, lab, sums).mean()))
    return choice_from_scores("silhouette", ks, scores, "higher", 0.02)


def silhouette_samples(
    dist: np.ndarray, labels: np.ndarray, sums: np.ndarray | None = None
) -> np.ndarray:
    """scikit-learn's ``silhouette_samples(dist, labels, metric="precomputed")`` (equal to
    rounding: the sums of distances per cluster are a matrix product here, or ``sums``:
    ``dist @ one-hot(labels)`` already computed)."""
    lab = _codes(labels)[0]
    m = lab.size
    freqs = np.bincount(lab)
    if not 1 < freqs.size < m:
        raise ValueError(
            f"Number of labels is {freqs.size}. Valid values are 2 to n_samples - 1 (inclusive)"
        )
    per_cluster = dist @ _onehot(lab, freqs.size) if sums is None else np.array(sums)
    rows = np.arange(m)
    intra = per_cluster[rows, lab].copy()
    per_cluster[rows, lab] = np.inf
    per_cluster /= freqs
    inter = per_cluster.min(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        intra /= (freqs - 1)[lab]  # a cluster of one: 0 / 0, a silhouette of 0 below
        sil = inter - intra
        sil /= np.maximum(intra, inter)
    return np.nan_to_num(sil)


def _onehot(codes: np.ndarray, width: int) -> np.ndarray:
    out = np.zeros((codes.size, width))
    out[np.arange(codes.size), codes] = 1.0
    return out


def _codes(labels: np.ndarray) -> tuple[np.ndarray, int]:
    """Labels renumbered 0..m-1 in sorted order (``np.unique``'s inverse) and m; by counting
    for small non-negative integer labels (the cuts), by sorting otherwise."""
    lab = np.asarray(labels).reshape(-1)
    if lab.dtype.kind in "iub" and lab.size and lab.min() >= 0 and lab.max() < 4 * lab.size + 64:
        present = np.bincount(lab) > 0
        rank = np.cumsum(present) - 1
        return rank[lab], int(present.sum())
    uniq, inverse = np.unique(lab, return_inverse=True)
    return inverse.reshape(-1), int(uniq.size)


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """scikit-learn's ``adjusted_rand_score(a, b)``, the same integer arithmetic (so the same
    float): pair counts from the contingency table."""
    ia, _ = _codes(a)
    ib, width = _codes(b)
    table = np.bincount(ia * width + ib).astype(np.int64)
    n = int(ia.size)
    sum_squares = int((table**2).sum())
    rows = np.bincount(ia).astype(np.int64)
    cols = np.bincount(ib).astype(np.int64)
    fp = int((cols**2).sum()) - sum_squares
    fn = int((rows**2).sum()) - sum_squares
    tp = sum_squares - n
    tn = n * n - fp - fn - sum_squares
    if fn == 0 and fp == 0:
        return 1.0
    return 2.0 * (tp * tn - fn * fp) / ((tp + fn) * (fn + tn) + (tp + fp) * (fp + tn))


def within_ss(tree: Dendrogram, k: int) -> float:
    """Pooled within-cluster sum of squares of the Ward cut at k, from the merge heights:
    Ward's height h of a merge is sqrt(2 x its increase of the within sum of squares)."""
    heights = tree.linkage[:, 2]
    return float((heights[: tree.n - k] ** 2).sum() / 2.0)


def gap_k(
    points: np.ndarray,
    ks: Sequence[int],
    *,
    samples: int = GAP_SAMPLES,
    references: int = GAP_REFERENCES,
    seed: int = 0,
) -> KChoice:
    """Gap statistic: gap(k) = E*[log W*_k] - log W_k, W the Ward cut's within sum of squares,
    E* over ``references`` uniform samples in the box of the subset's principal axes. The
    chosen k is the smallest with gap(k) >= gap(k+1) - s(k+1) (s: the reference spread times
    sqrt(1 + 1/B)). When k = 1 already passes the rule, the data show no cluster structure:
    the choice is k_min, flagged flat."""
    x = as_points(points, "transitions")
    rng = np.random.default_rng(seed)
    sub = x[_subset(len(x), samples, rng)]
    k_all = list(range(1, max(ks) + 2))
    if len(sub) < max(k_all) + 1:
        raise ValueError(f"the gap statistic needs more than {max(k_all)} points")
    centred = sub - sub.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt.T
    lo, hi = proj.min(axis=0), proj.max(axis=0)

    def log_w(data: np.ndarray) -> np.ndarray:
        tree = Dendrogram(data)
        return np.log(np.array([max(within_ss(tree, k), 1e-300) for k in k_all]))

    data_w = log_w(sub)
    refs = np.array([log_w(rng.uniform(lo, hi, size=proj.shape) @ vt) for _ in range(references)])
    gap = refs.mean(axis=0) - data_w
    spread = refs.std(axis=0) * np.sqrt(1.0 + 1.0 / references)
    passes = [i for i in range(len(k_all) - 1) if gap[i] >= gap[i + 1] - spread[i + 1]]
    sel = {k: i for i, k in enumerate(k_all)}
    scores = [float(gap[sel[k]]) for k in ks]
    warnings: list[str] = []
    if passes and k_all[passes[0]] == 1:
        warnings.append(
            "no cluster structure: already k=1 passes the gap rule (uniform data look alike)"
        )
        choice = choice_from_scores("gap", ks, scores, "higher", 0.02, chosen_index=0)
        return choice.model_copy(update={"flat": True, "ambiguous": True,
                                         "warnings": warnings + choice.warnings})  # fmt: skip
    valid = [k_all[i] for i in passes if k_all[i] >= ks[0] and k_all[i] in ks]
    chosen = valid[0] if valid else ks[-1]
    choice = choice_from_scores(
        "gap", ks, scores, "higher", 0.02, chosen_index=list(ks).index(chosen), warnings=warnings
    )
    # The gap keeps creeping up past the true k, so "how far is the best other k" says little:
    # the confidence is the jump of the gap at k over every coarser cut (k-1 down to 1), and
    # the runner-up the next k that passes the rule.
    i = sel[chosen]
    jump = float(gap[i] - gap[:i].max()) if i > 0 else 0.0
    span = float(max(gap.max() - gap.min(), 1e-12))
    margin = float(np.clip(jump / span, 0.0, 1.0))
    runner = valid[1] if len(valid) > 1 else choice.runner_up
    ambiguous = choice.flat or margin < AMBIGUITY_MARGIN
    notes = [w for w in choice.warnings if not w.startswith("ambiguous")]
    if ambiguous and not choice.flat:
        notes.append(f"ambiguous: the gap rises by only {margin:.0%} of its range at k={chosen}")
    return choice.model_copy(
        update={"margin": margin, "runner_up": runner, "ambiguous": ambiguous, "warnings": notes}
    )


# ------------------------------------------------------------------------------ all of them


def curve_choice(
    criterion: KCriterion, ks: Sequence[int], transitions_vs_clusters: Sequence[float]
) -> KChoice | None:
    """The choice of a curve criterion, None for the criteria that need the points."""
    fn = {"argmin": argmin_k, "first_local_min": first_local_min_k, "knee": knee_k}.get(criterion)
    return None if fn is None else fn(ks, transitions_vs_clusters)


def point_choice(
    criterion: KCriterion,
    points: np.ndarray,
    ks: Sequence[int],
    labels: dict[int, np.ndarray],
    seed: int = 0,
) -> KChoice:
    """The choice of a criterion that needs the transitions (and their Ward cuts ``labels``)."""
    if criterion == "stability":
        return stability_k(points, ks, seed=seed)
    if criterion == "calinski_harabasz":
        return calinski_harabasz_k(points, labels)
    if criterion == "silhouette":
        return silhouette_k(points, labels, seed=seed)
    if criterion == "gap":
        return gap_k(points, ks, seed=seed)
    raise ValueError(f"{criterion} is a curve criterion")


def all_choices(
    points: np.ndarray,
    ks: Sequence[int],
    transitions_vs_clusters: Sequence[float],
    labels: dict[int, np.ndarray],
    criteria: Sequence[KCriterion] = CRITERIA,
    seed: int = 0,
) -> dict[str, KChoice]:
    """Every criterion's choice on the same transitions and Ward cuts."""
    out: dict[str, KChoice] = {}
    for name in criteria:
        choice = curve_choice(name, ks, transitions_vs_clusters)
        out[name] = choice or point_choice(name, points, ks, labels, seed)
    return out
