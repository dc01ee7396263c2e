"""Job rows and their events: create, claim, finish, cancel, list, heartbeat, delete.

Every queued -> running transition goes through ``start_in``; sweeps' rows are read by
``app.queries.sweeps``.

Functions take the ``Database`` and return table objects or plain data; they know nothing
about HTTP.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError
from sqlalchemy import delete, func, update
from sqlalchemy.engine import CursorResult
from sqlmodel import Session, col, select

from app.db import Database, in_chunks
from app.models import (
    TERMINAL,
    Job,
    JobEvent,
    JobKind,
    JobStatus,
    MetricPoint,
    MetricRollup,
    MetricSeries,
    row_id,
)
from ilpo.summary import RunSummary


def now() -> float:
    return time.time()


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(job: Job, token: str | None) -> bool:
    if not token or not job.token_hash:
        return False
    return hmac.compare_digest(job.token_hash, hash_token(token))


# ----------------------------------------------------------------------------- jobs


def create_job(
    db: Database,
    kind: JobKind,
    config: dict[str, Any],
    *,
    name: str | None = None,
    env: str | None = None,
    method: str | None = None,
    external: bool = False,
    token_hash: str | None = None,
) -> Job:
    t = now()
    job = Job(
        kind=kind.value,
        name=name,
        status=JobStatus.running.value if external else JobStatus.queued.value,
        env=env,
        method=method,
        external=external,
        config=config,
        created_at=t,
        updated_at=t,
        started_at=t if external else None,
        last_heartbeat=t if external else None,
        token_hash=token_hash,
        executor="external" if external else None,
    )
    with db.write() as s:
        s.add(job)
        s.flush()  # where a database locked by another process makes us wait
        if external:
            # Heard from now, not before the wait: a run created after a 40 s lock must
            # not be found silent (and crashed) the moment it is committed.
            job.started_at = job.last_heartbeat = now()
        _add_event(s, row_id(job), "status", job.status, t)
    return job


def get_job(db: Database, job_id: int, kind: JobKind | None = None) -> Job | None:
    with db.read() as s:
        job = s.get(Job, job_id)
    if job is None or (kind is not None and job.kind != kind.value):
        return None
    return job


def list_jobs(
    db: Database,
    kind: JobKind,
    *,
    statuses: Sequence[str] = (),
    env: str | None = None,
    method: str | None = None,
    ids: Sequence[int] = (),
    limit: int = 50,
    offset: int = 0,
    newest_first: bool = True,
) -> tuple[list[Job], int]:
    where = [col(Job.kind) == kind.value]
    if ids:
        where.append(col(Job.id).in_(list(ids)))
    if statuses:
        where.append(col(Job.status).in_(list(statuses)))
    if env:
        where.append(col(Job.env) == env)
    if method:
        where.append(col(Job.method) == method)
    order = col(Job.id).desc() if newest_first else col(Job.id).asc()
    with db.read() as s:
        total = s.exec(select(func.count()).select_from(Job).where(*where)).one()
        items = s.exec(select(Job).where(*where).order_by(order).offset(offset).limit(limit)).all()
    return list(items), int(total)


def jobs_with_status(
    db: Database, status: JobStatus, *, external: bool | None = None, members: bool = True
) -> list[Job]:
    """Jobs of one status; ``members=False`` leaves out a sweep's members (their group's worker
    runs them: the supervisor, reading this every tick, would load and skip each one's row)."""
    stmt = select(Job).where(col(Job.status) == status.value)
    if external is not None:
        stmt = stmt.where(col(Job.external) == external)
    if not members:
        stmt = stmt.where(col(Job.group_id).is_(None))
    with db.read() as s:
        return list(s.exec(stmt.order_by(col(Job.id))).all())


def next_queued_of(db: Database, kinds: Sequence[str], limit: int) -> list[Job]:
    """Oldest queued jobs of some kinds (one lane: training, or analyses)."""
    with db.read() as s:
        stmt = (
            select(Job)
            .where(col(Job.status) == JobStatus.queued.value, col(Job.kind).in_(kinds))
            .where(col(Job.group_id).is_(None))  # a sweep's members start with their group
            .order_by(col(Job.id))
            .limit(limit)
        )
        return list(s.exec(stmt).all())


def count_status(db: Database) -> dict[str, int]:
    """Runs and analyses per status. A sweep's group job is not counted: its member runs are
    (a group and its members counted both read "8 running" with 2 workers)."""
    with db.read() as s:
        rows = s.exec(
            select(Job.status, func.count())
            .where(col(Job.kind) != JobKind.group.value)
            .group_by(col(Job.status))
        ).all()
    return {status: int(n) for status, n in rows}


