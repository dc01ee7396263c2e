"""The claims' checks (ilpo.paper.checks) on the statistics of ilpo.stats: every boundary case of
'above', 'on par' and the thresholds, Holm's correction, the committed C2 numbers, and the
committed sweeps re-judged to the committed verdicts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import reproduce
from ilpo.paper.checks import (
    ABOUT_RANDOM,
    Check,
    about_random,
    above,
    best_of,
    better,
    holm_checks,
    near,
    similar,
)
from ilpo.paper.claims import (
    CLAIMS,
    PROTOCOLS,
    REPRODUCTION_JSON,
    Evidence,
    env_sweep,
    get_claims,
    judge,
)
from ilpo.sweeps.runner import GroupAggregate, finished_only, read_sweep
from ilpo.testing import summary_of

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
MC = env_sweep("MountainCar-v0", PROTOCOLS["paper"])


def groups(
    finals: dict[str, list[float]], expert: float = -100.0, random: float = -200.0
) -> dict[str, GroupAggregate]:
    """The MountainCar sweep's groups with these seed-level final returns."""
    return {g.group: g for g in summary_of(MC, finals, expert=expert, random=random).groups}


A, B = "ilpo-mp-deterministic", "ilpo-deterministic"


def test_above_needs_the_difference_interval_above_zero_and_welchs_test() -> None:
    # clearly above: held, the sentence shows the difference, its interval, Welch and P(X > Y)
    g = groups({A: [-150.0, -140.0, -160.0, -145.0, -155.0], B: [-200.0, -199.0, -198.0, -200.0]})
    c = better(g[A], g[B], "x")
    assert c.passed is True and c.p is not None and c.p < 0.05
    for part in ("difference +", "(95% bootstrap)", "Welch t =", "df =", "P(X > Y) = 1.00"):
        assert part in c.text
    assert c.detectable is not None and c.detectable.endswith("return")
    # higher, but the difference's interval includes 0 and Welch's p is large: failed
    g = groups({A: [-120.0, -200.0, -150.0, -199.0], B: [-170.0, -180.0, -160.0, -175.0]})
    c = better(g[A], g[B], "x")
    assert c.passed is False and "higher, but not significantly" in c.text
    # a tight group inside a wide one: a's lower bound above b's lower bound, no difference
    g = groups({A: [-160.0, -150.0, -170.0, -155.0], B: [-200.0, -120.0, -190.0, -130.0]})
    assert g[A].returns and g[B].returns and g[A].returns.mean.ci95 and g[B].returns.mean.ci95
    assert g[A].returns.mean.ci95[0] > g[B].returns.mean.ci95[0]
    assert better(g[A], g[B], "x").passed is False
    # below: failed
    c = better(g[B], groups({A: [-100.0, -101.0, -99.0]})[A], "x")
    assert c.passed is False and "not higher" in c.text
    # the reverse of a held comparison never holds
    g = groups({A: [-150.0, -140.0, -160.0], B: [-200.0, -199.0, -198.0]})
    assert better(g[A], g[B], "x").passed and not better(g[B], g[A], "x").passed
    # equal groups without spread: not above
    g = groups({A: [-200.0, -200.0], B: [-200.0, -200.0]})
    assert better(g[A], g[B], "x").passed is False
    # one seed on a side: decided (failed), never a mean against a mean
    g = groups({A: [-100.0], B: [-200.0, -199.0, -198.0]})
    c = better(g[A], g[B], "x")
    assert c.passed is False and "one seed" in c.text and c.p is None
    # a group without a finished seed: not run
    assert better(g[A], groups({})[B], "x").passed is None
    assert better(None, g[B], "x").passed is None


def test_the_committed_c2_numbers() -> None:
    """The committed MountainCar sweep's ILPO-MP and ILPO deterministic groups: t-intervals
    [-198.1, -166.6] and [-202.0, -193.6]. Comparing a's lower bound with b's lower bound (a
    planted bug the old suite let through) called ILPO-MP above ILPO, and C2 'reproduced'."""
    summary = read_sweep(RESULTS / "mountaincar-protocol")
    assert summary is not None
    by = {g.group: g for g in summary.groups}
    mp, ilpo = by[A], by[B]
    assert mp.final_return is not None and ilpo.final_return is not None
    assert mp.final_return.ci95 is not None and ilpo.final_return.ci95 is not None
    assert [round(v, 1) for v in mp.final_return.ci95] == [-198.1, -166.6]
    assert [round(v, 1) for v in ilpo.final_return.ci95] == [-202.0, -193.6]
    assert mp.final_return.ci95[0] > ilpo.final_return.ci95[0]  # what the planted bug read
    # the difference of means: +15.5, bootstrap interval above 0, but Welch's p = 0.058
    c = better(mp, ilpo, "ilpo-mp vs ilpo, deterministic")
    assert c.passed is False
    assert "difference +15.5 [3.7, 30.5]" in c.text and "p = 0.058" in c.text
    assert mp.returns is not None and mp.returns.n == 12
    result = judge(get_claims(["C2"])[0], Evidence({"MountainCar-v0": summary}), "paper")
    assert result.verdict == "partly"
    held = {ch.text.split(":")[0]: ch.passed for ch in result.checks}
    assert held == {
        "ILPO deterministic about random (return -197.8 vs random -200.0)": True,
        "ILPO deterministic collapsed in most seeds": True,
        "ILPO-MP deterministic above ILPO deterministic": False,
    }
    # each claim states the smallest difference its seeds could detect
    assert any(
        d.startswith("ILPO-MP deterministic vs ILPO deterministic: ") for d in result.detectable
    )


