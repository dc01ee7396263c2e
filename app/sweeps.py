"""Sweeps in the service: create, view, cancel, resume, delete (their rows are read by
``app.queries.sweeps``; a group starts and ends in the supervisor, as every job does).

A sweep (``ilpo.sweeps.runner.SweepConfig``) is one ``sweep`` row, one *group job* per (method,
expert, |Z|) and one ordinary run per member, tagged with ``job.sweep_id`` and its group's
``job.group_id``. The supervisor starts a group job like any job (``WorkerSpec`` kind
``group``); its worker trains every member with ``ilpo.running.group.run_group`` and reports each
through that member run's own ingest endpoint, so a member has its metrics, events and
downloads like any run. The group's end settles every member's status.

Resume creates new member runs (and group jobs) for the members that did not succeed; the
sweep's member for (group, seed) is its newest run. The queue check and every row of a sweep
are written in one transaction: a sweep that does not fit is refused and nothing is created.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, cast

from pydantic import BaseModel
from sqlalchemy import func
from sqlmodel import Session, col, select

from app.models import ACTIVE, Job, JobKind, JobStatus, Page, Sweep, row_id
from app.queries import jobs as job_queries
from app.queries import metric_reads
from app.queries.sweeps import jobs_of
from ilpo.stats import STATS_VERSION, Comparison
from ilpo.summary import RunSummary
from ilpo.sweeps.runner import (
    CURVE_POINTS,
    GroupAggregate,
    MemberRecord,
    MemberStatus,
    SweepConfig,
    SweepStatus,
    aggregate,
    member_record,
    sweep_status,
)

if TYPE_CHECKING:
    from app.service import Studio

UNIQUE_KEY = "latent/unique_latents"


class SweepCounts(BaseModel):
    """Members per status."""

    total: int = 0
    queued: int = 0
    running: int = 0
    succeeded: int = 0
    failed: int = 0
    cancelled: int = 0
    crashed: int = 0


class SweepListItem(BaseModel):
    id: int
    name: str | None
    env: str
    status: SweepStatus
    created_at: float
    updated_at: float
    counts: SweepCounts
    methods: list[str]
    experts: list[str]
    seeds: int
    remaps: int


class SweepPublic(SweepListItem):
    """A sweep with every member (its newest run per group and seed) and the aggregates."""

    config: SweepConfig
    members: list[MemberRecord]
    groups: list[GroupAggregate]
    """Per (method, expert, |Z|): final return mean, std, 95% CI, normalized score, seeds
    collapsed, mean +- std curves, and the seed-level ``returns`` / ``scores`` with mean,
    median and IQM and their bootstrap intervals (``ilpo.sweeps.runner.GroupAggregate``)."""
    comparisons: list[Comparison] = []
    """Every pair of groups with finished seeds: difference of means, Welch's test and
    P(a > b) with intervals (``ilpo.sweeps.aggregation.SweepSummary.comparisons``)."""
    stats_version: int = STATS_VERSION
    """Version of ``ilpo.stats``'s definitions behind the seed-level numbers."""
    group_jobs: list[int]
    """Ids of the sweep's group jobs, oldest first (a resume adds new ones)."""


class SweepCreate(SweepConfig):
    """``POST /api/sweeps``: a ``SweepConfig`` (see ``ilpo sweep``)."""


class QueueFull(Exception):
    """The sweep does not fit the queue (409); nothing was created."""


def current_members(config: SweepConfig, jobs: Iterable[Job]) -> dict[tuple[str, int], Job]:
    """(group key, seed) -> the newest member run (a resume's runs replace older ones)."""
    groups = {j.id: j.config.get("group") for j in jobs if j.kind == JobKind.group.value}
    out: dict[tuple[str, int], Job] = {}
    for job in jobs:
        if job.kind != JobKind.run.value or job.group_id not in groups:
            continue
        key = (str(groups[job.group_id]), int(job.config.get("seed", 0)))
        if key not in out or row_id(job) > row_id(out[key]):
            out[key] = job
    return out


def _counts(statuses: Iterable[str]) -> SweepCounts:
    counts = SweepCounts()
    for status in statuses:
        counts.total += 1
        if status in SweepCounts.model_fields:
            setattr(counts, status, getattr(counts, status) + 1)
    return counts


