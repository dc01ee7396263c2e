"""The checks a claim's verdict rests on, and how their sentences name groups and numbers.

Each check function compares the aggregates of ``ilpo.sweeps.runner.GroupAggregate`` (one or two
groups, or a group and a reference return) and returns a ``Check``: one sentence of what was
compared, with the numbers it used, and whether it held (None: the data it needs is missing).
``combine`` makes a claim's verdict from its checks. The verdict functions of the claims
(``ilpo.paper.claims``) call these.

The statistical checks read the seed-level values (``ilpo.stats``):

- *above* (``better``): the 95% stratified bootstrap interval of the difference of means
  excludes 0 and Welch's two-sided p is below ``ALPHA``;
- *on par* (``similar``): an equivalence test (TOST) within ``EQUIVALENCE_MARGIN`` of the
  expert-random range, else 'inconclusive' (or 'they differ'), never overlap alone; two
  groups whose every seed scored one value at or below random are a floor effect, 'cannot tell';
- *about random*, *good*, *near*, *above a reference*: the mean's bootstrap interval on the
  right side of the threshold, with a one-sided t-test;
- ``holm_checks``: Holm's correction across a claim's tests, so a claim of several
  comparisons keeps its family-wise error at ``ALPHA``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from ilpo.config import ExpertKind, Method
from ilpo.stats import (
    ALPHA,
    Comparison,
    Welch,
    compare,
    detectable_difference,
    equivalence,
    holm,
    one_sample_p,
    seed_stats,
)
from ilpo.sweeps.runner import GroupAggregate, SweepSummary

Verdict = Literal["reproduced", "partly", "not reproduced", "not run"]
METHOD_ORDER: tuple[Method, ...] = ("ilpo", "ilpo-mp", "guided")
EXPERT_ORDER: tuple[ExpertKind, ...] = ("deterministic", "noisy")

ABOUT_RANDOM = 0.2
"""Normalized score at or below which a method counts as 'about random'."""
NEAR = 0.8
"""Fraction of a reference's margin over random that counts as 'near' / 'almost' it."""
EQUIVALENCE_MARGIN = 0.1
"""Fraction of the expert-random range within which two groups count as on par (TOST)."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Check(_Frozen):
    """One comparison a verdict rests on."""

    text: str
    passed: bool | None
    """None: the data it needs is missing (the claim is then 'not run')."""
    p: float | None = None
    """The p-value of its statistical test, if it has one."""
    p_holm: float | None = None
    """That p-value after Holm's correction across the claim's tests."""
    detectable: str | None = None
    """The smallest difference its seeds could detect (two-sided ALPHA, POWER), in words."""


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if abs(value) < 0.01 and value != 0:
        return f"{value:.3f}"
    return f"{value:.{digits}f}"


METHOD_NAMES = {"ilpo": "ILPO", "ilpo-mp": "ILPO-MP", "guided": "guided ILPO-MP"}


def method_label(method: str, expert: str) -> str:
    """'ILPO-MP noisy': how checks, tables and figures name a group."""
    return f"{METHOD_NAMES.get(method, method)} {expert}"


def _name(g: GroupAggregate) -> str:
    return method_label(g.method, g.expert)


def _ready(g: GroupAggregate | None) -> bool:
    return g is not None and g.finished > 0 and g.final_return is not None


def _missing(what: str, why: str = "no finished seed yet") -> Check:
    return Check(text=f"{what}: {why}", passed=None)


def mostly_collapsed(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None
    ok = g.seeds_collapsed * 2 > g.finished
    return Check(
        text=f"{_name(g)} collapsed in most seeds: {g.seeds_collapsed} of {g.finished}",
        passed=ok,
    )


def none_collapsed(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None
    return Check(
        text=f"{_name(g)} never collapsed: {g.seeds_collapsed} of {g.finished} seeds collapsed",
        passed=g.seeds_collapsed == 0,
    )


def solved(
    summary: SweepSummary | None, g: GroupAggregate | None, threshold: float, what: str
) -> Check:
    """Every finished seed's final return at or above ``threshold``."""
    if summary is None or not _ready(g):
        return _missing(what)
    assert g is not None
    done = [
        m
        for m in summary.members
        if m.group == g.group and m.status == "succeeded" and m.final_return is not None
    ]
    hits = sum(1 for m in done if (m.final_return or 0) >= threshold)
    return Check(
        text=f"{_name(g)} solves it every time: {hits} of {len(done)} seeds at >= {threshold:g}",
        passed=hits == len(done) and done != [],
    )


