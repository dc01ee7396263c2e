"""Metric writes: ingest batches into series, points and rollups (the hot write path).

Core statements and DBAPI ``executemany``; the writer caches each series' rollup tails
because the server is the only writer.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import and_, func, or_
from sqlmodel import Session, col, select

from app.db import Database, executemany
from app.models import (
    LIVE_KEYS,
    IngestBatch,
    Job,
    JobEvent,
    JobKind,
    JobStatus,
    MetricRollup,
    MetricSeries,
    live_flags,
)
from app.queries.jobs import final_return, now, token_matches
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

    def ingest(self, job_id: int, token: str | None, batch: IngestBatch) -> IngestOutcome:
        t = now()
        with self._lock, self.db.write() as s:
            job = s.get(Job, job_id, with_for_update=True)  # status and seq: row-locked on PG
            if job is None:
                raise IngestRejected(404, f"job {job_id} not found")
            if not token_matches(job, token):
                raise IngestRejected(401, "invalid or missing ingest token")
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
                job.final_return = final_return(batch.result)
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
                if value is not None and value != value:  # NaN is stored as NULL
                    value = None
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