def start_in(
    s: Session,
    job_id: int,
    token_hash: str,
    executor: str,
    t: float,
    worker_ref: str | None = None,
) -> bool:
    """queued -> running for one job inside the transaction ``s``, atomically (a cancel may
    have won the race): the one transition every start takes, a single job's claim and a
    group's members alike. What an earlier attempt left (heartbeat, reported status, error,
    log tail) is cleared, so that the supervisor judges this attempt on its own reports."""
    values: dict[str, Any] = {
        "status": JobStatus.running.value,
        "started_at": t,
        "updated_at": t,
        "last_heartbeat": None,  # set by the worker's first report
        "token_hash": token_hash,
        "executor": executor,
        "attempt": Job.attempt + 1,
        "result_status": None,
        "error": None,
        "log_tail": None,
    }
    if worker_ref is not None:
        values["worker_ref"] = worker_ref
    result = s.execute(
        update(Job)
        .where(col(Job.id) == job_id, col(Job.status) == JobStatus.queued.value)
        .values(**values)
    )
    # sqlmodel types Session.execute's result as a Result; an UPDATE's is a CursorResult
    assert isinstance(result, CursorResult)
    if result.rowcount != 1:
        return False
    _add_event(s, job_id, "status", JobStatus.running.value, t)
    return True


def claim_job(db: Database, job_id: int, token_hash: str, executor: str) -> Job | None:
    """queued -> running (``start_in``); None when the job is no longer queued."""
    with db.write() as s:
        if not start_in(s, job_id, token_hash, executor, now()):
            return None
        return s.get(Job, job_id)


def set_worker_ref(db: Database, job_id: int, ref: str) -> None:
    with db.write() as s:
        s.execute(update(Job).where(col(Job.id) == job_id).values(worker_ref=ref, updated_at=now()))


def finish_job(
    db: Database,
    job_id: int,
    status: JobStatus,
    *,
    error: str | None = None,
    log_tail: str | None = None,
    summary: dict[str, Any] | None = None,
    missing_points: int | None = None,
) -> Job | None:
    """Writes a final status (the supervisor's call; never the worker's)."""
    t = now()
    with db.write() as s:
        # FOR UPDATE: on PostgreSQL another writer (a second server) could finish it between
        # this read and the write; SQLite's write transaction locks the file anyway.
        job = s.get(Job, job_id, with_for_update=True)
        if job is None or job.status in TERMINAL:
            return job
        job.status = status.value
        job.finished_at = t
        job.updated_at = t
        if error is not None:
            job.error = error
        if log_tail is not None:
            job.log_tail = log_tail
        if summary is not None:
            job.summary = summary
            job.final_return = final_return(summary)
        if missing_points is not None:
            job.missing_points = missing_points
        s.add(job)
        message = status.value if not error else f"{status.value}: {error.splitlines()[0][:500]}"
        _add_event(s, job_id, "status", message, t)
        return job


def request_cancel(db: Database, job_id: int) -> Job | None:
    """queued -> cancelled at once; running -> cancel requested (the supervisor stops it)."""
    t = now()
    with db.write() as s:
        job = s.get(Job, job_id, with_for_update=True)
        if job is None:
            return None
        if job.status == JobStatus.queued.value:
            job.status = JobStatus.cancelled.value
            job.finished_at = t
            job.cancel_requested_at = t
            _add_event(s, job_id, "status", "cancelled before it started", t)
        elif job.status == JobStatus.running.value and job.cancel_requested_at is None:
            job.cancel_requested_at = t
            _add_event(s, job_id, "info", "cancel requested", t)
        job.updated_at = t
        s.add(job)
        return job


def delete_job(db: Database, job_id: int) -> None:
    """Removes a job and everything recorded about it (metrics, events)."""
    with db.write() as s:
        series_ids = list(
            s.exec(select(MetricSeries.id).where(col(MetricSeries.job_id) == job_id)).all()
        )
        for chunk in in_chunks(series_ids):
            s.execute(delete(MetricPoint).where(col(MetricPoint.series_id).in_(chunk)))
            s.execute(delete(MetricRollup).where(col(MetricRollup.series_id).in_(chunk)))
        s.execute(delete(MetricSeries).where(col(MetricSeries.job_id) == job_id))
        s.execute(delete(JobEvent).where(col(JobEvent.job_id) == job_id))
        s.execute(delete(Job).where(col(Job.id) == job_id))


def final_return(summary: dict[str, Any]) -> float | None:
    try:  # analyses store their headline here too: it is not a run summary
        return RunSummary.model_validate(summary).final_return
    except ValidationError:
        return None


# ----------------------------------------------------------------------------- events


def _add_event(s: Session, job_id: int, kind: str, message: str, t: float | None = None) -> None:
    s.add(JobEvent(job_id=job_id, time=t or now(), kind=kind, message=message))


def add_event(db: Database, job_id: int, kind: str, message: str) -> None:
    with db.write() as s:
        _add_event(s, job_id, kind, message)


def list_events(db: Database, job_id: int, after_id: int = 0, limit: int = 1000) -> list[JobEvent]:
    with db.read() as s:
        stmt = (
            select(JobEvent)
            .where(col(JobEvent.job_id) == job_id, col(JobEvent.id) > after_id)
            .order_by(col(JobEvent.id))
            .limit(limit)
        )
        return list(s.exec(stmt).all())


def set_labels(
    db: Database, job_id: int, *, name: str | None = None, tags: list[str] | None = None
) -> Job | None:
    """A job's display name and tags (None leaves that field as it is; "" clears the name)."""
    t = now()
    with db.write() as s:
        job = s.get(Job, job_id)
        if job is None:
            return None
        if name is not None:
            job.name = name or None
        if tags is not None:
            job.tags = tags
        job.updated_at = t
        s.add(job)
        return job
