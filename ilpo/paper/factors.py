"""The factor ablation's rows computed from the sweeps (``ilpo.paper.ablation`` is the data
and its Markdown; this module judges the claims, which the report must not import)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ilpo.paper.ablation import Ablation, AblationRow, FactorRun
from ilpo.paper.checks import Verdict
from ilpo.paper.claims import CLAIMS, PROTOCOLS, Evidence, env_slug, env_sweep, judge
from ilpo.paper.report import ClaimResult
from ilpo.paper.variants import TABLE_ENVS, TableVariant, as_likely_rows, changed_envs
from ilpo.stats import compare
from ilpo.sweeps.aggregation import GroupAggregate, SweepSummary
from ilpo.sweeps.config import SweepConfig


def _complete(g: GroupAggregate | AblationRow) -> bool:
    """Every planned seed of the group finished (a group of no seeds is not done)."""
    return g.finished == g.seeds > 0


def sweep_complete(s: SweepSummary) -> bool:
    """Every group of the sweep finished all its planned seeds."""
    return bool(s.groups) and all(_complete(g) for g in s.groups)


def _values(g: GroupAggregate) -> list[float]:
    return [] if g.returns is None else list(g.returns.values)


def judged(
    env: str,
    baseline: SweepSummary,
    claims: Sequence[str],
    replace: Sequence[GroupAggregate] = (),
) -> dict[str, ClaimResult]:
    """The claims judged on the baseline, with the groups of ``replace`` in place of its
    groups of the same method and expert kind."""
    new = {(g.method, g.expert_kind): g for g in replace}
    groups = [new.get((g.method, g.expert_kind), g) for g in baseline.groups]
    evidence = Evidence({env: baseline.model_copy(update={"groups": groups})})
    return {c.id: judge(c, evidence) for c in CLAIMS if c.id in claims}


def _verdicts(results: dict[str, ClaimResult]) -> dict[str, Verdict]:
    return {k: r.verdict for k, r in results.items()}


def ablation(
    env: str,
    baseline: SweepSummary,
    baseline_label: str,
    screening: str,
    claims: Sequence[str],
    factors: Sequence[FactorRun],
    favoured: str | None = None,
) -> Ablation:
    rows = []
    out = []
    for factor in factors:
        groups = [] if factor.sweep is None else factor.sweep.groups
        planned = [] if factor.sweep is None else [g.key for g in factor.sweep.config.groups()]
        complete = {g.group for g in groups if _complete(g)}
        whole = len(planned) > 1 and complete.issuperset(planned)
        results = judged(env, baseline, claims, groups) if whole else {}
        out.append(
            factor.model_copy(
                update={
                    "sweep": None,
                    "verdicts": _verdicts(results),
                    "reasons": {k: r.reason for k, r in results.items()},
                }
            )
        )
        for g in groups:
            base = next(
                (
                    b
                    for b in baseline.groups
                    if (b.method, b.expert_kind) == (g.method, g.expert_kind)
                ),
                None,
            )
            c = None if base is None else compare(g.group, _values(g), base.group, _values(base))
            done = _complete(g)
            rows.append(
                AblationRow(
                    factor=factor.name,
                    setting=factor.setting,
                    group=g.group,
                    finished=g.finished,
                    seeds=g.seeds,
                    final_return=None if g.final_return is None else g.final_return.mean,
                    baseline_return=(
                        None
                        if base is None or base.final_return is None
                        else base.final_return.mean
                    ),
                    change=None if c is None else c.difference,
                    welch_p=None if c is None or c.welch is None else c.welch.p,
                    seeds_collapsed=g.seeds_collapsed,
                    verdicts=_verdicts(judged(env, baseline, claims, [g])) if done else {},
                )
            )
    return Ablation(
        as_likely_run=as_likely_run(claims, out, rows, favoured),
        as_likely_reasons=next((f.reasons for f in out if f.name == favoured and f.verdicts), {}),
        env=env,
        baseline=baseline_label,
        screening=screening,
        claims=list(claims),
        baseline_verdicts=_verdicts(judged(env, baseline, claims)),
        factors=out,
        rows=rows,
        favoured=favoured,
    )


def as_likely_run(
    claims: Sequence[str],
    factors: Sequence[FactorRun],
    rows: Sequence[AblationRow],
    favoured: str | None,
) -> dict[str, str]:
    """Each claim "as most likely run": the favoured setup's verdict once all its groups
    finished, how far it got before (none: the ablation has no favoured setup)."""
    factor = next((f for f in factors if f.name == favoured), None)
    if factor is None:
        return {}
    mine = [r for r in rows if r.factor == factor.name]
    done = sum(_complete(r) for r in mine)
    waiting = f"running ({done} of {len(mine)} groups)" if mine else "not run yet"
    return {c: factor.verdicts.get(c, waiting) for c in claims}


LIKELY_DIR = "fidelity"
"""Where, under the results root, the likely sweeps (``likely_sweep``) live."""


def likely_sweep(env: str) -> SweepConfig:
    """``env``'s paper-protocol sweep in the expert's observation space: the favoured setup
    for a changed environment (``changed_envs``) that the MountainCar ablation does not run
    (C7's Acrobot, C10's stochastic MountainCar). Only the observation space differs from
    the sweep as written; the noisy expert's level does not apply (both claims read the
    deterministic expert's data)."""
    config = env_sweep(env, PROTOCOLS["paper"])
    return config.model_copy(
        update={
            "name": f"as most likely run: {env}",
            "run": {**config.run, "observation": "expert"},
        }
    )


