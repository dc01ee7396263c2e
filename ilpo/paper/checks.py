"""The checks a claim's verdict rests on, and how their sentences name groups and numbers.

Each check function compares the aggregates of ``ilpo.sweeps.runner.GroupAggregate`` (one or two
groups, or a group and a reference return) and returns a ``Check``: one sentence of what was
compared and whether it held (None: the data it needs is missing). ``combine`` makes a claim's
verdict from its checks. The verdict functions of the claims (``ilpo.paper.claims``) call these.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from pydantic import BaseModel, ConfigDict

from ilpo.config import ExpertKind, Method
from ilpo.sweeps.runner import GroupAggregate, SweepSummary

Verdict = Literal["reproduced", "partly", "not reproduced", "not run"]
METHOD_ORDER: tuple[Method, ...] = ("ilpo", "ilpo-mp", "guided")
EXPERT_ORDER: tuple[ExpertKind, ...] = ("deterministic", "noisy")

ABOUT_RANDOM = 0.2
"""Normalized score at or below which a method counts as 'about random'."""
NEAR = 0.8
"""Fraction of a reference's margin over random that counts as 'near' / 'almost' it."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Check(_Frozen):
    """One comparison a verdict rests on."""

    text: str
    passed: bool | None
    """None: the data it needs is missing (the claim is then 'not run')."""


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


def about_random(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None and g.final_return is not None
    ok = g.normalized_score is not None and g.normalized_score <= ABOUT_RANDOM
    return Check(
        text=f"{_name(g)} about random: normalized {_fmt(g.normalized_score)} "
        f"({'<=' if ok else '>'} {ABOUT_RANDOM}), return {_fmt(g.final_return.mean, 1)} vs "
        f"random {_fmt(g.random_return, 1)}",
        passed=ok,
    )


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


def better(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a above b with non-overlapping 95% intervals (means only where a group has one seed)."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None and a.final_return and b.final_return
    fa, fb = a.final_return, b.final_return
    if fa.ci95 is not None and fb.ci95 is not None:
        ok = fa.ci95[0] > fb.ci95[1]
        how = (
            "95% intervals separate"
            if ok
            else ("higher, but the 95% intervals overlap" if fa.mean > fb.mean else "not higher")
        )
        text = (
            f"{_name(a)} above {_name(b)}: {_fmt(fa.mean, 1)} [{_fmt(fa.ci95[0], 1)}, "
            f"{_fmt(fa.ci95[1], 1)}] vs {_fmt(fb.mean, 1)} [{_fmt(fb.ci95[0], 1)}, "
            f"{_fmt(fb.ci95[1], 1)}]: {how}"
        )
    else:
        ok = fa.mean > fb.mean
        text = f"{_name(a)} above {_name(b)}: {_fmt(fa.mean, 1)} vs {_fmt(fb.mean, 1)} (one seed)"
    return Check(text=text, passed=ok)


def similar(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a on par with b: their 95% intervals overlap."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None and a.final_return and b.final_return
    fa, fb = a.final_return, b.final_return
    if fa.ci95 is None or fb.ci95 is None:
        return Check(text=f"{_name(a)} on par with {_name(b)}: one seed, cannot tell", passed=None)
    ok = fa.ci95[0] <= fb.ci95[1] and fb.ci95[0] <= fa.ci95[1]
    return Check(
        text=f"{_name(a)} on par with {_name(b)}: {_fmt(fa.mean, 1)} vs {_fmt(fb.mean, 1)}, "
        f"95% intervals {'overlap' if ok else 'separate'}",
        passed=ok,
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


def near(
    g: GroupAggregate | None, target: float | None, random: float | None, label: str, what: str
) -> Check:
    """g's mean reaches NEAR of the target's margin over random (target - random)."""
    if not _ready(g) or target is None or random is None:
        return _missing(what)
    assert g is not None and g.final_return is not None
    margin = target - random
    score = (g.final_return.mean - random) / margin if margin else None
    ok = score is not None and score >= NEAR
    return Check(
        text=f"{_name(g)} near {label}: {_fmt(g.final_return.mean, 1)} vs {_fmt(target, 1)} "
        f"({_fmt(score)} of its margin over random, need {NEAR})",
        passed=ok,
    )


def best_of(g: GroupAggregate | None, groups: Sequence[GroupAggregate], what: str) -> Check:
    if not _ready(g) or any(not _ready(o) for o in groups):
        return _missing(what)
    assert g is not None and g.final_return is not None
    top = max(groups, key=lambda o: o.final_return.mean if o.final_return else -math.inf)
    ok = top.group == g.group
    return Check(
        text=f"{_name(g)} best of {len(groups)} groups: {_fmt(g.final_return.mean, 1)}"
        + ("" if ok else f"; best is {_name(top)} at {_fmt(top.final_return.mean, 1)}"),  # type: ignore[union-attr]
        passed=ok,
    )


def above(g: GroupAggregate | None, reference: float | None, label: str, what: str) -> Check:
    if not _ready(g) or reference is None:
        return _missing(what)
    assert g is not None and g.final_return is not None
    ok = g.final_return.mean > reference
    return Check(
        text=f"{_name(g)} above {label}: {_fmt(g.final_return.mean, 1)} vs {_fmt(reference, 1)}",
        passed=ok,
    )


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
