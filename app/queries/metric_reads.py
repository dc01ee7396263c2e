"""Metric reads: series summaries, live flags, downsampled reads, raw exports.

A ``max_points`` read combines rollup blocks (``app.rollup``) with raw edge points in indexed
range queries, so it never scans a series' history.
"""

from __future__ import annotations

import fnmatch
import itertools
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import text
from sqlmodel import col, select

from app.compression import Encoded
from app.db import Database, in_chunks
from app.models import (
    LIVE_KEYS,
    LiveFlags,
    MetricSeries,
    SeriesData,
    SeriesInfo,
    live_flags,
    row_id,
)
from app.rollup import LEVELS, Unit, bucketize, bucketize_points
from app.wire import INT64_MAX, INT64_MIN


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
    """Points with after < step <= before, downsampled in the database to <= max_points.
    Any 64-bit step can be read: the range is made inclusive here, [after + 1, before],
    so no sentinel hides the steps beyond it (nor -2**63 behind an exclusive bound)."""
    if after is not None and after >= INT64_MAX:
        return SeriesData(steps=[], values=[], count=0, downsampled=False)
    lo = after + 1 if after is not None else INT64_MIN
    hi = before if before is not None else INT64_MAX
    with db.read() as s:
        conn = s.connection()
        raw = _rows(
            conn,
            "SELECT step, value FROM metric_point WHERE series_id = :sid AND step >= :lo "
            "AND step <= :hi ORDER BY step, id LIMIT :lim",
            {"sid": series_id, "lo": lo, "hi": hi, "lim": max_points + 1},
        )
        if len(raw) <= max_points:
            return SeriesData(
                steps=[r[0] for r in raw], values=[r[1] for r in raw], count=len(raw),
                downsampled=False,
            )  # fmt: skip
        units = _cover(conn, series_id, lo, hi, max_points)
        from_points = units is None or not _exact_cover(conn, units, series_id, lo, hi)
        if from_points:
            # Few blocks in the range (its raw points are the cover), or steps that did not
            # arrive in ascending order (descending, interleaved, backfilled): rollup blocks
            # are in arrival order and overlap in steps, so only the raw points of the range
            # give exact buckets.
            points = _rows(conn, _RAW_POINTS, {"sid": series_id, "lo": lo, "hi": hi})
    if from_points:
        steps, values, mins, maxs, count = bucketize_points(points, max_points)
    else:
        assert units is not None
        steps, values, mins, maxs, count = bucketize(units, max_points)
    return SeriesData(steps=steps, values=values, min=mins, max=maxs, count=count, downsampled=True)


_BLOCKS = (
    "SELECT n, step_lo, step_hi, last, vmin, vmax FROM metric_rollup WHERE series_id = :sid "
    "AND level = :lvl AND step_lo >= :lo AND step_hi <= :hi ORDER BY block"
)
_RAW_POINTS = (
    "SELECT step, value FROM metric_point WHERE series_id = :sid AND step >= :lo "
    "AND step <= :hi ORDER BY step, id"
)
_RAW_UNITS = (
    "SELECT 1, step, step, value, value, value FROM metric_point WHERE series_id = :sid "
    "AND step >= :lo AND step <= :hi ORDER BY step, id"
)


def _exact_cover(conn: Any, units: list[Unit], sid: int, lo: int, hi: int) -> bool:
    """True when ``units`` (in arrival order) tile the step range without overlap and hold
    exactly the points of [lo, hi]: always so for steps logged in ascending order."""
    for a, b in itertools.pairwise(units):
        if a[2] > b[1]:
            return False
    held = sum(u[0] for u in units)
    count = _rows(
        conn,
        "SELECT count(*) FROM metric_point WHERE series_id = :sid AND step >= :lo AND step <= :hi",
        {"sid": sid, "lo": lo, "hi": hi},
    )[0][0]
    return bool(held == count)


def _cover(conn: Any, sid: int, lo: int, hi: int, max_points: int) -> list[Unit] | None:
    """Rollup blocks and raw edge points that together hold the points of [lo, hi]; None
    when the range holds fewer than ``max_points`` 16-point blocks (at most ~16 *
    max_points raw points: they are the cover)."""
    level = None
    for lvl in range(LEVELS, 0, -1):
        n = _rows(
            conn,
            "SELECT count(*) FROM metric_rollup WHERE series_id = :sid AND level = :lvl "
            "AND step_lo >= :lo AND step_hi <= :hi",
            {"sid": sid, "lvl": lvl, "lo": lo, "hi": hi},
        )[0][0]
        if n >= max_points:
            level = lvl
            break
    if level is None:
        return None
    units: list[Unit] = _rows(conn, _BLOCKS, {"sid": sid, "lvl": level, "lo": lo, "hi": hi})
    span_lo, span_hi = units[0][1], units[-1][2]
    for lvl in range(level - 1, 0, -1):
        left = _rows(conn, _BLOCKS, {"sid": sid, "lvl": lvl, "lo": lo, "hi": min(hi, span_lo)})
        right = (
            _rows(conn, _BLOCKS, {"sid": sid, "lvl": lvl, "lo": max(lo, span_hi + 1), "hi": hi})
            if span_hi < INT64_MAX
            else []
        )
        # A block between the edges and the span is inside the span: keep only real edges.
        left = [r for r in left if r[2] <= span_lo and r[1] < span_lo]
        right = [r for r in right if r[1] >= span_hi and r[2] > span_hi]
        units = left + units + right
        span_lo, span_hi = units[0][1], units[-1][2]
    raw_left = (
        _rows(conn, _RAW_UNITS, {"sid": sid, "lo": lo, "hi": span_lo - 1})
        if span_lo > INT64_MIN
        else []
    )
    raw_right = (
        _rows(conn, _RAW_UNITS, {"sid": sid, "lo": span_hi + 1, "hi": hi})
        if span_hi < INT64_MAX
        else []
    )
    return raw_left + units + raw_right