# ----------------------------------------------------------------------------- statistical checks


def _values(g: GroupAggregate) -> list[float]:
    return list(g.returns.values) if g.returns is not None else []


def _scores(g: GroupAggregate) -> list[float]:
    return list(g.scores.values) if g.scores is not None else []


def _p(p: float | None) -> str:
    """'= 0.058' or '< 0.001': what follows a 'p' in a sentence."""
    if p is None or not math.isfinite(p):
        return "= -"
    return "< 0.001" if p < 0.001 else f"= {p:.3f}"


def _ci(ci: tuple[float, float] | None, digits: int = 1) -> str:
    return "[-]" if ci is None else f"[{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]"


def _sd(values: Sequence[float]) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def _detect_two(a: Sequence[float], b: Sequence[float], unit: str, label: str) -> str | None:
    d = detectable_difference(_sd(a), len(a), _sd(b), len(b))
    return None if d is None else f"{label}: {_fmt(d, 1 if unit == 'return' else 2)} {unit}"


def _detect_one(values: Sequence[float], unit: str, label: str) -> str | None:
    d = detectable_difference(_sd(values), len(values))
    return None if d is None else f"{label}: {_fmt(d, 1 if unit == 'return' else 2)} {unit}"


def _one_seed(a: GroupAggregate, b: GroupAggregate | None = None) -> bool:
    return len(_values(a)) < 2 or (b is not None and len(_values(b)) < 2)


def _pair(
    a: GroupAggregate, b: GroupAggregate
) -> tuple[Comparison, Welch, tuple[float, float]] | None:
    """a against b: the comparison, its Welch test and the difference's 95% interval."""
    c = compare(a.group, _values(a), b.group, _values(b))
    if c is None or c.welch is None or c.difference.ci95 is None:
        return None
    return c, c.welch, c.difference.ci95


def _pair_text(c: Comparison, w: Welch) -> str:
    return (
        f"difference {c.difference.value:+.1f} {_ci(c.difference.ci95)} (95% bootstrap), "
        f"Welch t = {_fmt(w.t)}, df = {_fmt(w.df, 1)}, p {_p(w.p)}; P(X > Y) = "
        f"{_fmt(c.improvement.value)} {_ci(c.improvement.ci95, 2)}"
    )