def _statuses(config: SweepConfig, members: dict[tuple[str, int], Job]) -> list[str]:
    # A member without a run (deleted) has not run: the sweep is then not complete.
    return [
        members[(g.key, seed)].status if (g.key, seed) in members else "pending"
        for g in config.groups()
        for seed in g.seeds
    ]


def _item(row: Sweep, config: SweepConfig, statuses: list[str]) -> dict[str, Any]:
    return dict(
        id=row.id,
        name=row.name,
        env=row.env,
        status=sweep_status(statuses),
        created_at=row.created_at,
        updated_at=row.updated_at,
        counts=_counts(statuses),
        methods=list(config.methods),
        experts=[e.label for e in config.experts],
        seeds=len(config.seed_list),
        remaps=config.remaps,
    )


def list_sweeps(db: Any, limit: int, offset: int) -> Page[SweepListItem]:
    with db.read() as s:
        total = s.exec(select(func.count()).select_from(Sweep)).one()
        rows = s.exec(
            select(Sweep).order_by(col(Sweep.id).desc()).offset(offset).limit(limit)
        ).all()
    items = []
    for row in rows:
        config = SweepConfig.model_validate(row.config)
        members = current_members(config, jobs_of(db, row.id))
        items.append(SweepListItem(**_item(row, config, _statuses(config, members))))
    return Page(items=items, total=int(total), limit=limit, offset=offset)


def _unique_points(db: Any, job: Job) -> list[tuple[int, float]]:
    series = metric_reads.select_series(db, row_id(job), [UNIQUE_KEY])
    if not series:
        return []
    data = metric_reads.read_series(db, row_id(series[0]), max_points=CURVE_POINTS)
    return [(s, v) for s, v in zip(data.steps, data.values, strict=True) if v is not None]


def view(db: Any, row: Sweep) -> SweepPublic:
    config = SweepConfig.model_validate(row.config)
    jobs = jobs_of(db, row_id(row))
    members = current_members(config, jobs)
    records = []
    for group in config.groups():
        for seed in group.seeds:
            job = members.get((group.key, seed))
            if job is None:
                records.append(member_record(group, seed, "pending"))
                continue
            summary = None
            if job.summary is not None:
                try:
                    summary = RunSummary.model_validate(job.summary)
                except ValueError:
                    summary = None
            records.append(
                member_record(
                    group,
                    seed,
                    cast(MemberStatus, job.status),  # a JobStatus value, stored as text
                    summary,
                    _unique_points(db, job),
                    run_id=job.id,
                    error=job.error.splitlines()[0] if job.error else None,
                )
            )
    aggregated = aggregate(config, records)
    return SweepPublic(
        **_item(row, config, [m.status for m in aggregated.members]),
        config=config,
        members=aggregated.members,
        groups=aggregated.groups,
        comparisons=aggregated.comparisons,
        stats_version=aggregated.stats_version,
        group_jobs=[row_id(j) for j in jobs if j.kind == JobKind.group.value],
    )


# ----------------------------------------------------------------------------- writes


def _queued(s: Session) -> int:
    stmt = (
        select(func.count())
        .select_from(Job)
        .where(col(Job.status) == JobStatus.queued.value, col(Job.kind) != JobKind.group.value)
    )
    return int(s.exec(stmt).one())


def _add_groups(
    s: Session,
    studio: Studio,
    sweep: Sweep,
    config: SweepConfig,
    todo: list[tuple[Any, list[int]]],
    label: str,
) -> list[Job]:
    """Inserts a group job and its member runs per (group, seeds); checks the queue first."""
    adding = sum(len(seeds) for _, seeds in todo)
    waiting = _queued(s)
    limit = studio.settings.max_queued
    if waiting + adding > limit:
        raise QueueFull(
            f"the sweep needs {adding} queued runs but the queue holds {waiting} of at most "
            f"{limit} (ILPO_STUDIO_MAX_QUEUED): nothing was created; wait for the queue to "
            "drain or ask for fewer seeds, methods or experts"
        )
    t = time.time()
    created: list[Job] = []
    for group, seeds in todo:
        run_config = group.config.model_dump(mode="json")
        gjob = Job(
            kind=JobKind.group.value, name=f"{label} · {group.key}",
            status=JobStatus.queued.value, env=config.env, method=group.method,
            config={"group": group.key, "run": run_config, "members": []},
            created_at=t, updated_at=t, sweep_id=sweep.id,
        )  # fmt: skip
        s.add(gjob)
        s.flush()
        job_queries._add_event(s, row_id(gjob), "status", "queued", t)
        ids = []
        for seed in seeds:
            member = Job(
                kind=JobKind.run.value, name=f"{label} · {group.key} · seed {seed}",
                status=JobStatus.queued.value, env=config.env, method=group.method,
                config=group.member_config(seed).model_dump(mode="json"),
                created_at=t, updated_at=t, sweep_id=sweep.id, group_id=gjob.id,
            )  # fmt: skip
            s.add(member)
            s.flush()
            job_queries._add_event(s, row_id(member), "status", "queued", t)
            ids.append(member.id)
            created.append(member)
        gjob.config = {**gjob.config, "members": ids}
        s.add(gjob)
        created.append(gjob)
    return created


