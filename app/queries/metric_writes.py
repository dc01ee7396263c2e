"""Metric writes: ingest batches into series, points and rollups (the hot write path).

Core statements and DBAPI ``executemany``; the writer caches each series' rollup tails
because the server is the only writer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import and_, delete, func, or_, update
from sqlmodel import Session, col, select

from app.db import Database, executemany, in_chunks
from app.errors import dumps
from app.models import (
    LIVE_KEYS,
    IngestBatch,
    Job,
    JobEvent,
    JobKind,
    JobStatus,
    MetricPoint,
    MetricRollup,
    MetricSeries,
    live_flags,
    row_id,
)
from app.queries.jobs import final_return, now
from app.rollup import LEVELS, SeriesState, add_points
from ilpo.summary import RunSummary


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
_INSERT_SERIES = "INSERT INTO metric_series (job_id, key, n) VALUES (?, ?, 0)"
_UPDATE_SERIES = (
    "UPDATE metric_series SET n = ?, first_step = ?, last_step = ?, last_value = ?, vmin = ?, "
    "vmax = ? WHERE id = ?"
)


MAX_RESULT_BYTES = 1024 * 1024
"""Largest result (a run summary, an analysis headline) a job row keeps."""
CHUNK_VALUES = 2_000
"""Metric values stored per transaction: a large batch is split so that no transaction holds
the write lock for more than a fraction of a second (issue 9: 10,000 new series in one
transaction held it for over a minute and starved every heartbeat)."""

Value = tuple[int, str, float | None]
"""(step, key, value): one metric value of a batch, in the batch's order."""


def flatten(batch: IngestBatch) -> list[Value]:
    """The batch's values in a fixed order (points, then their keys), so that a retried batch
    splits into the same chunks and resumes exactly where a partial commit stopped."""
    out: list[Value] = []
    seen: set[str] = set()
    for point in batch.points:
        step = point.step
        for key, value in point.metrics.items():
            if key not in seen:
                if not key or len(key) > 200:
                    raise IngestRejected(422, f"metric key must be 1-200 characters: {key!r}")
                seen.add(key)
            out.append((step, key, value))
    return out