def likely_dir(results: Path, env: str) -> Path:
    return results / LIKELY_DIR / f"favoured-{env_slug(env)}"


def likely_claims(
    a: Ablation,
    written: Sequence[ClaimResult],
    tables: Sequence[TableVariant],
    sweeps: Mapping[str, SweepSummary] | None = None,
) -> Ablation:
    """``a`` with every other claim as most likely run. The favoured setup differs from the
    paper as written only in the environments whose expert normalised what it saw
    (``changed_envs``): an analysis claim is judged on the favoured setup's analysis rows
    (``as_likely_rows``); a claim on sweeps of other environments is as written; one on
    sweeps of a changed environment is judged on ``sweeps`` (``likely_sweep`` of each such
    environment, by environment) once every member finished, and is "not run" before."""
    sweeps = sweeps or {}
    f = next((f for f in a.factors if f.name == a.favoured), None)
    if f is None:
        return a
    envs = changed_envs(TABLE_ENVS)
    likely_tables = as_likely_rows(tables, envs)
    verdicts = dict(a.as_likely_run)
    # from the favoured factor itself: an ablation.json written before the field existed
    # has no as_likely_reasons
    reasons = {c: r for c, r in f.reasons.items() if c in verdicts}
    for result in written:
        if result.id in verdicts:
            continue
        claim = next(c for c in CLAIMS if c.id == result.id)
        needs = sorted({n.env for n in claim.needs})
        changed = changed_envs(needs)
        if changed:
            have = [sweeps[e] for e in changed if e in sweeps]
            done = sum(g.finished for s in have for g in s.groups)
            planned = sum(g.seeds for s in have for g in s.groups)
            if len(have) == len(changed) and all(sweep_complete(s) for s in have):
                here = judge(claim, Evidence({e: sweeps[e] for e in changed}, likely_tables))
                verdicts[claim.id] = here.verdict
                reasons[claim.id] = (
                    f"{', '.join(changed)} in the expert's observation space (paper protocol"
                    f"{'; its analysis too' if claim.analysis else ''}): {here.reason}"
                )
            else:
                verdicts[claim.id] = "not run"
                ran = f", {done} of {planned} members finished" if planned else " (not run yet)"
                reasons[claim.id] = (
                    f"needs sweeps of {', '.join(changed)} in the expert's observation space"
                    f"{ran}: `python experiments/fidelity.py --likely {claim.id}`"
                )
        elif claim.analysis:
            judged_here = judge(claim, Evidence({}, likely_tables))
            verdicts[claim.id] = judged_here.verdict
            reasons[claim.id] = (
                f"{', '.join(envs)} analysed in the expert's observation space (the noisy "
                f"expert at the paper's noisy return): {judged_here.reason}"
            )
        else:
            verdicts[claim.id] = result.verdict
            reasons[claim.id] = (
                f"as written: the setup changes nothing in {', '.join(needs)} (its expert saw "
                "raw observations)"
            )
    order = [c.id for c in CLAIMS]
    return a.model_copy(
        update={
            "as_likely_run": {c: verdicts[c] for c in order if c in verdicts},
            "as_likely_reasons": {c: reasons[c] for c in order if c in reasons},
        }
    )