def test_on_par_is_an_equivalence_test_never_overlap() -> None:
    # margin: 0.1 of the expert-random range (100) = 10
    tight = groups(
        {A: [-150.0, -151.0, -149.0, -150.5, -149.5], B: [-151.0, -150.0, -152.0, -150.0]}
    )
    c = similar(tight[A], tight[B], "x")
    assert c.passed is True and "equivalent" in c.text and "within +-10.0" in c.text
    assert "TOST p" in c.text and c.p is not None and c.p < 0.05
    # noisy groups whose intervals overlap: inconclusive, not on par
    noisy = groups({A: [-190.0, -150.0, -200.0, -120.0], B: [-170.0, -200.0, -130.0, -160.0]})
    c = similar(noisy[A], noisy[B], "x")
    assert c.passed is False and "inconclusive" in c.text
    # clearly apart: they differ
    apart = groups({A: [-120.0, -121.0, -119.0], B: [-190.0, -191.0, -189.0]})
    c = similar(apart[A], apart[B], "x")
    assert c.passed is False and "they differ" in c.text
    # symmetric (the old check's one-sided overlap was not)
    for g in (tight, noisy, apart):
        assert similar(g[A], g[B], "x").passed == similar(g[B], g[A], "x").passed
    # a true difference just inside the margin with little spread is equivalent; at the
    # margin it is not
    inside = groups({A: [-141.0, -141.5, -140.5], B: [-150.0, -150.5, -149.5]})
    assert similar(inside[A], inside[B], "x").passed is True
    edge = groups({A: [-140.0, -140.0], B: [-150.0, -150.0]})
    assert similar(edge[A], edge[B], "x").passed is False
    one = groups({A: [-150.0], B: [-150.0, -151.0]})
    assert similar(one[A], one[B], "x").passed is False


def test_on_par_at_a_shared_floor_cannot_tell() -> None:
    # every seed of both groups at the task's bottom (below random): TOST's p would be 0 at
    # zero spread, but no method learned, so equivalence is a floor effect, not evidence
    floor = groups({A: [-210.0] * 3, B: [-210.0] * 3})
    c = similar(floor[A], floor[B], "x")
    assert c.passed is False and "floor effect" in c.text and "cannot tell" in c.text
    at_random = groups({A: [-200.0] * 2, B: [-200.0] * 3})
    assert similar(at_random[A], at_random[B], "x").passed is False
    # the same zero spread above random is measured: both at one value, equivalent
    solved = groups({A: [-100.0] * 3, B: [-100.0] * 3})
    c = similar(solved[A], solved[B], "x")
    assert c.passed is True and "equivalent" in c.text
    # stuck apart is a difference, not a floor
    apart = groups({A: [-210.0] * 3, B: [-150.0] * 3})
    assert "they differ" in similar(apart[A], apart[B], "x").text


def test_thresholds_read_the_normalized_scores_interval() -> None:
    # every seed at random: about random
    g = groups({B: [-200.0] * 6})[B]
    c = about_random(g, "x")
    assert c.passed is True and "[0.00, 0.00]" in c.text
    # every seed exactly at the threshold: not below it
    at = -200.0 + ABOUT_RANDOM * 100.0
    assert about_random(groups({B: [at] * 6})[B], "x").passed is False
    # mean 0.1, but seeds that learn put the interval across 0.2: not shown
    wide = groups({B: [-200.0, -200.0, -200.0, -150.0, -200.0, -190.0]})[B]
    assert wide.scores is not None and wide.scores.mean.value < ABOUT_RANDOM
    c = about_random(wide, "x")
    assert c.passed is False and "it is not" in c.text
    assert about_random(groups({B: [-200.0]})[B], "x").passed is False  # one seed: cannot tell
    # near: (x - random) / (target - random) above 0.8 with its interval
    g = groups({A: [-110.0, -112.0, -108.0, -111.0]})[A]
    assert near(g, -100.0, -200.0, "the expert", "x").passed is True
    assert near(g, -100.0, -200.0, "the expert", "x").detectable is not None
    g = groups({A: [-110.0, -190.0, -108.0, -111.0]})[A]
    assert near(g, -100.0, -200.0, "the expert", "x").passed is False
    assert near(g, None, -200.0, "the expert", "x").passed is None
    # above a fixed reference
    g = groups({A: [-120.0, -125.0, -122.0, -118.0]})[A]
    assert above(g, -139.0, "its expert", "x").passed is True
    assert above(g, -121.0, "its expert", "x").passed is False