class MetricWriter:
    """Ingests batches. Caches each series' rollup tails: the server is the only writer.

    A batch is stored in chunks of ``chunk_values`` values, one transaction each, under the
    database's first-come-first-served write lock. Only the transaction of the last chunk
    applies the rest of the batch (events, progress, result) and advances ``ingest_seq``: the
    batch is acknowledged once all its chunks committed. Until then the job row records how
    many values of which seq are stored (``ingest_partial_*``), so a retry after a partial
    commit (lost reply, server restart) stores only the values not yet stored."""

    def __init__(
        self, db: Database, max_series_per_job: int = 10_000, chunk_values: int = CHUNK_VALUES
    ) -> None:
        self.db = db
        self.max_series_per_job = max_series_per_job
        self.chunk_values = chunk_values
        self._cache: dict[tuple[int, str], SeriesState] = {}
        self._lock = db.lock  # the cache changes only inside write transactions
        self.on_change: Callable[[int], None] = lambda job_id: None
        """Called with the job id after a commit that changed its series (read caches)."""

    def forget(self, job_id: int) -> None:
        with self._lock:
            for key in [k for k in self._cache if k[0] == job_id]:
                del self._cache[key]

    # ---------------------------------------------------------------- series states

    def _states(self, s: Session, job_id: int, keys: list[str]) -> dict[str, SeriesState]:
        """The series of ``keys`` (creating the new ones in bulk), from the cache when held."""
        out = {k: st for k in keys if (st := self._cache.get((job_id, k))) is not None}
        missing = [k for k in keys if k not in out]
        if not missing:
            return out
        rows: list[MetricSeries] = []
        for chunk in in_chunks(missing):
            rows.extend(
                s.exec(
                    select(MetricSeries).where(
                        col(MetricSeries.job_id) == job_id, col(MetricSeries.key).in_(chunk)
                    )
                ).all()
            )
        for row in rows:
            out[row.key] = self._loaded(s, row)
        new = [k for k in missing if k not in out]
        if new:
            count = s.exec(
                select(func.count())
                .select_from(MetricSeries)
                .where(col(MetricSeries.job_id) == job_id)
            ).one()
            if count + len(new) > self.max_series_per_job:
                raise IngestRejected(
                    422, f"a job may have at most {self.max_series_per_job} series"
                )
            executemany(s, _INSERT_SERIES, [(job_id, k) for k in new])
            for chunk in in_chunks(new):
                for sid, key in s.execute(
                    select(MetricSeries.id, MetricSeries.key).where(
                        col(MetricSeries.job_id) == job_id, col(MetricSeries.key).in_(chunk)
                    )
                ).all():
                    out[key] = SeriesState(id=sid)
        for key in missing:
            self._cache[(job_id, key)] = out[key]
        return out

    def _loaded(self, s: Session, row: MetricSeries) -> SeriesState:
        state = SeriesState(
            id=row_id(row),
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
                and_(col(MetricRollup.level) == lvl, col(MetricRollup.block) == last >> (4 * lvl))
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
        return state

    def _new_series_fit(self, job_id: int, keys: set[str]) -> None:
        """Refuses a batch that would pass the series limit before any of it is stored."""
        unknown = [k for k in keys if (job_id, k) not in self._cache]
        if not unknown:
            return
        with self.db.read() as s:
            known = set(
                s.exec(select(MetricSeries.key).where(col(MetricSeries.job_id) == job_id)).all()
            )
        if len(known | keys) > self.max_series_per_job:
            raise IngestRejected(422, f"a job may have at most {self.max_series_per_job} series")

    # ---------------------------------------------------------------- ingest

    def _open_job(self, s: Session, job_id: int, *, lock: bool = False) -> Job:
        # The caller has authorised the batch (the route's ``authorised_job``); the job's
        # status is checked again here, inside the transaction that writes (``lock``: its
        # status and seq row-locked on PostgreSQL; SQLite's write lock covers it already).
        job = s.get(Job, job_id, with_for_update=lock)
        if job is None:
            raise IngestRejected(404, f"job {job_id} not found")
        if job.status != JobStatus.running.value:
            raise IngestRejected(409, f"job {job_id} is {job.status}: not accepting data")
        return job

    def peek(self, job_id: int, seq: int | None) -> IngestOutcome:
        """An empty batch (a heartbeat): checked and answered from a read, no write lock."""
        with self.db.read() as s:
            job = self._open_job(s, job_id)
        duplicate = seq is not None and seq <= job.ingest_seq
        return IngestOutcome(job, 0, duplicate, {}, [], False)

    def ingest(self, job_id: int, batch: IngestBatch) -> IngestOutcome:
        """Stores a batch the caller has authorised (the route's ``authorised_job``)."""
        if batch.result is not None:
            size = len(dumps(batch.result))
            if size > MAX_RESULT_BYTES:  # the row keeps it and every view serves it
                raise IngestRejected(
                    422, f"result of {size} bytes: at most {MAX_RESULT_BYTES} are stored"
                )
            with self.db.read() as s:
                job = self._open_job(s, job_id)
            if job.kind == JobKind.run.value:
                try:  # a run's result is a RunSummary, whoever trained it
                    RunSummary.model_validate(batch.result)
                except ValidationError as exc:
                    raise IngestRejected(422, f"result is not a run summary: {exc}") from exc
        values = flatten(batch)
        if values:
            self._new_series_fit(job_id, {v[1] for v in values})
        series: dict[str, dict[str, list[Any]]] = {}
        accepted = 0
        done = 0  # values of this batch stored so far (batches without seq cannot resume)
        while True:
            outcome = self._ingest_chunk(job_id, batch, values, done, series)
            if outcome.accepted:
                self.on_change(job_id)
            accepted += outcome.accepted
            if outcome.duplicate or outcome.job.ingest_partial_seq is None:
                outcome.accepted = accepted
                outcome.series = series
                return outcome
            done = outcome.job.ingest_partial_values

    def _ingest_chunk(
        self,
        job_id: int,
        batch: IngestBatch,
        values: list[Value],
        done: int,
        series: dict[str, dict[str, list[Any]]],
    ) -> IngestOutcome:
        """One transaction: the next chunk of values; the rest of the batch with the last."""
        t = now()
        with self._lock, self.db.write() as s:
            job = self._open_job(s, job_id, lock=True)
            if batch.seq is not None:
                if batch.seq <= job.ingest_seq:
                    return IngestOutcome(job, 0, True, {}, [], False)
                # Resume a batch partly stored by an earlier attempt of the same seq.
                done = job.ingest_partial_values if job.ingest_partial_seq == batch.seq else 0
            chunk = values[done : done + self.chunk_values]
            end = done + len(chunk)
            touched: list[tuple[int, str]] = []
            try:
                accepted = self._store_points(s, job_id, chunk, touched, series)
            except BaseException:
                for k in touched:  # the transaction rolls back: so must the cache
                    self._cache.pop(k, None)
                raise
            job.last_heartbeat = t
            job.updated_at = t
            job.metric_points += accepted
            if end < len(values):
                job.ingest_partial_seq = batch.seq if batch.seq is not None else -1
                job.ingest_partial_values = end
                s.add(job)
                return IngestOutcome(job, accepted, False, {}, [], False)
            job.ingest_partial_seq, job.ingest_partial_values = None, 0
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
                job.final_return = final_return(batch.result)
                stopped = (
                    job.kind == JobKind.run.value
                    and RunSummary.model_validate(batch.result).status == "stopped"
                )
                job.result_status = "stopped" if stopped else "succeeded"
            if batch.error is not None:
                job.result_status = "error"
                job.error = batch.error.message
                if batch.error.traceback:
                    job.error += "\n" + batch.error.traceback
            if batch.seq is not None:
                job.ingest_seq = batch.seq
            s.add(job)
            live = self._live(job_id) if progress_changed else None
        return IngestOutcome(
            job, accepted, False, {}, events, progress_changed, phase_changed, live
        )

    def _live(self, job_id: int) -> dict[str, float | bool | None] | None:
        """What this writer holds of the live flags (the keys it has seen points of)."""
        held = {k: st.last_value for k in LIVE_KEYS if (st := self._cache.get((job_id, k)))}
        if not held:
            return None
        flags = live_flags(held).model_dump()
        return {LIVE_KEYS[k]: flags[LIVE_KEYS[k]] for k in held}

    def _store_points(
        self,
        s: Session,
        job_id: int,
        values: list[Value],
        touched: list[tuple[int, str]],
        out: dict[str, dict[str, list[Any]]],
    ) -> int:
        by_key: dict[str, list[tuple[int, float | None]]] = {}
        for step, key, value in values:
            bucket = by_key.get(key)
            if bucket is None:
                bucket = by_key[key] = []
            bucket.append((step, value))
        if not by_key:
            return 0
        touched.extend((job_id, k) for k in by_key)
        states = self._states(s, job_id, list(by_key))
        point_rows: list[tuple[int, int, float | None]] = []
        inserts: list[Any] = []
        updates: list[Any] = []
        series_rows: list[Any] = []
        for key, pts in by_key.items():
            state = states[key]
            sid = state.id
            point_rows.extend((sid, step, value) for step, value in pts)
            ins, upd = add_points(state, pts)
            inserts.extend(ins)
            updates.extend((r[3], r[4], r[5], r[6], r[7], r[8], r[0], r[1], r[2]) for r in upd)
            series_rows.append(
                (state.n, state.first_step, state.last_step, state.last_value, state.vmin,
                 state.vmax, sid)
            )  # fmt: skip
            sent = out.setdefault(key, {"steps": [], "values": []})
            sent["steps"].extend(p[0] for p in pts)
            sent["values"].extend(p[1] for p in pts)
        executemany(s, _INSERT_POINT, point_rows)
        executemany(s, _UPDATE_ROLLUP, updates)
        executemany(s, _INSERT_ROLLUP, inserts)
        executemany(s, _UPDATE_SERIES, series_rows)
        return len(point_rows)

    # ---------------------------------------------------------------- backfill

    def replace_series(self, job_id: int, key: str, points: list[tuple[int, float | None]]) -> int:
        """Rebuilds one series from a complete list of its points (the worker's journal), in
        chunked transactions: the first empties it, each next one appends ``chunk_values``
        points (readers see the series grow back). Returns the points the series gained."""
        with self._lock, self.db.write() as s:
            state = self._states(s, job_id, [key])[key]
            before = state.n
            s.execute(delete(MetricPoint).where(col(MetricPoint.series_id) == state.id))
            s.execute(delete(MetricRollup).where(col(MetricRollup.series_id) == state.id))
            executemany(s, _UPDATE_SERIES, [(0, None, None, None, None, None, state.id)])
            self._add_points_count(s, job_id, -before)
            self._cache[(job_id, key)] = SeriesState(id=state.id)
        self.on_change(job_id)
        for start in range(0, len(points), self.chunk_values):
            chunk = [
                (step, key, value) for step, value in points[start : start + self.chunk_values]
            ]
            with self._lock, self.db.write() as s:
                try:
                    n = self._store_points(s, job_id, chunk, [], {})
                    self._add_points_count(s, job_id, n)
                except BaseException:
                    self._cache.pop((job_id, key), None)
                    raise
            self.on_change(job_id)
        return len(points) - before

    @staticmethod
    def _add_points_count(s: Session, job_id: int, n: int) -> None:
        s.execute(
            update(Job).where(col(Job.id) == job_id).values(metric_points=Job.metric_points + n)
        )
