"""ilpo.stats: the robust aggregates, the bootstrap, Welch's and the equivalence test, Holm,
against hand-computed and textbook values."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sp

from ilpo.stats import (
    bootstrap_interval,
    compare,
    detectable_difference,
    equivalence,
    holm,
    iqm,
    one_sample_p,
    probability_of_improvement,
    seed_stats,
    welch,
)


def test_iqm_of_known_arrays() -> None:
    assert iqm([1, 2, 3, 4]) == 2.5  # drops 1 and 4
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5  # drops 1, 2 and 7, 8: mean of 3..6
    assert iqm([0, 0, 0, 100]) == 0.0  # one collapsed outlier does not move it
    assert iqm([1, 2, 10]) == pytest.approx(13 / 3)  # fewer than 4: nothing to drop
    assert iqm([5.0]) == 5.0
    # 12 seeds: the 3 lowest and highest go, as rliable's trim_mean(x, 0.25)
    x = [-200, -200, -200, -199, -190, -185, -180, -170, -160, -150, -120, -100]
    assert iqm(x) == pytest.approx(np.mean([-199, -190, -185, -180, -170, -160]))
    assert iqm(x) == pytest.approx(sp.trim_mean(x, 0.25))
    with pytest.raises(ValueError):
        iqm([])


def test_welch_against_the_textbook_example() -> None:
    # Wikipedia, "Welch's t-test", example 1 (unequal variances): t = -2.46, nu = 25.0,
    # p = 0.021
    a1 = [27.5, 21.0, 19.0, 23.6, 17.0, 17.9, 16.9, 20.1, 21.9, 22.6, 23.1, 19.6, 19.0, 21.7, 21.4]
    a2 = [27.1, 22.0, 20.8, 23.4, 23.4, 23.5, 25.8, 22.0, 24.8, 20.2, 21.9, 22.1, 22.9, 20.5, 24.4]
    w = welch(a1, a2)
    assert w is not None
    assert round(w.t, 2) == -2.46 and round(w.df, 1) == 25.0 and round(w.p, 3) == 0.021
    ref = sp.ttest_ind(a1, a2, equal_var=False)
    assert w.t == pytest.approx(ref.statistic) and w.p == pytest.approx(ref.pvalue)
    # boundary cases: one seed cannot be tested; no spread decides by the means
    assert welch([1.0], [2.0, 3.0]) is None
    same = welch([-200.0, -200.0], [-200.0, -200.0])
    assert same is not None and same.p == 1.0
    apart = welch([-200.0, -200.0], [-150.0, -150.0])
    assert apart is not None and apart.p == 0.0 and apart.t == -math.inf


def test_one_sample_p_is_scipys_one_sided_test() -> None:
    x = [0.1, 0.3, 0.05, 0.2, 0.15]
    ref = sp.ttest_1samp(x, 0.2, alternative="less").pvalue
    assert one_sample_p(x, 0.2, "less") == pytest.approx(ref)
    ref = sp.ttest_1samp(x, 0.0, alternative="greater").pvalue
    assert one_sample_p(x, 0.0, "greater") == pytest.approx(ref)
    assert one_sample_p([0.0, 0.0, 0.0], 0.2, "less") == 0.0  # every seed at random
    assert one_sample_p([0.3, 0.3], 0.2, "less") == 1.0
    assert one_sample_p([0.1], 0.2, "less") is None


def test_the_bootstrap_is_reproducible_from_its_seed() -> None:
    x = [-200.0, -180.0, -150.0, -199.0, -120.0]

    def mean(s: list[np.ndarray]) -> np.ndarray:
        return s[0].mean(axis=-1)

    assert bootstrap_interval([x], mean, seed=3) == bootstrap_interval([x], mean, seed=3)
    assert bootstrap_interval([x], mean, seed=3) != bootstrap_interval([x], mean, seed=4)
    assert seed_stats(x) == seed_stats(x)
    # stratified: each group is resampled on its own, keeping its size
    sizes = []

    def record(s: list[np.ndarray]) -> np.ndarray:
        sizes.append([a.shape for a in s])
        return s[0].mean(axis=-1) - s[1].mean(axis=-1)

    bootstrap_interval([x, [1.0, 2.0]], record, reps=50)
    assert sizes == [[(50, 5), (50, 2)]]


def test_the_bootstrap_interval_covers_the_true_mean_at_about_its_nominal_rate() -> None:
    rng = np.random.default_rng(2021)
    draws, n, hits = 400, 30, 0

    def mean(s: list[np.ndarray]) -> np.ndarray:
        return s[0].mean(axis=-1)

    for i in range(draws):
        sample = rng.normal(3.0, 2.0, size=n)
        lo, hi = bootstrap_interval([sample], mean, reps=1000, seed=i)
        hits += lo <= 3.0 <= hi
    coverage = hits / draws
    # nominal 0.95; the percentile bootstrap runs a little short at n = 30 (about 0.935: it
    # is a z-interval with the ddof-0 spread), and 400 draws put about +-0.012 of sampling
    # noise on the rate (this seeded run: 0.92). A 90 % interval in its place covers 0.87.
    assert 0.90 <= coverage <= 0.98, coverage


def test_seed_stats_and_their_intervals() -> None:
    s = seed_stats([4.0, 1.0, None, 3.0, 2.0, float("nan")])
    assert s is not None
    assert s.n == 4 and s.values == [4.0, 1.0, 3.0, 2.0]  # seed order, missing ones dropped
    assert s.mean.value == 2.5 and s.median.value == 2.5 and s.iqm.value == 2.5
    for e in (s.mean, s.median, s.iqm):
        assert e.ci95 is not None and e.ci95[0] <= e.value <= e.ci95[1]
        assert e.ci95[0] >= 1.0 and e.ci95[1] <= 4.0
    one = seed_stats([7.0])
    assert one is not None and one.mean.value == 7.0 and one.mean.ci95 is None
    assert seed_stats([]) is None


def test_probability_of_improvement_counts_ties_half() -> None:
    # pairs (a, b): 1 loses twice, 2 ties twice, 3 wins twice: (2 + 2 / 2) / 6
    assert probability_of_improvement([1, 2, 3], [2, 2]) == 0.5
    assert probability_of_improvement([5, 6], [1, 2, 3]) == 1.0
    assert probability_of_improvement([1, 2, 3], [5, 6]) == 0.0
    c = compare("a", [5.0, 6.0, 7.0], "b", [1.0, 2.0, 3.0])
    assert c is not None
    assert c.difference.value == 4.0 and c.improvement.value == 1.0
    assert c.difference.ci95 is not None and c.difference.ci95[0] > 0
    assert c.improvement.ci95 == (1.0, 1.0)
    assert c.welch is not None and c.welch.p < 0.05


def test_equivalence_is_inconclusive_on_two_noisy_groups_with_overlapping_intervals() -> None:
    a = [-190.0, -150.0, -200.0, -120.0]
    b = [-170.0, -200.0, -130.0, -160.0]
    ta, tb = (
        sp.t.interval(0.95, 3, np.mean(a), sp.sem(a)),
        sp.t.interval(0.95, 3, np.mean(b), sp.sem(b)),
    )
    assert ta[0] <= tb[1] and tb[0] <= ta[1]  # the old check called these on par
    eq = equivalence(a, b, margin=10.0)  # 0.1 of a 100-point expert-random range
    assert eq is not None and eq.p > 0.05  # not shown to be within +-10: inconclusive
    assert eq.ci90[0] < -10.0 or eq.ci90[1] > 10.0
    w = welch(a, b)
    assert w is not None and w.p > 0.05  # nor shown to differ


def test_equivalence_holds_on_tight_groups_and_matches_two_one_sided_tests() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(0.0, 0.5, 30), rng.normal(0.2, 0.5, 30)
    eq = equivalence(a, b, margin=1.0)
    assert eq is not None and eq.p < 0.05 and -1.0 < eq.ci90[0] < eq.ci90[1] < 1.0
    # the two one-sided Welch tests, from scipy
    low = sp.ttest_ind(a + 1.0, b, equal_var=False, alternative="greater").pvalue
    high = sp.ttest_ind(a - 1.0, b, equal_var=False, alternative="less").pvalue
    assert eq.p == pytest.approx(max(low, high))
    # boundary: a difference exactly at the margin is never equivalent
    at = equivalence([1.0, 1.0], [0.0, 0.0], margin=1.0)
    assert at is not None and at.p == 1.0
    assert equivalence([1.0], [0.0, 0.5], margin=1.0) is None


def test_holm_by_hand() -> None:
    # sorted 0.01, 0.03, 0.04 -> 0.01 * 3, max(0.03 * 2, 0.03), max(0.04 * 1, 0.06)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert holm([0.02]) == [0.02]
    assert holm([]) == []


def test_detectable_difference() -> None:
    # (t_{0.975, df} + t_{0.8, df}) * se with the Welch df of two equal groups: df = 2n - 2
    d = detectable_difference(10.0, 12, 10.0, 12)
    se = math.sqrt(100 / 12 * 2)
    assert d == pytest.approx((sp.t.ppf(0.975, 22) + sp.t.ppf(0.8, 22)) * se)
    one = detectable_difference(0.1, 12)
    assert one == pytest.approx((sp.t.ppf(0.975, 11) + sp.t.ppf(0.8, 11)) * 0.1 / math.sqrt(12))
    assert detectable_difference(1.0, 1) is None
    # more seeds detect smaller differences
    assert detectable_difference(10.0, 48, 10.0, 48) < d  # type: ignore[operator]


def test_every_committed_sweep_json_loads_with_seed_level_statistics() -> None:
    """The committed version-1 results, read, gain the seed-level statistics from their
    members, and nothing else of them changes; newer ones (version 2) read back as written."""
    from ilpo.sweeps.runner import SWEEP_VERSION, SweepSummary, read_sweep

    files = sorted(
        (Path(__file__).resolve().parents[1] / "experiments" / "results").glob("*/sweep.json")
    )
    old_files = [p for p in files if json.loads(p.read_text())["version"] == 1]
    assert len(old_files) >= 10  # the upgrade path is what is tested here
    for path in files:
        raw = json.loads(path.read_text())
        assert raw["version"] in (1, 2), path
        summary = read_sweep(path.parent)
        assert summary is not None, path
        assert summary.version == SWEEP_VERSION == 2
        if raw["version"] == 2:
            assert summary == SweepSummary.model_validate(raw), path
            continue
        for g, old in zip(summary.groups, raw["groups"], strict=True):
            done = [m.final_return for m in summary.members
                    if m.group == g.group and m.status == "succeeded"
                    and m.final_return is not None]  # fmt: skip
            assert (g.returns.n if g.returns else 0) == len(done), (path, g.group)
            if g.returns:
                assert g.returns.mean.value == pytest.approx(old["final_return"]["mean"])
            kept = g.model_dump(
                mode="json", include={"final_return", "normalized_score", "seeds_collapsed"}
            )
            assert kept == {k: old[k] for k in kept}, (path, g.group)
        with_seeds = [g for g in summary.groups if g.returns]
        assert len(summary.comparisons) == len(with_seeds) * (len(with_seeds) - 1) // 2
        again = SweepSummary.model_validate_json(summary.model_dump_json())
        assert again == summary  # a version-2 file reads back as written


def test_the_terminal_summary_shows_the_iqm_and_its_interval() -> None:
    from ilpo.sweeps.runner import format_sweep, read_sweep

    summary = read_sweep(
        Path(__file__).resolve().parents[1] / "experiments/results/mountaincar-protocol"
    )
    assert summary is not None
    line = next(x for x in format_sweep(summary).splitlines() if x.startswith("ilpo-deterministic"))
    # 9 of 12 seeds at -200: the IQM says so, where the mean (-197.8) does not
    assert "return -197.8" in line and "IQM -200.0 [-200.0, -198.9]" in line
