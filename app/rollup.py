"""Multi-resolution aggregates of a metric series, maintained at ingest (pure Python).

Point number ``o`` (0-based, in arrival order) of a series belongs to block ``o >> (4 * L)``
at level ``L`` (1..LEVELS): a level-L block aggregates 16^L consecutive points as
(n, step_lo, step_hi, last, min, max). A read of ``max_points`` from a million-point series
then combines about max_points blocks of the coarsest adequate level plus at most 15 blocks per
finer level at each edge, instead of scanning a million rows. min/max/last are idempotent, so
a point counted twice at a block edge (equal steps) never changes a bucket's value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from operator import itemgetter

FANOUT_BITS = 4
FANOUT = 1 << FANOUT_BITS
LEVELS = 4

# An aggregate: [n, step_lo, step_hi, last, vmin, vmax]
Agg = list

RollupRow = tuple[int, int, int, int, int, int, float | None, float | None, float | None]
"""(series_id, level, block, n, step_lo, step_hi, last, vmin, vmax)"""


def _min(a: float | None, b: float | None) -> float | None:
    if a is None:
        return b
    if b is None:
        return a
    return a if a <= b else b


def _max(a: float | None, b: float | None) -> float | None:
    if a is None:
        return b
    if b is None:
        return a
    return a if a >= b else b


def merge(a: Agg, b: Agg) -> Agg:
    """``a`` followed by ``b``."""
    return [
        a[0] + b[0],
        a[1] if a[1] <= b[1] else b[1],
        b[2] if b[2] >= a[2] else a[2],
        b[3],
        _min(a[4], b[4]),
        _max(a[5], b[5]),
    ]


def _row(series_id: int, level: int, block: int, a: Agg) -> RollupRow:
    """A rollup row of an aggregate (a list of six, which its type cannot say)."""
    return (series_id, level, block, a[0], a[1], a[2], a[3], a[4], a[5])


@dataclass
class SeriesState:
    """What the writer caches per series between batches."""

    id: int
    n: int = 0
    first_step: int | None = None
    last_step: int | None = None
    last_value: float | None = None
    vmin: float | None = None
    vmax: float | None = None
    tails: dict[int, tuple[int, Agg]] = field(default_factory=dict)
    """level -> (block, aggregate) of the block holding point n - 1."""


def add_points(
    state: SeriesState, points: list[tuple[int, float | None]]
) -> tuple[list[RollupRow], list[RollupRow]]:
    """Advances ``state`` by ``points`` (in order); returns rollup rows (inserts, updates)."""
    if not points:
        return [], []
    inserts: list[RollupRow] = []
    updates: list[RollupRow] = []

    # Level 1 straight from the points.
    deltas: list[tuple[int, Agg]] = []
    o = state.n
    cur_block = -1
    agg: Agg = []
    vmin, vmax = state.vmin, state.vmax
    for step, value in points:
        block = o >> FANOUT_BITS
        if block != cur_block:
            agg = [1, step, step, value, value, value]
            deltas.append((block, agg))
            cur_block = block
        else:
            agg[0] += 1
            if step < agg[1]:
                agg[1] = step
            if step > agg[2]:
                agg[2] = step
            agg[3] = value
            if value is not None:
                if agg[4] is None or value < agg[4]:
                    agg[4] = value
                if agg[5] is None or value > agg[5]:
                    agg[5] = value
        if value is not None:
            if vmin is None or value < vmin:
                vmin = value
            if vmax is None or value > vmax:
                vmax = value
        o += 1

    for level in range(1, LEVELS + 1):
        if level > 1:
            grouped: list[tuple[int, Agg]] = []
            for block, agg in deltas:
                parent = block >> FANOUT_BITS
                if grouped and grouped[-1][0] == parent:
                    grouped[-1] = (parent, merge(grouped[-1][1], agg))
                else:
                    grouped.append((parent, list(agg)))
            deltas = grouped
        # ``deltas`` stay pure (new points only) so the next level does not count a tail twice.
        tail = state.tails.get(level)
        last_block, last_agg = deltas[-1]
        for i, (block, agg) in enumerate(deltas):
            if i == 0 and tail is not None and tail[0] == block:
                merged = merge(tail[1], agg)
                updates.append(_row(state.id, level, block, merged))
                if len(deltas) == 1:
                    last_agg = merged
            else:
                inserts.append(_row(state.id, level, block, agg))
        state.tails[level] = (last_block, list(last_agg))

    if state.n == 0:
        state.first_step = points[0][0]
    state.n = o
    state.last_step, state.last_value = points[-1]
    state.vmin, state.vmax = vmin, vmax
    return inserts, updates


Unit = tuple[int, int, int, float | None, float | None, float | None]
"""(n, step_lo, step_hi, last, vmin, vmax): a raw point or a rollup block."""


def bucketize(
    units: list[Unit], max_points: int
) -> tuple[list[int], list[float | None], list[float | None], list[float | None], int]:
    """Merges step-ordered units into at most ``max_points`` buckets of equal step width.

    Returns (steps, last values, minima, maxima, point count); a bucket's step is the last
    step it holds. One pass, the open bucket kept in locals (a read of 5,000 buckets from
    320,000 raw points spends its time here)."""
    if not units:
        return [], [], [], [], 0
    units = sorted(units, key=itemgetter(2))
    lo = min(map(itemgetter(1), units))
    hi = units[-1][2]
    width = (hi - lo + 1) / max_points
    top = max_points - 1
    steps: list[int] = []
    lasts: list[float | None] = []
    mins: list[float | None] = []
    maxs: list[float | None] = []
    count = 0
    current = -1
    step = 0
    last: float | None = None
    low: float | None = None
    high: float | None = None
    for n, _s_lo, s_hi, u_last, u_min, u_max in units:
        count += n
        bucket = int((s_hi - lo) / width)
        if bucket > top:
            bucket = top
        if bucket != current:
            if current >= 0:
                steps.append(step)
                lasts.append(last)
                mins.append(low)
                maxs.append(high)
            current, step, last, low, high = bucket, s_hi, u_last, u_min, u_max
            continue
        step, last = s_hi, u_last
        if u_min is not None and (low is None or u_min < low):
            low = u_min
        if u_max is not None and (high is None or u_max > high):
            high = u_max
    steps.append(step)
    lasts.append(last)
    mins.append(low)
    maxs.append(high)
    return steps, lasts, mins, maxs, count


def bucketize_points(
    points: list[tuple[int, float | None]], max_points: int
) -> tuple[list[int], list[float | None], list[float | None], list[float | None], int]:
    """``bucketize`` of raw (step, value) points in step order (each one a unit of its own):
    the same buckets, without building a unit per point."""
    if not points:
        return [], [], [], [], 0
    lo = points[0][0]
    width = (points[-1][0] - lo + 1) / max_points
    top = max_points - 1
    steps: list[int] = []
    lasts: list[float | None] = []
    mins: list[float | None] = []
    maxs: list[float | None] = []
    current = -1
    step = 0
    last: float | None = None
    low: float | None = None
    high: float | None = None
    for s_hi, value in points:
        bucket = int((s_hi - lo) / width)
        if bucket > top:
            bucket = top
        if bucket != current:
            if current >= 0:
                steps.append(step)
                lasts.append(last)
                mins.append(low)
                maxs.append(high)
            current, step, last, low, high = bucket, s_hi, value, value, value
            continue
        step, last = s_hi, value
        if value is not None:
            if low is None or value < low:
                low = value
            if high is None or value > high:
                high = value
    steps.append(step)
    lasts.append(last)
    mins.append(low)
    maxs.append(high)
    return steps, lasts, mins, maxs, len(points)
