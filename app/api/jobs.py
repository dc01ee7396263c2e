"""What runs and analyses share: the SSE stream, logs, events, list parameters."""

from __future__ import annotations

import asyncio
import re
from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any

from fastapi import HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from pydantic import WithJsonSchema
from starlette.concurrency import run_in_threadpool

from app.broker import ALL, Subscription
from app.errors import dumps
from app.models import TERMINAL, EventPublic, Job, JobStatus, LogsPublic, row_id
from app.queries import jobs as job_queries
from app.queries import metric_reads
from app.service import Studio
from app.sse import EndData, HelloData, ResyncData, SseEnd, SseHello, SseResync
from app.supervisor import log_path
from ilpo.patterns import comma_list, decimal_upto, items

KEEPALIVE_S = 15.0
LOG_WINDOW = 65_536
MAX_IDS = 500
MAX_ID = 2**63 - 1  # the database's integer


ID_LIST = comma_list(decimal_upto(MAX_ID))
"""What one ``ids=`` (``follow=``) value may hold: positive 64-bit ids, comma-separated. The
OpenAPI document states it and ``parse_ids`` checks it, so the two cannot disagree."""
STATUS_LIST = comma_list("|".join(JobStatus), empty=True)
"""What one ``status=`` value may hold: job statuses, comma-separated (empty: no filter)."""


def _listed(pattern: str, what: str) -> Any:
    """A query value's schema: a string of ``pattern`` (checked in code, with its message)."""
    return WithJsonSchema({"type": "string", "pattern": pattern, "description": what})


IdList = Annotated[str, _listed(ID_LIST, "ids, comma-separated")]
"""One ``ids=`` / ``follow=`` value (``parse_ids`` reads the repeated ones)."""
Limit = Annotated[int, Query(ge=1, le=500, description="Page size")]
IdsFilter = Annotated[
    list[IdList] | None,
    Query(
        max_length=MAX_IDS,
        description=f"Only these ids; repeat or comma-separate (1,2,3; at most {MAX_IDS})",
    ),
]
Offset = Annotated[int, Query(ge=0, le=MAX_ID, description="Items to skip")]
Step = Annotated[int, Query(ge=-MAX_ID - 1, le=MAX_ID)]
"""A metric step bound: a 64-bit integer like the stored steps."""
StatusFilter = Annotated[
    list[Annotated[str, _listed(STATUS_LIST, "statuses, comma-separated")]] | None,
    Query(description="Status filter; repeat or comma-separate (queued,running,...)"),
]


def _refuse(name: str, msg: str) -> HTTPException:
    return HTTPException(422, [{"loc": ["query", name], "msg": msg, "type": "value_error"}])


def _first_bad(value: str, item: str) -> str:
    """The first comma-separated part of ``value`` that is not an ``item`` (for messages)."""
    parts = [part.strip(" ") for part in value.split(",")]
    return next((p for p in parts if re.fullmatch(item, p) is None), value)


def parse_statuses(values: list[str] | None) -> list[str]:
    """``running,queued`` (repeated or comma-separated; ``STATUS_LIST``) -> the statuses."""
    out: list[str] = []
    for value in values or []:
        if re.fullmatch(STATUS_LIST, value) is None:
            bad = _first_bad(value, "|".join(JobStatus))
            raise _refuse("status", f"unknown status {bad!r}; one of {', '.join(JobStatus)}")
        out.extend(items(value))
    return out


def parse_ids(values: list[str] | None, name: str = "ids") -> list[int] | None:
    """``1,2,3`` (repeated or comma-separated; ``ID_LIST``) -> [1, 2, 3]; None when not
    given; 422 when an item is not a positive 64-bit integer, or for more than ``MAX_IDS``."""
    if values is None:
        return None
    out: dict[int, None] = {}
    for value in values:
        if not value.strip(" "):
            raise _refuse(name, "give at least one id")
        if re.fullmatch(ID_LIST, value) is None:
            bad = _first_bad(value, decimal_upto(MAX_ID))
            raise _refuse(name, f"not an id (a positive 64-bit integer): {bad[:40]!r}")
        out.update(dict.fromkeys(int(item) for item in items(value)))
        if len(out) > MAX_IDS:
            raise _refuse(name, f"at most {MAX_IDS} ids")
    return list(out)


def sse(event: str, data: Any) -> str:
    """One SSE message; non-finite numbers are written as null (JSON has neither)."""
    return f"event: {event}\ndata: {dumps(data, separators=(',', ':'))}\n\n"


SSE_HEADERS = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}


