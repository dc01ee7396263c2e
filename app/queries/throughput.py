"""The measured throughput of finished runs: what ``app.estimate`` predicts from.

``measured`` reads the newest succeeded runs of an environment (not external ones: their
timings are the caller's) as ``app.estimate.Measured`` records: one per single run, one per
sweep group (its members share the group's ``timings``; ``ensemble_size`` says how many were
trained together), with whether it recorded its dataset (its ``recorded N transitions``
event) and its overhead, the job's wall time outside the timed phases.
"""

from __future__ import annotations

import threading
from typing import Any

from sqlalchemy import func
from sqlmodel import col, select

from app.db import Database, in_chunks
from app.estimate import HISTORY_LIMIT, TIMED, Budget, Engine, Measured
from app.models import Job, JobEvent, JobKind, JobStatus

RECORDED_PREFIX = "recorded "
"""The pipeline's event when it recorded its dataset (``ilpo.running.pipeline``)."""


def _recorded(db: Database, ids: list[int]) -> set[int]:
    out: set[int] = set()
    with db.read() as s:
        for chunk in in_chunks(ids):
            stmt = select(JobEvent.job_id).where(
                col(JobEvent.job_id).in_(chunk),
                col(JobEvent.kind) == "info",
                col(JobEvent.message).startswith(RECORDED_PREFIX),
            )
            out.update(int(i) for i in s.exec(stmt).all())
    return out


def _record(job: Job, members: list[Job], recorded: bool) -> Measured | None:
    summary: dict[str, Any] = job.summary or {}
    timings = summary.get("timings") or {}
    if summary.get("status") != "succeeded" or not timings:
        return None
    seconds = {k: float(v) for k, v in timings.items() if k in TIMED}
    size = (summary.get("dataset") or {}).get("size")
    ensemble = summary.get("ensemble_size")
    engine: Engine = "batched" if ensemble else "single"
    total = float(timings.get("total", sum(seconds.values())))
    # the worker's wall time outside the phases (start, saving); a pixel group's member
    # shares its group's clock, so only its own total counts there
    wall = None
    timed = job.started_at is not None and job.finished_at is not None
    if timed and (ensemble or not job.group_id):
        assert job.started_at is not None and job.finished_at is not None
        wall = job.finished_at - job.started_at
    outside = (wall if wall is not None and wall >= total else total) - sum(seconds.values())
    seconds["overhead"] = max(outside, 1e-3)
    try:
        budget = Budget.of(job.config, int(size) if size else None)
    except (TypeError, ValueError):
        return None
    return Measured(
        env=str(job.env),
        method=str(job.method),
        engine=engine,
        members=int(ensemble or 1),
        budget=budget,
        recorded=recorded,
        seconds=seconds,
        run_ids=tuple(int(m.id) for m in members if m.id is not None),
    )


_cache: dict[tuple[str, str, int], tuple[tuple[Any, ...], list[Measured]]] = {}
_cache_lock = threading.Lock()


def _finished(env: str) -> list[Any]:
    return [
        col(Job.kind) == JobKind.run.value,
        col(Job.env) == env,
        col(Job.status) == JobStatus.succeeded.value,
        col(Job.external).is_(False),
    ]


def measured(db: Database, env: str, limit: int = HISTORY_LIMIT) -> list[Measured]:
    """The finished runs of ``env`` as measured jobs, newest first. Cached until a run of
    ``env`` finishes or is deleted (the forms ask again at every edit; summaries are large)."""
    with db.read() as s:
        version = tuple(
            s.exec(
                select(func.count(col(Job.id)), func.max(col(Job.id)), func.max(Job.finished_at))
                .where(*_finished(env))
            ).one()
        )  # fmt: skip
    key = (db.url, env, limit)
    with _cache_lock:
        hit = _cache.get(key)
    if hit is not None and hit[0] == version:
        return hit[1]
    out = _read(db, env, limit)
    with _cache_lock:
        _cache[key] = (version, out)
    return out


def _read(db: Database, env: str, limit: int) -> list[Measured]:
    with db.read() as s:
        stmt = select(Job).where(*_finished(env)).order_by(col(Job.id).desc()).limit(limit)
        jobs = list(s.exec(stmt).all())
    recorded = _recorded(db, [int(j.id) for j in jobs if j.id is not None])
    # a group's members share one measurement: keep one record per (group, timings)
    groups: dict[tuple[int, str], list[Job]] = {}
    singles: list[Job] = []
    for job in jobs:
        ensemble = (job.summary or {}).get("ensemble_size")
        if job.group_id is not None and ensemble:
            key = (job.group_id, repr((job.summary or {}).get("timings")))
            groups.setdefault(key, []).append(job)
        else:
            singles.append(job)
    out: list[Measured] = []
    for members in groups.values():
        record = _record(members[0], members, any(int(m.id or 0) in recorded for m in members))
        if record is not None:
            out.append(record)
    for job in singles:
        record = _record(job, [job], int(job.id or 0) in recorded)
        if record is not None:
            out.append(record)
    return out


def active_jobs(db: Database) -> int:
    """Training jobs queued or running now (runs and groups; a group's members not again)."""
    with db.read() as s:
        stmt = select(Job.kind, Job.group_id).where(
            col(Job.status).in_([JobStatus.queued.value, JobStatus.running.value]),
            col(Job.kind).in_([JobKind.run.value, JobKind.group.value]),
            col(Job.external).is_(False),
        )
        rows = s.exec(stmt).all()
    return sum(1 for kind, group in rows if kind == JobKind.group.value or group is None)
