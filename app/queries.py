"""Every database query of the service, in one place.

Functions take the ``Database`` (or an open session) and return table objects or plain data;
they know nothing about HTTP. The hot paths (metric ingest and downsampled reads) use Core
statements and DBAPI ``executemany``; everything else is ordinary SQLModel.
"""

from __future__ import annotations

import fnmatch
import hashlib
import hmac
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import and_, delete, func, or_, text, update
from sqlmodel import Session, col, select

from app.db import Database, executemany, in_chunks
from app.models import (
    ACTIVE,
    LIVE_KEYS,
    TERMINAL,
    DatasetRecord,
    IngestBatch,
    Job,
    JobEvent,
    JobKind,
    JobStatus,
    LiveFlags,
    MetricPoint,
    MetricRollup,
    MetricSeries,
    SeriesData,
    SeriesInfo,
    live_flags,
)
from app.rollup import LEVELS, SeriesState, Unit, add_points, bucketize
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
        s.flush()
        _add_event(s, job.id, "status", job.status, t)  # type: ignore[arg-type]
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


def jobs_with_status(db: Database, status: JobStatus, *, external: bool | None = None) -> list[Job]:
    stmt = select(Job).where(col(Job.status) == status.value)
    if external is not None:
        stmt = stmt.where(col(Job.external) == external)
    with db.read() as s:
        return list(s.exec(stmt.order_by(col(Job.id))).all())


def count_status(db: Database) -> dict[str, int]:
    with db.read() as s:
        rows = s.exec(select(Job.status, func.count()).group_by(col(Job.status))).all()
    return {status: int(n) for status, n in rows}


def claim_job(db: Database, job_id: int, token_hash: str, executor: str) -> Job | None:
    """queued -> running, atomically (a cancel may have won the race)."""
    t = now()
    with db.write() as s:
        result = s.execute(
            update(Job)
            .where(col(Job.id) == job_id, col(Job.status) == JobStatus.queued.value)
            .values(
                status=JobStatus.running.value,
                started_at=t,
                updated_at=t,
                last_heartbeat=None,  # set by the worker's first report
                token_hash=token_hash,
                executor=executor,
                attempt=Job.attempt + 1,
                result_status=None,
                error=None,
                log_tail=None,
            )
        )
        if result.rowcount != 1:  # type: ignore[attr-defined]
            return None
        _add_event(s, job_id, "status", JobStatus.running.value, t)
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
) -> Job | None:
    """Writes a final status (the supervisor's call; never the worker's)."""
    t = now()
    with db.write() as s:
        job = s.get(Job, job_id)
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
            job.final_return = _final_return(summary)
        s.add(job)
        message = status.value if not error else f"{status.value}: {error.splitlines()[0][:500]}"
        _add_event(s, job_id, "status", message, t)
        return job


def request_cancel(db: Database, job_id: int) -> Job | None:
    """queued -> cancelled at once; running -> cancel requested (the supervisor stops it)."""
    t = now()
    with db.write() as s:
        job = s.get(Job, job_id)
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


def touch_heartbeat(db: Database, job_id: int, t: float) -> None:
    with db.write() as s:
        s.execute(update(Job).where(col(Job.id) == job_id).values(last_heartbeat=t, updated_at=t))


def store_result(db: Database, job_id: int, summary: dict[str, Any], result_status: str) -> None:
    with db.write() as s:
        s.execute(
            update(Job)
            .where(col(Job.id) == job_id)
            .values(
                summary=summary,
                result_status=result_status,
                final_return=_final_return(summary),
                updated_at=now(),
            )
        )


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


def _final_return(summary: dict[str, Any]) -> float | None:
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


# ----------------------------------------------------------------------------- ingest


class IngestRejected(Exception):
    def __init__(self, status_code: int, detail: str) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail


@dataclass
class IngestOutcome:
    job: Job
    accepted: int
    duplicate: bool
    series: dict[str, dict[str, list[Any]]]
    """key -> {"steps": [...], "values": [...]} of the points just stored (for SSE)."""
    events: list[dict[str, Any]]
    progress_changed: bool
    phase_changed: bool = False
    live: dict[str, float | bool | None] | None = None
    """The live flags known from the cached series summaries (``LIVE_KEYS`` held in memory
    only; None when neither is): for the all-jobs stream, at no database cost."""