def _announce(studio: Studio, jobs: list[Job]) -> None:
    for job in jobs:
        fresh = job_queries.get_job(studio.db, row_id(job))
        if fresh is not None:
            studio.publish_status(fresh)
    studio.supervisor.wake()


def create(studio: Studio, config: SweepConfig) -> Sweep:
    if config.run.get("dataset") is not None:
        path = studio.resolve_dataset(str(config.run["dataset"]))
        studio._check_dataset_fits(path, config.env)
        config = config.model_copy(update={"run": {**config.run, "dataset": str(path)}})
    t = time.time()
    with studio.db.write() as s:
        row = Sweep(
            name=config.name, env=config.env, config=config.model_dump(mode="json"),
            created_at=t, updated_at=t,
        )  # fmt: skip
        s.add(row)
        s.flush()
        label = config.name or f"sweep {row.id}"
        todo = [(g, g.seeds) for g in config.groups()]
        jobs = _add_groups(s, studio, row, config, todo, label)
    _announce(studio, jobs)
    return row


def cancel(studio: Studio, row: Sweep) -> int:
    """Cancels every queued and running group and member; returns how many were active."""
    active = [j for j in jobs_of(studio.db, row_id(row)) if j.status in ACTIVE]
    for job in active:
        updated = job_queries.request_cancel(studio.db, row_id(job))
        if updated is not None and updated.status == JobStatus.cancelled.value:
            studio.publish_status(updated)
    _touch(studio, row)
    studio.supervisor.wake()
    return len(active)


def resume(studio: Studio, row: Sweep) -> list[Job]:
    """New group jobs for the members that did not succeed; finished members are kept.

    The check (nothing active, something left) and the inserts are one transaction under
    the writer lock: of concurrent resumes one creates the runs, the others find them
    queued and are refused (409), never a second copy of every member."""
    from app.service import Conflict

    config = SweepConfig.model_validate(row.config)
    with studio.db.write() as s:
        stmt = select(Job).where(col(Job.sweep_id) == row.id).order_by(col(Job.id))
        jobs = list(s.exec(stmt).all())
        if any(j.status in ACTIVE for j in jobs):
            raise Conflict(f"sweep {row.id} is still running: cancel it or let it finish first")
        members = current_members(config, jobs)
        todo = []
        for group in config.groups():
            seeds = [
                seed
                for seed in group.seeds
                if (group.key, seed) not in members
                or members[(group.key, seed)].status != JobStatus.succeeded.value
            ]
            if seeds:
                todo.append((group, seeds))
        if not todo:
            raise Conflict(f"sweep {row.id} has nothing to resume: every member succeeded")
        created = _add_groups(s, studio, row, config, todo, row.name or f"sweep {row.id}")
        fresh = s.get(Sweep, row.id)
        if fresh is not None:
            fresh.updated_at = time.time()
            s.add(fresh)
    _announce(studio, created)
    return [j for j in created if j.kind == JobKind.run.value]


def delete(studio: Studio, row: Sweep) -> None:
    from app.service import Conflict

    jobs = jobs_of(studio.db, row_id(row))
    if any(j.status in ACTIVE for j in jobs):
        raise Conflict(f"sweep {row.id} is still running: cancel it first")
    for job in jobs:
        studio.delete(job)
    with studio.db.write() as s:
        fresh = s.get(Sweep, row.id)
        if fresh is not None:
            s.delete(fresh)


def _touch(studio: Studio, row: Sweep) -> None:
    with studio.db.write() as s:
        fresh = s.get(Sweep, row.id)
        if fresh is not None:
            fresh.updated_at = time.time()
            s.add(fresh)
