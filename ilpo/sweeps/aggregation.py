"""A sweep's records and aggregates: what sweep.json and ``GET /api/sweeps/{id}`` hold.

This module owns the members' records (``MemberRecord``, built from a run's summary by
``member_record``), the statistics over seeds (``Stat``, ``Band``), the aggregates per group
(``GroupAggregate``) and the sweep's summary (``SweepSummary``, written as sweep.json), made by
``aggregate``: mean, std and 95% t-interval of the final return, the normalized score, the
number of seeds collapsed, and mean +- std curves of the return against environment steps and of
the unique latent actions per batch; and ``format_sweep``, its lines for a terminal.

The library's: the service builds the same records from its database.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ModelWrapValidatorHandler, model_validator

from ilpo.stats import STATS_VERSION, Comparison, SeedStats, compare, seed_stats
from ilpo.summary import CollapseVerdict, RunSummary, normalized_score
from ilpo.sweeps.config import Group, SweepConfig

SWEEP_VERSION = 2
"""2: the groups' seed-level statistics (``GroupAggregate.returns`` / ``scores``) and the
pairwise ``SweepSummary.comparisons``; a version-1 file gains them from its members on reading."""
CURVE_POINTS = 200
"""Most points a member's unique-latents curve keeps in sweep.json (bucket means)."""


# ----------------------------------------------------------------------------- records

MemberStatus = Literal[
    "pending", "queued", "running", "succeeded", "stopped", "failed", "cancelled", "crashed"
]


class Curve(BaseModel):
    model_config = ConfigDict(frozen=True)

    steps: list[int] = []
    values: list[float] = []


class UniqueLatents(BaseModel):
    """The member's unique latent actions per batch (Fig. 1b), summarised and downsampled."""

    model_config = ConfigDict(frozen=True)

    points: int
    """Logged points (each the mean over ``log_every`` batches)."""
    mean: float | None = None
    final: float | None = None
    min: float | None = None
    curve: Curve = Curve()
    """At most ``CURVE_POINTS`` bucket means against the latent learning step."""


class MemberRecord(BaseModel):
    """One seed of one group: its outcome as sweep.json and ``GET /api/sweeps/{id}`` show it."""

    model_config = ConfigDict(frozen=True)

    group: str
    method: str
    expert: str
    """The expert's label (deterministic, noisy, noisy0.3)."""
    seed: int
    status: MemberStatus
    run_id: int | None = None
    """The service's run of this member (None for ``ilpo sweep``)."""
    error: str | None = None
    latents: int | None = None
    final_return: float | None = None
    """Mean over every remapping's final episodes."""
    final_returns: list[float] = []
    """One final return per remapping of the latent policy (``remaps`` of them)."""
    expert_return: float | None = None
    random_return: float | None = None
    normalized_score: float | None = None
    collapse: CollapseVerdict | None = None
    unique_latents: UniqueLatents | None = None
    return_curve: Curve = Curve()
    """Return against environment steps of remapping (mean over the remappings)."""


class Stat(BaseModel):
    """Mean, sample std and the 95% t-interval of the mean over seeds."""

    model_config = ConfigDict(frozen=True)

    n: int
    mean: float
    std: float | None = None
    """Sample standard deviation (ddof 1); None for one seed."""
    ci95: tuple[float, float] | None = None
    """mean +- t(0.975, n-1) * std / sqrt(n); None for one seed."""


class Band(BaseModel):
    """Mean +- std across seeds at each step (``n``: seeds with a value there)."""

    model_config = ConfigDict(frozen=True)

    steps: list[int] = []
    mean: list[float] = []
    std: list[float] = []
    n: list[int] = []


class GroupAggregate(BaseModel):
    model_config = ConfigDict(frozen=True)

    group: str
    method: str
    expert: str
    expert_kind: str
    noise: float
    latents: list[int]
    """The distinct |Z| of its finished members (one value unless 'auto' chose differently)."""
    seeds: int
    finished: int
    """Members that succeeded (the statistics are over them)."""
    final_return: Stat | None = None
    expert_return: float | None = None
    """Mean of the members' expert references (the demonstrator's return)."""
    random_return: float | None = None
    normalized_score: float | None = None
    """(mean final return - random) / (expert - random)."""
    seeds_collapsed: int = 0
    """Finished members whose latent policy was still collapsed at the end."""
    return_curve: Band = Band()
    unique_latents: Band = Band()
    returns: SeedStats | None = None
    """The finished seeds' final returns: each seed's value, and the mean, median and IQM with
    their 95 % stratified bootstrap intervals (``ilpo.stats``)."""
    scores: SeedStats | None = None
    """The same of the seeds' normalized scores (each against its own expert and random)."""


SweepStatus = Literal["queued", "running", "succeeded", "failed", "cancelled", "crashed"]