_INSERT_POINT = "INSERT INTO metric_point (series_id, step, value) VALUES (?, ?, ?)"
_INSERT_ROLLUP = (
    "INSERT INTO metric_rollup (series_id, level, block, n, step_lo, step_hi, last, vmin, vmax) "
    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
_UPDATE_ROLLUP = (
    "UPDATE metric_rollup SET n = ?, step_lo = ?, step_hi = ?, last = ?, vmin = ?, vmax = ? "
    "WHERE series_id = ? AND level = ? AND block = ?"
)
_UPDATE_SERIES = (
    "UPDATE metric_series SET n = ?, first_step = ?, last_step = ?, last_value = ?, vmin = ?, "
    "vmax = ? WHERE id = ?"
)


class MetricWriter:
    """Ingests batches. Caches each series' rollup tails: the server is the only writer."""

    def __init__(self, db: Database, max_series_per_job: int = 10_000) -> None:
        self.db = db
        self.max_series_per_job = max_series_per_job
        self._cache: dict[tuple[int, str], SeriesState] = {}
        self._lock = threading.Lock()

    def forget(self, job_id: int) -> None:
        with self._lock:
            for key in [k for k in self._cache if k[0] == job_id]:
                del self._cache[key]

    def _state(self, s: Session, job_id: int, key: str) -> SeriesState:
        cached = self._cache.get((job_id, key))
        if cached is not None:
            return cached
        row = s.exec(
            select(MetricSeries).where(
                col(MetricSeries.job_id) == job_id, col(MetricSeries.key) == key
            )
        ).first()
        if row is None:
            count = s.exec(
                select(func.count())
                .select_from(MetricSeries)
                .where(col(MetricSeries.job_id) == job_id)
            ).one()
            if count >= self.max_series_per_job:
                raise IngestRejected(
                    422, f"a job may have at most {self.max_series_per_job} series"
                )
            row = MetricSeries(job_id=job_id, key=key)
            s.add(row)
            s.flush()
            state = SeriesState(id=row.id)  # type: ignore[arg-type]
        else:
            state = SeriesState(
                id=row.id,  # type: ignore[arg-type]
                n=row.n,
                first_step=row.first_step,
                last_step=row.last_step,
                last_value=row.last_value,
                vmin=row.vmin,
                vmax=row.vmax,
            )
            if row.n:
                last = row.n - 1
                wanted = [
                    and_(
                        col(MetricRollup.level) == lvl, col(MetricRollup.block) == last >> (4 * lvl)
                    )
                    for lvl in range(1, LEVELS + 1)
                ]
                tails = s.exec(
                    select(MetricRollup).where(col(MetricRollup.series_id) == row.id, or_(*wanted))
                ).all()
                for t in tails:
                    state.tails[t.level] = (
                        t.block,
                        [t.n, t.step_lo, t.step_hi, t.last, t.vmin, t.vmax],
                    )
        self._cache[(job_id, key)] = state
        return state

    def ingest(self, job_id: int, batch: IngestBatch) -> IngestOutcome:
        """Stores a batch the caller has authorised (the route's ``authorised_job``)."""
        t = now()
        with self._lock, self.db.write() as s:
            job = s.get(Job, job_id)
            if job is None:
                raise IngestRejected(404, f"job {job_id} not found")
            if job.status != JobStatus.running.value:
                raise IngestRejected(409, f"job {job_id} is {job.status}: not accepting data")
            if batch.seq is not None and batch.seq <= job.ingest_seq:
                job.last_heartbeat = t
                s.add(job)
                return IngestOutcome(job, 0, True, {}, [], False)
            if batch.result is not None and job.kind == JobKind.run.value:
                try:  # a run's result is a RunSummary, whoever trained it
                    RunSummary.model_validate(batch.result)
                except ValidationError as exc:
                    raise IngestRejected(422, f"result is not a run summary: {exc}") from exc

            touched: list[tuple[int, str]] = []
            try:
                series, accepted = self._store_points(s, job_id, batch, touched)
            except BaseException:
                for k in touched:  # the transaction rolls back: so must the cache
                    self._cache.pop(k, None)
                raise

            events = []
            for ev in batch.events:
                et = ev.time if ev.time is not None else t
                s.add(JobEvent(job_id=job_id, time=et, kind=ev.kind, message=ev.message))
                events.append({"time": et, "kind": ev.kind, "message": ev.message})
            progress_changed = phase_changed = False
            if batch.progress is not None:
                p = batch.progress
                progress_changed = (p.phase, p.step, p.total) != (
                    job.phase,
                    job.phase_step,
                    job.phase_total,
                )
                phase_changed = p.phase != job.phase
                job.phase, job.phase_step, job.phase_total = p.phase, p.step, p.total
            if batch.result is not None:
                job.summary = batch.result
                job.final_return = _final_return(batch.result)
                status = batch.result.get("status")
                job.result_status = "stopped" if status == "stopped" else "succeeded"
            if batch.error is not None:
                job.result_status = "error"
                job.error = batch.error.message
                if batch.error.traceback:
                    job.error += "\n" + batch.error.traceback
            if batch.seq is not None:
                job.ingest_seq = batch.seq
            job.last_heartbeat = t
            job.updated_at = t
            job.metric_points += accepted
            s.add(job)
            live = self._live(job_id) if progress_changed else None
        return IngestOutcome(
            job, accepted, False, series, events, progress_changed, phase_changed, live
        )

    def _live(self, job_id: int) -> dict[str, float | bool | None] | None:
        """What this writer holds of the live flags (the keys it has seen points of)."""
        held = {k: st.last_value for k in LIVE_KEYS if (st := self._cache.get((job_id, k)))}
        if not held:
            return None
        flags = live_flags(held).model_dump()
        return {LIVE_KEYS[k]: flags[LIVE_KEYS[k]] for k in held}

    def _store_points(
        self, s: Session, job_id: int, batch: IngestBatch, touched: list[tuple[int, str]]
    ) -> tuple[dict[str, dict[str, list[Any]]], int]:
        by_key: dict[str, list[tuple[int, float | None]]] = {}
        for point in batch.points:
            step = point.step
            for key, value in point.metrics.items():
                bucket = by_key.get(key)
                if bucket is None:
                    if not key or len(key) > 200:
                        raise IngestRejected(422, f"metric key must be 1-200 characters: {key!r}")
                    bucket = by_key[key] = []
                bucket.append((step, value))
        point_rows: list[tuple[int, int, float | None]] = []
        inserts: list[Any] = []
        updates: list[Any] = []
        series_rows: list[Any] = []
        out: dict[str, dict[str, list[Any]]] = {}
        for key, pts in by_key.items():
            state = self._state(s, job_id, key)
            touched.append((job_id, key))
            sid = state.id
            point_rows.extend((sid, step, value) for step, value in pts)
            ins, upd = add_points(state, pts)
            inserts.extend(ins)
            updates.extend((r[3], r[4], r[5], r[6], r[7], r[8], r[0], r[1], r[2]) for r in upd)
            series_rows.append(
                (state.n, state.first_step, state.last_step, state.last_value, state.vmin,
                 state.vmax, sid)
            )  # fmt: skip
            out[key] = {"steps": [p[0] for p in pts], "values": [p[1] for p in pts]}
        executemany(s, _INSERT_POINT, point_rows)
        executemany(s, _UPDATE_ROLLUP, updates)
        executemany(s, _INSERT_ROLLUP, inserts)
        executemany(s, _UPDATE_SERIES, series_rows)
        return out, len(point_rows)


# ----------------------------------------------------------------------------- metric reads


def series_infos(db: Database, job_id: int) -> list[SeriesInfo]:
    with db.read() as s:
        rows = s.exec(
            select(MetricSeries)
            .where(col(MetricSeries.job_id) == job_id)
            .order_by(col(MetricSeries.key))
        ).all()
    return [
        SeriesInfo(
            key=r.key, count=r.n, first_step=r.first_step, last_step=r.last_step,
            last_value=r.last_value, min=r.vmin, max=r.vmax,
        )
        for r in rows
    ]  # fmt: skip


def live_of(db: Database, job_ids: Sequence[int]) -> dict[int, LiveFlags]:
    """The live flags of many jobs from their series summaries: one query (per ~30,000
    ids), on the (job_id, key) unique index; a job without those series gets null flags."""
    found: dict[int, dict[str, float | None]] = {}
    with db.read() as s:
        for chunk in in_chunks(list(job_ids)):
            rows = s.exec(
                select(MetricSeries.job_id, MetricSeries.key, MetricSeries.last_value).where(
                    col(MetricSeries.job_id).in_(list(chunk)),
                    col(MetricSeries.key).in_(list(LIVE_KEYS)),
                )
            ).all()
            for job_id, key, value in rows:
                found.setdefault(job_id, {})[key] = value
    return {job_id: live_flags(found.get(job_id, {})) for job_id in job_ids}


def select_series(db: Database, job_id: int, patterns: Sequence[str]) -> list[MetricSeries]:
    """Series of a job by exact key or glob (``latent/usage/*``); all when no pattern."""
    with db.read() as s:
        rows = list(
            s.exec(
                select(MetricSeries)
                .where(col(MetricSeries.job_id) == job_id)
                .order_by(col(MetricSeries.key))
            ).all()
        )
    if not patterns:
        return rows
    matches = key_matcher(patterns)
    return [r for r in rows if matches(r.key)]


def key_matcher(patterns: Sequence[str]) -> Callable[[str], bool]:
    """A test of metric keys against exact keys and globs (``latent/usage/*``)."""
    exact = {p for p in patterns if not any(c in p for c in "*?[")}
    globs = [p for p in patterns if p not in exact]
    return lambda key: key in exact or any(fnmatch.fnmatchcase(key, g) for g in globs)


def read_series(
    db: Database,
    series_id: int,
    *,
    after: int | None = None,
    before: int | None = None,
    max_points: int = 2000,
) -> SeriesData:
    """Points with after < step <= before, downsampled in the database to <= max_points."""
    lo = after if after is not None else -(2**62)
    hi = before if before is not None else 2**62
    with db.read() as s:
        conn = s.connection()
        raw = conn.execute(
            text(
                "SELECT step, value FROM metric_point WHERE series_id = :sid AND step > :lo "
                "AND step <= :hi ORDER BY step, id LIMIT :lim"
            ),
            {"sid": series_id, "lo": lo, "hi": hi, "lim": max_points + 1},
        ).all()
        if len(raw) <= max_points:
            return SeriesData(
                steps=[r[0] for r in raw], values=[r[1] for r in raw], count=len(raw),
                downsampled=False,
            )  # fmt: skip
        units = _cover(conn, series_id, lo, hi, max_points)
    steps, values, mins, maxs, count = bucketize(units, max_points)
    return SeriesData(steps=steps, values=values, min=mins, max=maxs, count=count, downsampled=True)


_BLOCKS = (
    "SELECT n, step_lo, step_hi, last, vmin, vmax FROM metric_rollup WHERE series_id = :sid "
    "AND level = :lvl AND step_lo > :lo AND step_hi <= :hi ORDER BY block"
)
_RAW_UNITS = (
    "SELECT 1, step, step, value, value, value FROM metric_point WHERE series_id = :sid "
    "AND step > :lo AND step <= :hi ORDER BY step, id"
)


def _cover(conn: Any, sid: int, lo: int, hi: int, max_points: int) -> list[Unit]:
    """Rollup blocks and raw edge points that together hold the points of (lo, hi]."""
    level = None
    for lvl in range(LEVELS, 0, -1):
        n = conn.execute(
            text(
                "SELECT count(*) FROM metric_rollup WHERE series_id = :sid AND level = :lvl "
                "AND step_lo > :lo AND step_hi <= :hi"
            ),
            {"sid": sid, "lvl": lvl, "lo": lo, "hi": hi},
        ).scalar_one()
        if n >= max_points:
            level = lvl
            break
    if level is None:
        # Fewer than max_points 16-point blocks: at most ~16 * max_points raw points.
        return [tuple(r) for r in conn.execute(text(_RAW_UNITS), {"sid": sid, "lo": lo, "hi": hi})]
    units: list[Unit] = [
        tuple(r)
        for r in conn.execute(text(_BLOCKS), {"sid": sid, "lvl": level, "lo": lo, "hi": hi})
    ]
    span_lo, span_hi = units[0][1], units[-1][2]
    for lvl in range(level - 1, 0, -1):
        left = conn.execute(
            text(_BLOCKS), {"sid": sid, "lvl": lvl, "lo": lo, "hi": min(hi, span_lo)}
        ).all()
        right = conn.execute(
            text(_BLOCKS), {"sid": sid, "lvl": lvl, "lo": max(lo, span_hi), "hi": hi}
        ).all()
        # A block between the edges and the span is inside the span: keep only real edges.
        left = [tuple(r) for r in left if r[2] <= span_lo and r[1] < span_lo]
        right = [tuple(r) for r in right if r[1] >= span_hi and r[2] > span_hi]
        units = left + units + right
        span_lo, span_hi = units[0][1], units[-1][2]
    raw_left = conn.execute(text(_RAW_UNITS), {"sid": sid, "lo": lo, "hi": span_lo - 1}).all()
    raw_right = conn.execute(text(_RAW_UNITS), {"sid": sid, "lo": span_hi, "hi": hi}).all()
    return [tuple(r) for r in raw_left] + units + [tuple(r) for r in raw_right]


def iter_points(
    db: Database, series: Iterable[MetricSeries], chunk: int = 20_000
) -> Iterator[tuple[str, int, float | None]]:
    """Every raw point of the given series, streamed in keyset-paginated chunks."""
    for row in series:
        last_id = 0
        while True:
            with db.read() as s:
                rows = (
                    s.connection()
                    .execute(
                        text(
                            "SELECT id, step, value FROM metric_point WHERE series_id = :sid "
                            "AND id > :last ORDER BY id LIMIT :lim"
                        ),
                        {"sid": row.id, "last": last_id, "lim": chunk},
                    )
                    .all()
                )
            if not rows:
                break
            for _id, step, value in rows:
                yield row.key, step, value
            last_id = rows[-1][0]
            if len(rows) < chunk:
                break


# ----------------------------------------------------------------------------- datasets


def list_datasets(db: Database) -> list[DatasetRecord]:
    with db.read() as s:
        return list(s.exec(select(DatasetRecord).order_by(col(DatasetRecord.id))).all())


def get_dataset(db: Database, dataset_id: int) -> DatasetRecord | None:
    with db.read() as s:
        return s.get(DatasetRecord, dataset_id)


def dataset_by_path(db: Database, path: str) -> DatasetRecord | None:
    with db.read() as s:
        return s.exec(select(DatasetRecord).where(col(DatasetRecord.path) == path)).first()


def dataset_by_sha256(db: Database, sha256: str) -> DatasetRecord | None:
    with db.read() as s:
        return s.exec(select(DatasetRecord).where(col(DatasetRecord.sha256) == sha256)).first()


def add_dataset(db: Database, record: DatasetRecord) -> DatasetRecord:
    with db.write() as s:
        s.add(record)
        s.flush()
        s.refresh(record)
        return record


def delete_dataset(db: Database, dataset_id: int) -> None:
    with db.write() as s:
        s.execute(delete(DatasetRecord).where(col(DatasetRecord.id) == dataset_id))


def active_jobs_using(db: Database, dataset_path: str) -> int:
    """Queued or running jobs whose config names this dataset (absolute path)."""
    with db.read() as s:
        jobs = s.exec(select(Job).where(col(Job.status).in_([a.value for a in ACTIVE]))).all()
    return sum(
        1 for j in jobs if dataset_path in (j.config.get("dataset"), j.config.get("dataset_path"))
    )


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