def test_best_of_is_above_every_other_group() -> None:
    finals = {
        A: [-150.0, -152.0, -149.0, -151.0],
        B: [-200.0, -199.0, -198.0, -200.0],
        "ilpo-noisy": [-180.0, -182.0, -179.0, -181.0],
    }
    g = groups(finals)
    c = best_of(g[A], list(g.values())[:3], "x")
    assert c.passed is True and c.p is not None
    finals["ilpo-noisy"] = [-150.0, -140.0, -155.0, -148.0]  # as good: not the best
    g = groups(finals)
    assert best_of(g[A], list(g.values())[:3], "x").passed is False


def test_holm_adjusts_across_a_claims_tests() -> None:
    checks = [
        Check(text="a", passed=True, p=0.03),
        Check(text="b", passed=True, p=0.04),
        Check(text="count", passed=True),
    ]
    out = holm_checks(checks)
    # 0.03 * 2 = 0.06, 0.04 * 1 -> 0.06: neither survives; the count check is not a test
    assert [c.passed for c in out] == [False, False, True]
    assert [c.p_holm for c in out] == pytest.approx([0.06, 0.06, None])  # type: ignore[list-item]
    assert "not significant after the correction" in out[0].text
    strong = holm_checks(
        [Check(text="a", passed=True, p=0.001), Check(text="b", passed=False, p=0.5)]
    )
    assert [c.passed for c in strong] == [True, False]
    assert holm_checks([Check(text="a", passed=True, p=0.04)])[0].passed is True  # one test


COMMITTED = {
    "C1": "reproduced",
    "C2": "partly",
    "C3": "not reproduced",
    "C4": "partly",
    "C5": "partly",
    "C6": "not reproduced",
    "C7": "partly",
    "C8": "partly",
    "C9": "partly",
    "C10": "reproduced",
}


def test_the_committed_sweeps_rejudged_give_the_committed_verdicts() -> None:
    """Every sweep claim judged again from the committed sweep.json of the protocol its
    committed verdict used (with the committed table rows): the verdicts of
    ilpo/assets/reproduction.json and REPRODUCTION.md."""
    import table_variants  # beside experiments/reproduce.py, on its path

    committed = json.loads(Path(REPRODUCTION_JSON).read_text())
    by_id = {c["id"]: c for c in committed["claims"]}
    assert {i: c["verdict"] for i, c in by_id.items()} == COMMITTED
    tables = table_variants.read_rows(RESULTS / reproduce.TABLES)
    for claim in CLAIMS:
        protocol = by_id[claim.id]["protocol"]
        if protocol is None:  # not run: no protocol has results to judge again
            assert COMMITTED[claim.id] == "not run"
            continue
        sweeps = {}
        if claim.needs:
            for need in claim.needs:
                config = env_sweep(need.env, PROTOCOLS[protocol])
                summary = read_sweep(reproduce.sweep_dir(RESULTS, protocol, need.env, config))
                assert summary is not None and summary.config == config, claim.id
                sweeps[need.env] = finished_only(summary)
        result = judge(claim, Evidence(sweeps, tables), protocol)
        assert result.verdict == COMMITTED[claim.id], (claim.id, result.reason)
        assert [c.text for c in result.checks] == [c["text"] for c in by_id[claim.id]["checks"]]


COMMITTED_LIKELY = {"C7": "not run", "C10": "not reproduced"}
"""C7's and C10's verdicts as most likely run (``experiments/fidelity.py --likely``)."""


def test_the_committed_likely_sweeps_rejudged_give_the_committed_verdicts() -> None:
    """C7 and C10 as most likely run, judged again from the committed sweep.json of their
    likely sweeps (the expert's observation space, paper protocol): the verdicts of
    ilpo/assets/reproduction.json's ablation and REPRODUCTION.md."""
    import table_variants  # beside experiments/reproduce.py, on its path

    from ilpo.paper.factors import likely_dir, likely_sweep, sweep_complete
    from ilpo.paper.variants import as_likely_rows, changed_envs

    committed = json.loads(Path(REPRODUCTION_JSON).read_text())["ablation"]["as_likely_run"]
    assert {c: committed[c] for c in COMMITTED_LIKELY} == COMMITTED_LIKELY
    tables = table_variants.read_rows(RESULTS / reproduce.TABLES)
    likely_tables = as_likely_rows(tables, changed_envs(reproduce.TABLE_ENVS))
    for claim in CLAIMS:
        if claim.id not in COMMITTED_LIKELY:
            continue
        envs = changed_envs(sorted({n.env for n in claim.needs}))
        sweeps = {e: read_sweep(likely_dir(RESULTS, e)) for e in envs}
        complete = {
            e: s
            for e, s in sweeps.items()
            if s is not None and s.config == likely_sweep(e) and sweep_complete(s)
        }
        if COMMITTED_LIKELY[claim.id] == "not run":
            assert len(complete) < len(envs), claim.id
            continue
        assert len(complete) == len(envs), claim.id
        evidence = Evidence({e: finished_only(s) for e, s in complete.items()}, likely_tables)
        assert judge(claim, evidence).verdict == COMMITTED_LIKELY[claim.id], claim.id