class SweepSummary(BaseModel):
    """``sweep.json``: every member and the aggregates per (method, expert, |Z|)."""

    model_config = ConfigDict(frozen=True)

    version: int = SWEEP_VERSION
    status: SweepStatus
    config: SweepConfig
    members: list[MemberRecord]
    groups: list[GroupAggregate]
    comparisons: list[Comparison] = []
    """Every pair of groups with a finished seed (``a`` before ``b`` in the groups' order): the
    difference of mean final returns, Welch's test and P(a > b), with intervals."""
    stats_version: int = STATS_VERSION
    """Version of ``ilpo.stats``'s definitions behind ``returns``, ``scores``, ``comparisons``."""
    updated_at: float = Field(default_factory=time.time)

    @model_validator(mode="wrap")
    @classmethod
    def _upgrade(cls, data: Any, handler: ModelWrapValidatorHandler[SweepSummary]) -> SweepSummary:
        # A version-1 sweep.json (the committed results) has no seed-level statistics: they
        # come from its members, the rest of the file is kept as it was written.
        summary = handler(data)
        if summary.version >= 2:
            return summary
        by_group: dict[str, list[MemberRecord]] = {}
        for m in summary.members:
            by_group.setdefault(m.group, []).append(m)
        groups = [
            g.model_copy(update=seed_level(by_group.get(g.group, []))) for g in summary.groups
        ]
        return summary.model_copy(
            update={
                "version": SWEEP_VERSION,
                "groups": groups,
                "comparisons": comparisons(groups),
                "stats_version": STATS_VERSION,
            }
        )


# ----------------------------------------------------------------------------- statistics


def t_quantile(n: int, q: float = 0.975) -> float:
    from scipy.stats import t

    return float(t.ppf(q, n - 1))


def stat(values: Sequence[float]) -> Stat | None:
    xs = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not xs:
        return None
    n, mean = len(xs), float(np.mean(xs))
    if n == 1:
        return Stat(n=1, mean=mean)
    std = float(np.std(xs, ddof=1))
    half = t_quantile(n) * std / math.sqrt(n)
    return Stat(n=n, mean=mean, std=std, ci95=(mean - half, mean + half))


def band(curves: Iterable[Curve]) -> Band:
    """Mean +- std over the curves at every step any of them has (no interpolation: members
    of a group log at the same steps)."""
    at: dict[int, list[float]] = {}
    for curve in curves:
        for step, value in zip(curve.steps, curve.values, strict=True):
            if value is not None and math.isfinite(value):
                at.setdefault(int(step), []).append(float(value))
    steps = sorted(at)
    return Band(
        steps=steps,
        mean=[float(np.mean(at[s])) for s in steps],
        std=[float(np.std(at[s], ddof=1)) if len(at[s]) > 1 else 0.0 for s in steps],
        n=[len(at[s]) for s in steps],
    )


def downsample(points: Sequence[tuple[int, float]], limit: int = CURVE_POINTS) -> Curve:
    """At most ``limit`` bucket means of consecutive points (each at its bucket's last step)."""
    points = [(int(s), float(v)) for s, v in points if v is not None]
    if len(points) <= limit:
        return Curve(steps=[s for s, _ in points], values=[v for _, v in points])
    size = math.ceil(len(points) / limit)
    steps, values = [], []
    for start in range(0, len(points), size):
        chunk = points[start : start + size]
        steps.append(chunk[-1][0])
        values.append(float(np.mean([v for _, v in chunk])))
    return Curve(steps=steps, values=values)


def unique_latents_of(points: Sequence[tuple[int, float]]) -> UniqueLatents:
    values = [float(v) for _, v in points if v is not None]
    if not values:
        return UniqueLatents(points=0)
    return UniqueLatents(
        points=len(values),
        mean=float(np.mean(values)),
        final=values[-1],
        min=min(values),
        curve=downsample(points),
    )


def member_record(
    group: Group,
    seed: int,
    status: MemberStatus,
    summary: RunSummary | None = None,
    unique: Sequence[tuple[int, float]] = (),
    *,
    run_id: int | None = None,
    error: str | None = None,
) -> MemberRecord:
    """A member's record from its RunSummary and its ``latent/unique_latents`` points."""
    s = summary or RunSummary()
    per_remap = [r.final_return for r in s.remap_runs or []]
    if not per_remap and s.final_return is not None:
        per_remap = [s.final_return]
    curve = s.return_curve or []
    return MemberRecord(
        group=group.key,
        method=group.method,
        expert=group.expert.label,
        seed=seed,
        status=status,
        run_id=run_id,
        error=error,
        latents=s.latents,
        final_return=s.final_return,
        final_returns=per_remap,
        expert_return=s.expert_return,
        random_return=s.random_return,
        normalized_score=s.normalized_score,
        collapse=s.collapse,
        unique_latents=unique_latents_of(unique) if summary is not None or unique else None,
        return_curve=Curve(steps=[p.step for p in curve], values=[p.value for p in curve]),
    )