def better(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a above b: the 95% bootstrap interval of mean(a) - mean(b) lies above 0 and Welch's
    two-sided p is below ALPHA (Holm-adjusted across the claim's tests by ``holm_checks``)."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None
    head = f"{_name(a)} above {_name(b)}"
    pair = None if _one_seed(a, b) else _pair(a, b)
    if pair is None:
        return Check(
            text=f"{head}: {_fmt(_mean(a), 1)} vs {_fmt(_mean(b), 1)}, one seed on a side: "
            "no interval, cannot tell",
            passed=False,
        )
    c, w, (lo, _) = pair
    ok = lo > 0 and w.p < ALPHA
    how = (
        "the difference's interval excludes 0"
        if ok
        else ("higher, but not significantly" if c.difference.value > 0 else "not higher")
    )
    return Check(
        text=f"{head}: {_fmt(_mean(a), 1)} vs {_fmt(_mean(b), 1)}, {_pair_text(c, w)}: {how}",
        passed=ok,
        p=w.p,
        detectable=_detect_two(_values(a), _values(b), "return", f"{_name(a)} vs {_name(b)}"),
    )


def similar(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a on par with b: an equivalence test (TOST, two one-sided Welch tests) of
    |mean(a) - mean(b)| < EQUIVALENCE_MARGIN of the expert-random range. Overlapping intervals
    are no evidence of equality: without equivalence the check fails, as 'inconclusive' or,
    where the difference is significant, 'they differ'. Two groups stuck together at or below
    random (no spread at all) are a floor effect: 'cannot tell', failed."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None
    head = f"{_name(a)} on par with {_name(b)}"
    if a.expert_return is None or a.random_return is None:
        return _missing(what, "no expert and random returns for the margin")
    margin = EQUIVALENCE_MARGIN * abs(a.expert_return - a.random_return)
    eq = None if _one_seed(a, b) else equivalence(_values(a), _values(b), margin)
    pair = None if _one_seed(a, b) else _pair(a, b)
    if eq is None or pair is None:
        return Check(
            text=f"{head}: {_fmt(_mean(a), 1)} vs {_fmt(_mean(b), 1)}, one seed on a side: "
            "cannot tell",
            passed=False,
        )
    if _stuck_together(a, b):
        # Zero spread makes TOST's p exactly 0, but two groups that lose every seed alike
        # are censored at the task's bottom: no method learned, so nothing is measured.
        return Check(
            text=f"{head}: every seed of both scored {_fmt(_mean(a), 1)}, at or below random "
            f"({_fmt(a.random_return, 1)}): a floor effect, no spread to test, cannot tell",
            passed=False,
        )
    _, w, (lo, hi) = pair
    ok = eq.p < ALPHA
    differ = w.p < ALPHA and not (lo <= 0 <= hi)
    how = "equivalent" if ok else ("they differ" if differ else "inconclusive")
    return Check(
        text=f"{head} within +-{_fmt(margin, 1)} ({EQUIVALENCE_MARGIN:g} of the expert-random "
        f"range): difference {eq.difference:+.1f}, 90% interval {_ci(eq.ci90)}, TOST p "
        f"{_p(eq.p)}; Welch p {_p(w.p)}: {how}",
        passed=ok,
        p=eq.p,
        detectable=_detect_two(_values(a), _values(b), "return", f"{_name(a)} vs {_name(b)}"),
    )


def _stuck_together(a: GroupAggregate, b: GroupAggregate) -> bool:
    """Every seed of both groups at one value, no better than random: a shared floor."""
    values = _values(a) + _values(b)
    if a.random_return is None or not values:
        return False
    return max(values) - min(values) <= 1e-9 * max(1.0, abs(values[0])) and (
        values[0] <= a.random_return
    )


def _mean(g: GroupAggregate) -> float | None:
    return None if g.final_return is None else g.final_return.mean


def _threshold(
    g: GroupAggregate,
    values: Sequence[float],
    threshold: float,
    side: Literal["at most", "at least"],
    head: str,
    unit: str,
    short: str,
) -> Check:
    """The mean of ``values`` against ``threshold``: 'at most' holds when the mean's 95%
    bootstrap interval lies below it and a one-sided t-test says mean < threshold; 'at least'
    the mirror image."""
    stats = seed_stats(values)
    if stats is None:
        return Check(text=f"{head}: no value", passed=False)
    mean = stats.mean
    if mean.ci95 is None:
        return Check(
            text=f"{head}: {_fmt(mean.value)} {unit}, one seed: no interval, cannot tell",
            passed=False,
        )
    lo, hi = mean.ci95
    p = one_sample_p(values, threshold, "less" if side == "at most" else "greater")
    tol = 1e-9 * max(1.0, abs(threshold))  # rounding of a mean of equal values
    inside = hi < threshold - tol if side == "at most" else lo > threshold + tol
    ok = inside and p is not None and p < ALPHA
    word = "below" if side == "at most" else "above"
    return Check(
        text=f"{head}: mean {unit} {_fmt(mean.value)} {_ci(mean.ci95, 2)} (95% bootstrap; IQM "
        f"{_fmt(stats.iqm.value)}), need the interval {word} {_fmt(threshold)}: "
        f"{'it is' if inside else 'it is not'}, one-sided t-test p {_p(p)}",
        passed=ok,
        p=p,
        detectable=_detect_one(values, unit, short),
    )


def about_random(g: GroupAggregate | None, what: str) -> Check:
    """The normalized score's interval below ABOUT_RANDOM."""
    if not _ready(g):
        return _missing(what)
    assert g is not None
    return _threshold(
        g,
        _scores(g),
        ABOUT_RANDOM,
        "at most",
        f"{_name(g)} about random (return {_fmt(_mean(g), 1)} vs random "
        f"{_fmt(g.random_return, 1)})",
        "normalized",
        f"{_name(g)} against {ABOUT_RANDOM:g} normalized",
    )


def good(g: GroupAggregate | None, what: str) -> Check:
    """The normalized score's interval above NEAR (of the group's own expert)."""
    if not _ready(g):
        return _missing(what)
    assert g is not None
    head = f"{_name(g)} good"
    return _threshold(
        g, _scores(g), NEAR, "at least", head, "normalized", f"{head}, against {NEAR:g}"
    )


def near(
    g: GroupAggregate | None, target: float | None, random: float | None, label: str, what: str
) -> Check:
    """The seeds' share of the target's margin over random, (x - random) / (target - random):
    its mean's interval above NEAR."""
    if not _ready(g) or target is None or random is None:
        return _missing(what)
    assert g is not None
    margin = target - random
    if not margin:
        return _missing(what, "the target equals random")
    shares = [(x - random) / margin for x in _values(g)]
    return _threshold(
        g,
        shares,
        NEAR,
        "at least",
        f"{_name(g)} near {label} ({_fmt(_mean(g), 1)} vs {_fmt(target, 1)})",
        "share of its margin over random",
        f"{_name(g)} near {label}, against {NEAR:g}",
    )


def best_of(g: GroupAggregate | None, groups: Sequence[GroupAggregate], what: str) -> Check:
    """g above every other group (each as ``better``); the p-value of the whole is the largest
    of the pairs' (an intersection-union test needs no correction among them)."""
    if not _ready(g) or any(not _ready(o) for o in groups):
        return _missing(what)
    assert g is not None
    others = [o for o in groups if o.group != g.group]
    head = f"{_name(g)} best of {len(groups)} groups ({_fmt(_mean(g), 1)})"
    parts, ps, ok = [], [], True
    for o in others:
        pair = None if _one_seed(g, o) else _pair(g, o)
        if pair is None:
            parts.append(f"vs {_name(o)} {_fmt(_mean(o), 1)}: one seed, cannot tell")
            ok = False
            continue
        c, w, (lo, _) = pair
        above = lo > 0 and w.p < ALPHA
        ok = ok and above
        ps.append(w.p)
        parts.append(
            f"vs {_name(o)} {_fmt(_mean(o), 1)}: {c.difference.value:+.1f} "
            f"{_ci(c.difference.ci95)}, p {_p(w.p)}{'' if above else ' (not above)'}"
        )
    top = max(groups, key=lambda o: m if (m := _mean(o)) is not None else -math.inf)
    if top.group != g.group:
        parts.append(f"best mean is {_name(top)} at {_fmt(_mean(top), 1)}")
    return Check(
        text=f"{head}: " + "; ".join(parts),
        passed=ok and bool(others),
        p=max(ps) if ps and len(ps) == len(others) else None,
    )


def above(g: GroupAggregate | None, reference: float | None, label: str, what: str) -> Check:
    """g's mean return above a fixed reference: its interval above it."""
    if not _ready(g) or reference is None:
        return _missing(what)
    assert g is not None
    return _threshold(
        g,
        _values(g),
        reference,
        "at least",
        f"{_name(g)} above {label} ({_fmt(reference, 1)})",
        "return",
        f"{_name(g)} against {label}",
    )


def holm_checks(checks: Sequence[Check]) -> list[Check]:
    """Holm's correction across the checks that carry a p-value: each keeps its outcome only
    if its adjusted p is below ALPHA too; the sentence says the adjusted p."""
    tested = [(i, c.p) for i, c in enumerate(checks) if c.p is not None and c.passed is not None]
    if len(tested) < 2:
        return list(checks)
    adjusted = holm([p for _, p in tested])
    out = list(checks)
    for (i, _), p_holm in zip(tested, adjusted, strict=True):
        c = checks[i]
        passed = bool(c.passed) and p_holm < ALPHA
        note = f" (Holm-adjusted p {_p(p_holm)} over {len(tested)} tests"
        note += ": not significant after the correction)" if c.passed and not passed else ")"
        out[i] = c.model_copy(update={"text": c.text + note, "passed": passed, "p_holm": p_holm})
    return out


def combine(checks: Sequence[Check]) -> tuple[Verdict, str]:
    """The verdict and its one-line reason: the failed checks (all of them when reproduced)."""
    if not checks:
        return "not run", "nothing to check"
    missing = [c for c in checks if c.passed is None]
    if missing:
        done = [c for c in checks if c.passed is not None]
        reason = "missing: " + "; ".join(dict.fromkeys(c.text for c in missing))
        if done:  # what the partial results already show
            reason += "; so far: " + "; ".join(
                f"{'held' if c.passed else 'failed'}: {c.text}" for c in done
            )
        return "not run", reason
    passed = [c for c in checks if c.passed]
    failed = [c for c in checks if not c.passed]
    if not failed:
        return "reproduced", "; ".join(c.text for c in checks)
    verdict: Verdict = "partly" if passed else "not reproduced"
    return verdict, "; ".join(c.text for c in failed)
