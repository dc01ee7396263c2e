"""Statistics of seed-level results: robust aggregates, their intervals, and comparisons.

One module for the sweeps (``ilpo.sweeps.aggregation``) and the claims' checks
(``ilpo.paper.checks``), on numpy and scipy. The definitions follow Agarwal et al., "Deep RL at
the edge of the statistical precipice" (NeurIPS 2021) and its library rliable, written here:

- the *interquartile mean* (IQM) is the mean of the middle 50 % of the values: the
  ``floor(n / 4)`` lowest and highest are dropped (``scipy.stats.trim_mean(x, 0.25)``);
- a *stratified bootstrap* resamples, with replacement, the seeds of every stratum (a group)
  on their own, so that each replicate keeps every group's number of seeds; the interval is
  the replicates' percentile interval. It is seeded: the same values give the same interval;
- the *probability of improvement* P(X > Y) is the chance that a seed of X beats a seed of Y,
  ties counting one half (the Mann-Whitney U statistic over n * m).

For a pair of groups, the difference of means also gets Welch's t-test (no equal-variance
assumption), and an equivalence test (TOST: two one-sided Welch tests against a margin) says
whether they are on par, which overlapping intervals never show. ``holm`` adjusts a family of
p-values; ``detectable_difference`` is the smallest true difference a test at ``ALPHA`` finds
with probability ``POWER`` with these seeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict

STATS_VERSION = 1
"""Bumped when a definition below changes (what a stored sweep.json's numbers mean)."""
CONFIDENCE = 0.95
ALPHA = 0.05
POWER = 0.8
BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0
"""Every interval is seeded: a sweep.json and a report read the same numbers each time."""

Values = Sequence[float] | Sequence[float | None] | np.ndarray
"""Seed-level values: a list (None and non-finite values are dropped) or an array."""
Statistic = Callable[[Sequence[np.ndarray]], np.ndarray]
"""Replicates of every stratum (each ``(reps, n_i)``) -> the statistic per replicate."""


class Estimate(BaseModel):
    """A point estimate and its 95 % stratified bootstrap interval (None below two seeds)."""

    model_config = ConfigDict(frozen=True)

    value: float
    ci95: tuple[float, float] | None = None


class SeedStats(BaseModel):
    """The seed-level values of one group and their mean, median and IQM with intervals."""

    model_config = ConfigDict(frozen=True)

    n: int
    values: list[float]
    """One value per finished seed, in seed order (the strip plot and the profile read them)."""
    mean: Estimate
    median: Estimate
    iqm: Estimate


class Welch(BaseModel):
    """Welch's t-test of the difference of two means (two-sided)."""

    model_config = ConfigDict(frozen=True)

    t: float
    df: float
    p: float


class Comparison(BaseModel):
    """Group ``a`` against group ``b`` on their seed-level final returns."""

    model_config = ConfigDict(frozen=True)

    a: str
    b: str
    n_a: int
    n_b: int
    difference: Estimate
    """mean(a) - mean(b), with the stratified bootstrap interval of the difference."""
    welch: Welch | None = None
    """None unless both groups have two seeds or more."""
    improvement: Estimate
    """P(a > b): a random seed of a beats a random seed of b (ties count one half)."""


# ----------------------------------------------------------------------------- aggregates


def _clean(values: Values) -> np.ndarray:
    return np.array([float(v) for v in values if v is not None and math.isfinite(v)], dtype=float)


def iqm(values: Values) -> float:
    """The interquartile mean: the mean without the ``floor(n / 4)`` lowest and highest."""
    x = np.sort(np.asarray(values, dtype=float))
    if x.size == 0:
        raise ValueError("the IQM of no values")
    cut = x.size // 4
    return float(x[cut : x.size - cut].mean())


def _iqm_rows(x: np.ndarray) -> np.ndarray:
    s = np.sort(x, axis=-1)
    cut = s.shape[-1] // 4
    return s[..., cut : s.shape[-1] - cut].mean(axis=-1)


def _improvement_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    wins = (a[..., :, None] > b[..., None, :]).mean(axis=(-2, -1))
    ties = (a[..., :, None] == b[..., None, :]).mean(axis=(-2, -1))
    return wins + 0.5 * ties


def probability_of_improvement(a: Values, b: Values) -> float:
    """P(X > Y) + P(X = Y) / 2 over every pair of a seed of ``a`` and a seed of ``b``."""
    x, y = _clean(a), _clean(b)
    if x.size == 0 or y.size == 0:
        raise ValueError("the probability of improvement needs a value on both sides")
    return float(_improvement_rows(x, y))


def _resample(
    strata: Sequence[Sequence[float] | np.ndarray], reps: int, seed: int
) -> list[np.ndarray]:
    """``reps`` stratified bootstrap replicates: each stratum ``(reps, n_i)``, resampled with
    replacement on its own (its size kept)."""
    arrays = [np.asarray(stratum, dtype=float) for stratum in strata]
    if any(x.size == 0 for x in arrays):
        raise ValueError("a bootstrap stratum without values")
    return [
        x[i] for x, i in zip(arrays, _indices([x.size for x in arrays], reps, seed), strict=True)
    ]


def _indices(sizes: Sequence[int], reps: int, seed: int) -> list[np.ndarray]:
    """The replicates' draws: per stratum ``(reps, n_i)`` indices into its values."""
    rng = np.random.default_rng(seed)
    return [rng.integers(0, n, size=(reps, n)) for n in sizes]


def _counts(index: np.ndarray, n: int) -> np.ndarray:
    """How often each value is drawn in each replicate: ``(reps, n)``."""
    reps = index.shape[0]
    flat = (np.arange(reps)[:, None] * n + index).ravel()
    return np.bincount(flat, minlength=reps * n).reshape(reps, n).astype(float)


def _percentile(replicates: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    tail = (1 - confidence) / 2
    lo, hi = np.quantile(replicates, [tail, 1 - tail])
    return float(lo), float(hi)


def bootstrap_interval(
    strata: Sequence[Sequence[float] | np.ndarray],
    statistic: Statistic,
    *,
    reps: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float]:
    """The percentile interval of ``statistic`` over ``reps`` stratified bootstrap replicates:
    each stratum resampled with replacement on its own (its size kept)."""
    replicates = np.asarray(statistic(_resample(strata, reps, seed)), dtype=float)
    return _percentile(replicates, confidence)


def _sorted_rows_median(s: np.ndarray) -> np.ndarray:
    n = s.shape[-1]
    mid = n // 2
    return s[..., mid] if n % 2 else (s[..., mid - 1] + s[..., mid]) / 2


def seed_stats(values: Values, seed: int = BOOTSTRAP_SEED) -> SeedStats | None:
    """Mean, median and IQM of one group's seed-level values, each with its interval (read
    from the same replicates, sorted once)."""
    x = _clean(values)
    if x.size == 0:
        return None
    cut = x.size // 4

    def three(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.sort(rows, axis=-1)
        return s.mean(axis=-1), _sorted_rows_median(s), s[..., cut : x.size - cut].mean(axis=-1)

    values_ = [float(v[0]) for v in three(x[None, :])]
    if x.size < 2:
        mean, median, iqm_ = (Estimate(value=v) for v in values_)
    else:
        (sample,) = _resample([x], BOOTSTRAP_SAMPLES, seed)
        mean, median, iqm_ = (
            Estimate(value=v, ci95=_percentile(r))
            for v, r in zip(values_, three(sample), strict=True)
        )
    return SeedStats(
        n=int(x.size), values=[float(v) for v in x], mean=mean, median=median, iqm=iqm_
    )


# ----------------------------------------------------------------------------- tests


def _moments(x: np.ndarray) -> tuple[float, float, int]:
    # equal values have no spread (np.var leaves rounding residue of their sum)
    spread = x.size > 1 and float(np.ptp(x)) > 0
    return float(x.mean()), float(x.var(ddof=1)) if spread else 0.0, int(x.size)


def _tol(reference: float) -> float:
    """What counts as rounding when a mean is compared with a value: a mean of equal values
    at a threshold is not beyond it."""
    return 1e-9 * max(1.0, abs(reference))


def _welch_se_df(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    _, va, na = _moments(a)
    _, vb, nb = _moments(b)
    qa, qb = va / na, vb / nb
    se = math.sqrt(qa + qb)
    if se == 0:
        return 0.0, float(na + nb - 2)
    # Welch-Satterthwaite
    df = (qa + qb) ** 2 / (
        (qa**2 / (na - 1) if na > 1 else 0) + (qb**2 / (nb - 1) if nb > 1 else 0)
    )
    return se, float(df)


def welch(a: Values, b: Values) -> Welch | None:
    """Welch's two-sided t-test of mean(a) = mean(b); None below two seeds on either side.
    Two groups without spread differ for certain when their means differ (p = 0)."""
    from scipy.stats import t as student

    x, y = _clean(a), _clean(b)
    if x.size < 2 or y.size < 2:
        return None
    d = float(x.mean() - y.mean())
    se, df = _welch_se_df(x, y)
    if se == 0:
        return Welch(t=0.0 if d == 0 else math.copysign(math.inf, d), df=df, p=float(d == 0))
    stat = d / se
    return Welch(t=stat, df=df, p=float(2 * student.sf(abs(stat), df)))


def one_sample_p(values: Values, threshold: float, alternative: str) -> float | None:
    """One-sided t-test p of the mean against ``threshold``: 'less' tests mean < threshold,
    'greater' mean > threshold. None below two seeds; without spread, 0 or 1."""
    from scipy.stats import t as student

    x = _clean(values)
    if x.size < 2:
        return None
    mean, var, n = _moments(x)
    d = mean - threshold if alternative == "greater" else threshold - mean
    se = math.sqrt(var / n)
    if se == 0:
        return 0.0 if d > _tol(threshold) else 1.0
    return float(student.sf(d / se, n - 1))


class Equivalence(BaseModel):
    """TOST of |mean(a) - mean(b)| < margin: both one-sided Welch tests must reject."""

    model_config = ConfigDict(frozen=True)

    difference: float
    margin: float
    p: float
    """The larger of the two one-sided p-values."""
    ci90: tuple[float, float]
    """The difference's 90 % Welch interval: inside (-margin, margin) exactly when p < 0.05."""


def equivalence(a: Values, b: Values, margin: float) -> Equivalence | None:
    """Two one-sided Welch tests (Schuirmann's TOST) of -margin < mean(a) - mean(b) < margin;
    None below two seeds on either side."""
    from scipy.stats import t as student

    x, y = _clean(a), _clean(b)
    if x.size < 2 or y.size < 2 or not margin > 0:
        return None
    d = float(x.mean() - y.mean())
    se, df = _welch_se_df(x, y)
    if se == 0:
        p = 0.0 if abs(d) < margin else 1.0
        return Equivalence(difference=d, margin=margin, p=p, ci90=(d, d))
    p_low = float(student.sf((d + margin) / se, df))  # H0: d <= -margin
    p_high = float(student.cdf((d - margin) / se, df))  # H0: d >= margin
    half = float(student.ppf(1 - ALPHA, df)) * se
    return Equivalence(difference=d, margin=margin, p=max(p_low, p_high), ci90=(d - half, d + half))


def compare(
    a_name: str, a: Values, b_name: str, b: Values, seed: int = BOOTSTRAP_SEED
) -> Comparison | None:
    """Difference of means (bootstrap interval, Welch's test) and P(a > b) with its interval."""
    x, y = _clean(a), _clean(b)
    if x.size == 0 or y.size == 0:
        return None
    d = float(x.mean() - y.mean())
    p = float(_improvement_rows(x, y))
    difference, improvement = Estimate(value=d), Estimate(value=p)
    if x.size > 1 and y.size > 1:
        ia, ib = _indices([x.size, y.size], BOOTSTRAP_SAMPLES, seed)
        difference = Estimate(value=d, ci95=_percentile(x[ia].mean(axis=1) - y[ib].mean(axis=1)))
        # P(a > b) of each replicate from the draws' multiplicities: counts_a . W . counts_b,
        # W the wins (1) and ties (1/2) of every pair of values; the same as comparing the
        # resampled values pairwise, without a (reps, n, m) array
        wins = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
        ca, cb = _counts(ia, x.size), _counts(ib, y.size)
        share = ((ca @ wins) * cb).sum(axis=1) / (x.size * y.size)
        improvement = Estimate(value=p, ci95=_percentile(share))
    return Comparison(
        a=a_name,
        b=b_name,
        n_a=int(x.size),
        n_b=int(y.size),
        difference=difference,
        welch=welch(x, y),
        improvement=improvement,
    )


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (in the given order): the i-th smallest is
    multiplied by (m - i + 1), kept monotone and at most 1."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


def detectable_difference(
    sd_a: float, n_a: int, sd_b: float | None = None, n_b: int | None = None
) -> float | None:
    """The smallest true difference a two-sided test at ``ALPHA`` detects with probability
    ``POWER`` given these spreads and seeds: (t_{1-alpha/2} + t_{power}) * standard error.
    One group (``sd_b`` None): of its mean against a fixed value. None below two seeds."""
    from scipy.stats import t as student

    if n_a < 2 or (sd_b is not None and (n_b is None or n_b < 2)):
        return None
    if sd_b is None:
        se, df = sd_a / math.sqrt(n_a), float(n_a - 1)
    else:
        assert n_b is not None
        qa, qb = sd_a**2 / n_a, sd_b**2 / n_b
        se = math.sqrt(qa + qb)
        df = (qa + qb) ** 2 / (qa**2 / (n_a - 1) + qb**2 / (n_b - 1)) if se > 0 else n_a + n_b - 2
    return float((student.ppf(1 - ALPHA / 2, df) + student.ppf(POWER, df)) * se)
