"""The factor ablation (issue 27) as data: what one difference from the paper's likely setup
does to a group's final return and to the claims that read it.

Each factor is a sweep over the groups it touches; the baseline is a sweep of the same
environment at the same budgets. A row compares one factor group with the baseline group of
the same method and expert kind (``ilpo.stats.compare``: the difference of mean final returns
over seeds, its stratified bootstrap interval and Welch's test) and judges the claims again
with that one group in place of the baseline's; a factor of several groups (a setup, not one
setting) is judged once more with all of them in place. ``experiments/fidelity.py`` writes
``Ablation`` as JSON (computed by ``ilpo.paper.factors``); REPRODUCTION.md and the Paper page
show it.
"""

from __future__ import annotations

from pydantic import Field

from ilpo.paper.checks import Verdict, _Frozen
from ilpo.stats import Estimate
from ilpo.sweeps.aggregation import SweepSummary


class FactorRun(_Frozen):
    """One factor: its name, its setting as the CLI writes it, its sweep (None: not run)."""

    name: str
    setting: str
    sweep: SweepSummary | None = None
    protocol: str | None = None
    """Seeds and remaps where they differ from the ablation's screening protocol."""
    verdicts: dict[str, Verdict] = Field(default_factory=dict)
    """Claim id -> its verdict with every group of the factor in place of the baseline's (set
    once they all finished, for a factor of more than one group)."""
    reasons: dict[str, str] = Field(default_factory=dict)
    """Claim id -> what its check read for that verdict (the claims table's "what was
    checked", with the factor's groups in place)."""


class AblationRow(_Frozen):
    factor: str
    setting: str
    group: str
    """The factor sweep's group (method-expert label)."""
    finished: int
    seeds: int
    final_return: float | None = None
    """Mean over the finished seeds (each seed the mean of its remaps)."""
    baseline_return: float | None = None
    change: Estimate | None = None
    """mean(factor) - mean(baseline) with its 95 % stratified bootstrap interval."""
    welch_p: float | None = None
    seeds_collapsed: int = 0
    verdicts: dict[str, Verdict] = Field(default_factory=dict)
    """Claim id -> its verdict with this group in place of the baseline's (finished groups)."""


class Ablation(_Frozen):
    env: str
    baseline: str
    """What the baseline is (its sweep and protocol)."""
    screening: str
    """The factor sweeps' protocol."""
    claims: list[str]
    baseline_verdicts: dict[str, Verdict]
    factors: list[FactorRun]
    rows: list[AblationRow]
    favoured: str | None = None
    """The factor that is the setup the evidence favours, at the baseline's protocol: the
    claims' verdicts "as most likely run" beside "as written" (REPRODUCTION.md, Paper page)."""
    as_likely_run: dict[str, str] = Field(default_factory=dict)
    """Claim id -> the claim "as most likely run" (``ilpo.paper.factors.as_likely_run``): the
    favoured setup's verdict once all its groups finished, or how far it got; the claims
    outside the ablation are added by ``ilpo.paper.factors.likely_claims``."""
    as_likely_reasons: dict[str, str] = Field(default_factory=dict)
    """Claim id -> what that verdict rests on (its check on the favoured setup's evidence, or
    why the claim is as written or not run there)."""


def _signed(x: float | None) -> str:
    return "–" if x is None else f"{x:+.1f}"


def render_ablation(a: Ablation) -> list[str]:
    """The ablation's section of REPRODUCTION.md (Markdown lines)."""
    out = [
        "",
        f"## Factor ablation: what each difference from the paper's setup does ({a.env})",
        "",
        f"Baseline: {a.baseline}. Each factor: {a.screening}. Change: mean(factor) - "
        "mean(baseline) over seeds with its 95 % stratified bootstrap interval and Welch's p; "
        "the claims judged again with that one group in place of the baseline's (a setup "
        "of several groups: once more with all of them in place). Baseline "
        "verdicts: " + ", ".join(f"{k} {v}" for k, v in a.baseline_verdicts.items()) + ".",
        "",
        "| factor | group | seeds done | final return | baseline | change [95 %] | Welch p "
        "| seeds collapsed | " + " | ".join(a.claims) + " |",
        "|---|---|---|---|---|---|---|---|" + "---|" * len(a.claims),
    ]
    for f in a.factors:
        rows = [r for r in a.rows if r.factor == f.name]
        if not rows:
            out.append(f"| {_setting(f)} | not run yet |" + " |" * (6 + len(a.claims)))
        out += [_row(a, f, r) for r in rows]
        if f.verdicts:
            cells = [_verdict(a.baseline_verdicts[k], f.verdicts.get(k)) for k in a.claims]
            out.append(
                f"| {_setting(f)} | all {len(rows)} groups |"
                + " |" * 6
                + "".join(f" {c} |" for c in cells)
            )
    return out + _likely_section(a)


def _likely_section(a: Ablation) -> list[str]:
    """Each claim as most likely run with what it rests on; for the ablation's claims also the
    factor groups that alone change the verdict as written and, where no setup measured
    reproduces it, says so."""
    f = next((f for f in a.factors if f.name == a.favoured and f.verdicts), None)
    if f is None:
        return []
    out = ["", f"### The claims as most likely run: {_setting(f)}", ""]
    by_name = {g.name: g for g in a.factors}
    for claim, verdict in a.as_likely_run.items():
        reason = a.as_likely_reasons.get(claim, "")
        if claim not in a.claims:
            out.append(f"- **{claim}: {verdict}.** {reason}".rstrip())
            continue
        before = a.baseline_verdicts.get(claim)
        seen = [before, *(g.verdicts.get(claim) for g in a.factors)]
        seen += [r.verdicts.get(claim) for r in a.rows]
        none = "" if "reproduced" in seen else " No setup measured here reproduces it."
        moved = [
            f"{_setting(by_name[r.factor])} {r.group} (→ {r.verdicts[claim]})"
            for r in a.rows
            if r.verdicts.get(claim, before) != before
        ]
        alone = (
            f" Alone, these groups change it from {before}: {'; '.join(moved)}."
            if moved
            else f" No group alone changes it from {before}."
        )
        out.append(f"- **{claim}: {verdict}.**{none}{alone} {reason}".rstrip())
    return out


def _setting(f: FactorRun) -> str:
    return f"`{f.setting}`" + ("" if f.protocol is None else f" ({f.protocol})")


def _verdict(before: Verdict, after: Verdict | None) -> str:
    return (
        "(unfinished)"
        if after is None
        else before
        if after == before
        else f"{before} → **{after}**"
    )


def _row(a: Ablation, f: FactorRun, r: AblationRow) -> str:
    change = "–"
    if r.change is not None:
        ci = r.change.ci95
        change = _signed(r.change.value) + ("" if ci is None else f" [{ci[0]:+.1f}, {ci[1]:+.1f}]")
    cells = [_verdict(a.baseline_verdicts[k], r.verdicts.get(k)) for k in a.claims]
    p = "–" if r.welch_p is None else f"{r.welch_p:.3f}"
    return (
        f"| {_setting(f)} | {r.group} | {r.finished}/{r.seeds} | {_signed(r.final_return)} "
        f"| {_signed(r.baseline_return)} | {change} | {p} "
        f"| {r.seeds_collapsed} of {r.finished} | " + " | ".join(cells) + " |"
    )