def _rows(conn: Any, sql: str, params: dict[str, Any]) -> list[Any]:
    """Rows as plain tuples; on SQLite straight from the driver's cursor (a read of 16,000
    raw points then costs no per-row SQLAlchemy work)."""
    if conn.dialect.name == "sqlite":
        cursor = conn.connection.driver_connection.cursor()
        try:
            return cursor.execute(sql, params).fetchall()
        finally:
            cursor.close()
    return [tuple(r) for r in conn.execute(text(sql), params)]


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


@dataclass(frozen=True)
class MetricsQuery:
    """One downsampled read of a job's series: the key of its cached reply."""

    job_id: int
    keys: tuple[str, ...]
    """Exact keys and globs (``latent/usage/*``); empty: every series."""
    after: int | None = None
    before: int | None = None
    max_points: int = 2000
    digits: int | None = None


class ReadCache:
    """Encoded replies of metric reads, for many clients polling the same series.

    An entry is keyed by the request (``MetricsQuery``) and holds the versions of the series
    it was read from (point count, first and last step) and its reply (``Encoded``: the
    body, gzipped in the same step that made it (a hundred gzip clients of a 2 MB reply cost one
    compression, 50-300 ms, not a hundred, and its ETag). Within ``fresh_s`` of its last
    check, and while no write to its job happened since (``touch``), it is served as it is,
    without a query; otherwise one small query compares the versions and only then is it
    read again. A finished run is thus read once, a training one once per ingest commit,
    however many clients poll it. Concurrent misses of one entry compute it once; while one
    reader makes a newer reply the others get the previous one (a reader alone always gets
    the current one). Bounded by ``max_bytes`` (least recently used out); 0 turns it off
    (every read queries the database and compresses)."""

    def __init__(self, max_bytes: int, fresh_s: float = 0.5) -> None:
        self.max_bytes = max_bytes
        self.fresh_s = fresh_s
        self._data: OrderedDict[MetricsQuery, tuple[float, Hashable, Encoded]] = OrderedDict()
        """query -> (checked at, version, reply)"""
        self._writes: dict[int, float] = {}
        """job id -> when its series last changed (entries checked before are not fresh)."""
        self._size = 0
        self._lock = threading.Lock()
        self._flights: dict[MetricsQuery, threading.Lock] = {}

    def fresh(self, key: MetricsQuery) -> Encoded | None:
        """The entry when checked less than ``fresh_s`` ago (no database query)."""
        with self._lock:
            hit = self._data.get(key)
            if hit is None or time.monotonic() - hit[0] > self.fresh_s:
                return None
            if self._writes.get(key.job_id, 0.0) >= hit[0]:
                return None
            self._data.move_to_end(key)
            return hit[2]

    def get(
        self,
        key: MetricsQuery,
        version: Hashable,
        checked_at: float,
        compute: Callable[[], bytes],
    ) -> Encoded:
        """The entry of ``key`` when read from ``version`` (as of ``checked_at``, a monotonic
        time taken before the versions were read), else ``Encoded.of(compute())`` (once)."""
        if self.max_bytes <= 0:
            return Encoded.of(compute())
        with self._lock:
            hit = self._data.get(key)
            if hit is not None and hit[1] == version:
                self._data[key] = (checked_at, version, hit[2])
                self._data.move_to_end(key)
                return hit[2]
            flight = self._flights.setdefault(key, threading.Lock())
        if not flight.acquire(blocking=False):
            if hit is not None:  # another reader is making the new reply: serve the last one
                return hit[2]
            flight.acquire()
        try:
            with self._lock:
                hit = self._data.get(key)
            if hit is not None and hit[1] == version:
                return hit[2]
            reply = Encoded.of(compute())
            with self._lock:
                self._flights.pop(key, None)
                old = self._data.pop(key, None)
                if old is not None:
                    self._size -= old[2].size
                if reply.size <= self.max_bytes // 4:
                    self._data[key] = (checked_at, version, reply)
                    self._size += reply.size
                    self._evict()
        finally:
            flight.release()
        return reply

    def _evict(self) -> None:
        while self._size > self.max_bytes and self._data:
            _, dropped = self._data.popitem(last=False)
            self._size -= dropped[2].size

    def touch(self, job_id: int) -> None:
        """The job's series changed: its entries need a version check before they are used."""
        self._writes[job_id] = time.monotonic()

    def forget_job(self, job_id: int) -> None:
        """Drops a deleted job's replies (series ids may be reused)."""
        with self._lock:
            self._writes.pop(job_id, None)
            for key in [k for k in self._data if k.job_id == job_id]:
                self._size -= self._data.pop(key)[2].size


def series_version(row: MetricSeries) -> tuple[int, int, int | None, int | None]:
    """What changes whenever a series does (ingest appends; a backfill rebuilds it longer)."""
    return (row_id(row), row.n, row.first_step, row.last_step)
