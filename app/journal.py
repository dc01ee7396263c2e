"""The worker's journal (``out/metrics.jsonl``) and the backfill it allows.

Every point a run logs goes to its journal (``ilpo.training.sinks.JsonlSink``, written by the
pipeline) as well as to the server. Points the server never got (an outage longer than the
worker's buffer, a report lost at the end) are still in the journal: when a job ends, or at
start-up for a job whose worker is gone, the supervisor compares the journal with the stored
series and rebuilds each series that lacks points. What it cannot store stays counted in
``job.missing_points``: the run is then ``incomplete`` instead of silently short.
"""

from __future__ import annotations

import json
import logging
import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from app.db import Database
from app.queries import metric_reads
from app.queries.metric_writes import IngestRejected, MetricWriter

log = logging.getLogger("app.journal")

JOURNAL = "metrics.jsonl"


def _finite(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def journal_values(
    path: Path, keys: set[str] | None = None
) -> Iterator[tuple[str, int, float | None]]:
    """(key, step, value) of every journaled value, in logging order (of ``keys`` only)."""
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                row = json.loads(line)
                step = int(row.pop("step"))
            except (ValueError, KeyError, TypeError, AttributeError):
                continue  # a line cut short by a kill: the points before it still count
            for key, value in row.items():
                if keys is None or key in keys:
                    yield key, step, _finite(value)


@dataclass(frozen=True)
class Backfill:
    journaled: int
    """Values in the journal."""
    restored: int
    """Values the database gained from it."""
    missing: int
    """Values of the journal the database still lacks (0: complete)."""


def backfill(db: Database, writer: MetricWriter, job_id: int, out_dir: Path) -> Backfill | None:
    """Stores what the journal has and the database lacks; None when there is no journal."""
    path = out_dir / JOURNAL
    if not path.is_file():
        return None
    journaled = Counter(key for key, _, _ in journal_values(path))
    stored = {s.key: s.count for s in metric_reads.series_infos(db, job_id)}
    short = {k for k, n in journaled.items() if stored.get(k, 0) < n}
    restored = 0
    if short:
        points: dict[str, list[tuple[int, float | None]]] = {k: [] for k in short}
        for key, step, value in journal_values(path, short):
            points[key].append((step, value))
        for key in sorted(short):
            try:
                restored += writer.replace_series(job_id, key, points[key])
            except IngestRejected as exc:  # e.g. the series limit: counted as missing below
                log.warning("job %s: cannot backfill %s: %s", job_id, key, exc.detail)
        stored = {s.key: s.count for s in metric_reads.series_infos(db, job_id)}
    missing = sum(max(0, n - stored.get(k, 0)) for k, n in journaled.items())
    return Backfill(sum(journaled.values()), restored, missing)