async def relay(
    sub: Subscription,
    request: Request,
    transform: Callable[[dict[str, Any]], dict[str, Any] | None] | None = None,
) -> AsyncIterator[tuple[str, dict | None]]:
    """The broker's messages to one subscriber as SSE text, with keepalives.

    Yields (text, message): message is None for a keepalive (or a lone ``resync``),
    ``{"event": "shutdown"}`` when the server stops; ends when the client has gone.
    ``transform`` may rewrite a message or drop it (None).
    """
    while True:
        try:
            message = await asyncio.wait_for(sub.queue.get(), KEEPALIVE_S)
        except TimeoutError:
            if await request.is_disconnected():
                return
            yield ": keepalive\n\n", None
            continue
        if message is None:
            yield "", {"event": "shutdown"}
            return
        prefix = ""
        if sub.overflowed:  # the client missed messages: it must re-read what it shows
            sub.overflowed = False
            prefix = SseResync(
                data=ResyncData(job_id=None if sub.topic == ALL else sub.topic)
            ).frame()
        if transform is not None:
            message = transform(message)
            if message is None:
                if prefix:
                    yield prefix, None
                continue
        yield prefix + sse(message["event"], message["data"]), message


def stream_job(studio: Studio, job: Job, request: Request) -> StreamingResponse:
    """SSE: ``hello`` (job + series summaries), then ``metrics``, ``progress``, ``event``,
    ``status``; ``end`` after the terminal status (then the server closes the stream)."""
    job_id = row_id(job)
    sub = studio.broker.subscribe(job_id)  # before the snapshot: nothing falls in between

    async def events() -> AsyncIterator[str]:
        try:
            fresh = await run_in_threadpool(job_queries.get_job, studio.db, job_id) or job
            infos = await run_in_threadpool(metric_reads.series_infos, studio.db, job_id)
            yield "retry: 3000\n\n"
            yield SseHello(data=HelloData(job=studio.view(fresh), series=infos)).frame()
            if fresh.status in TERMINAL:
                yield SseEnd(data=EndData(job_id=job_id, status=fresh.status)).frame()
                return
            async for text, message in relay(sub, request):
                if message is not None and message["event"] == "shutdown":
                    end = EndData(job_id=job_id, status=None, reason="shutdown")
                    yield SseEnd(data=end).frame()
                    return
                yield text
                status = message["data"].get("status") if message else None
                if message and message["event"] == "status" and status in TERMINAL:
                    yield SseEnd(data=EndData(job_id=job_id, status=status)).frame()
                    return
        finally:
            studio.broker.unsubscribe(sub)

    return StreamingResponse(events(), media_type="text/event-stream", headers=SSE_HEADERS)


def stream_all(
    studio: Studio,
    request: Request,
    follow: list[int] | None = None,
    keys: list[str] | None = None,
) -> StreamingResponse:
    """SSE of every job's ``status`` changes, ``progress`` (throttled per job) and ``event``
    messages (the runs table listens to this); plus the ``metrics`` of the jobs in
    ``follow``, only the ``keys`` given (all when none)."""
    sub = studio.broker.subscribe(ALL, follow=follow or ())
    wanted = metric_reads.key_matcher(keys) if keys else None

    def only_keys(message: dict[str, Any]) -> dict[str, Any] | None:
        if wanted is None or message["event"] != "metrics":
            return message
        data = message["data"]
        series = {k: v for k, v in data["series"].items() if wanted(k)}
        if len(series) == len(data["series"]):
            return message
        return {"event": "metrics", "data": {**data, "series": series}} if series else None

    async def events() -> AsyncIterator[str]:
        try:
            yield "retry: 3000\n\n"
            async for text, message in relay(sub, request, only_keys):
                if message is not None and message["event"] == "shutdown":
                    return
                yield text
        finally:
            studio.broker.unsubscribe(sub)

    return StreamingResponse(events(), media_type="text/event-stream", headers=SSE_HEADERS)


def read_logs(studio: Studio, job: Job, offset: int | None, limit: int) -> LogsPublic:
    path = log_path(studio.settings, row_id(job))
    try:
        size = path.stat().st_size
    except OSError:
        size = 0
    start = max(0, size - limit) if offset is None else min(offset, size)
    raw = b""
    if size:
        with open(path, "rb") as fh:
            fh.seek(start)
            raw = fh.read(limit)
    text = studio.relative(raw.decode("utf-8", errors="replace"))
    read = len(raw)
    events = job_queries.list_events(studio.db, row_id(job), 0, 1000)
    return LogsPublic(
        job_id=row_id(job),
        text=text,
        offset=start,
        next_offset=min(size, start + read),
        size=size,
        events=[EventPublic.model_validate(e) for e in events],
    )