def _mean(values: Iterable[float | None]) -> float | None:
    xs = [v for v in values if v is not None]
    return float(np.mean(xs)) if xs else None


def seed_level(members: Sequence[MemberRecord]) -> dict[str, SeedStats | None]:
    """``returns`` and ``scores`` of a group from its members (the finished ones count)."""
    done = [m for m in members if m.status == "succeeded" and m.final_return is not None]
    return {
        "returns": seed_stats([m.final_return for m in done]),
        "scores": seed_stats([m.normalized_score for m in done]),
    }


def comparisons(groups: Sequence[GroupAggregate]) -> list[Comparison]:
    """Every pair of groups with finished seeds, in the groups' order."""
    out = []
    for i, a in enumerate(groups):
        for b in groups[i + 1 :]:
            if a.returns is None or b.returns is None:
                continue
            c = compare(a.group, a.returns.values, b.group, b.returns.values)
            if c is not None:
                out.append(c)
    return out


def aggregate_group(group: Group, members: Sequence[MemberRecord]) -> GroupAggregate:
    done = [m for m in members if m.status == "succeeded"]
    final = stat([m.final_return for m in done if m.final_return is not None])
    expert, random = _mean(m.expert_return for m in done), _mean(m.random_return for m in done)
    return GroupAggregate(
        group=group.key,
        method=group.method,
        expert=group.expert.label,
        expert_kind=group.expert.kind,
        noise=group.expert.noise,
        latents=sorted({m.latents for m in done if m.latents is not None}),
        seeds=len(members),
        finished=len(done),
        final_return=final,
        expert_return=expert,
        random_return=random,
        normalized_score=normalized_score(final.mean if final else None, expert, random),
        seeds_collapsed=sum(1 for m in done if m.collapse is not None and m.collapse.collapsed),
        # Live curves come from every member that has points, finished or not.
        return_curve=band(m.return_curve for m in members if m.return_curve.steps),
        unique_latents=band(m.unique_latents.curve for m in members if m.unique_latents),
        **seed_level(done),
    )


def sweep_status(statuses: Iterable[str]) -> SweepStatus:
    """running while any member runs (or some are done and others wait); queued while all
    wait; else succeeded, or why not: cancelled (also: members never run), crashed, failed."""
    s = list(statuses)
    if "running" in s or ("queued" in s and any(x != "queued" for x in s if x != "pending")):
        return "running"
    if s and all(x == "queued" for x in s):
        return "queued"
    if all(x == "succeeded" for x in s):
        return "succeeded"
    if any(x in ("cancelled", "stopped", "pending") for x in s):
        return "cancelled"
    if "crashed" in s:
        return "crashed"
    return "failed"


def aggregate(
    config: SweepConfig, members: Sequence[MemberRecord], status: SweepStatus | None = None
) -> SweepSummary:
    """The sweep's summary from its members' records (in any order)."""
    by_group: dict[str, list[MemberRecord]] = {}
    for m in members:
        by_group.setdefault(m.group, []).append(m)
    aggregates = []
    ordered: list[MemberRecord] = []
    for group in config.groups():
        mine = sorted(by_group.get(group.key, []), key=lambda m: m.seed)
        ordered.extend(mine)
        aggregates.append(aggregate_group(group, mine))
    return SweepSummary(
        status=status or sweep_status(m.status for m in ordered),
        config=config,
        members=ordered,
        groups=aggregates,
        comparisons=comparisons(aggregates),
    )


def finished_only(summary: SweepSummary) -> SweepSummary:
    """The summary with the curves of finished members only: a report's view, which must not
    depend on the partial runs (and uncommitted files) of a sweep still going on."""
    members = [
        m
        if m.status == "succeeded"
        else m.model_copy(update={"unique_latents": None, "return_curve": Curve()})
        for m in summary.members
    ]
    return aggregate(summary.config, members, summary.status)


def format_sweep(summary: SweepSummary) -> str:
    """One line per group for a terminal."""
    lines = [f"sweep {summary.config.env}: {summary.status}"]
    for g in summary.groups:
        f = g.final_return
        text = "no finished seed" if f is None else f"return {f.mean:.1f}"
        if f is not None and f.std is not None and f.ci95 is not None:
            text += f" +- {f.std:.1f} (95% CI {f.ci95[0]:.1f} .. {f.ci95[1]:.1f})"
        iqm = g.returns.iqm if g.returns is not None else None
        if iqm is not None and iqm.ci95 is not None:
            text += f", IQM {iqm.value:.1f} [{iqm.ci95[0]:.1f}, {iqm.ci95[1]:.1f}]"
        score = "" if g.normalized_score is None else f", normalized {g.normalized_score:.2f}"
        lines.append(
            f"{g.group:<28} {g.finished}/{g.seeds} seeds  {text}{score}, "
            f"{g.seeds_collapsed} of {g.finished} collapsed"
        )
    return "\n".join(lines)
