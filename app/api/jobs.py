"""What runs and analyses share: the SSE stream, logs, events, list parameters."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from app import queries
from app.broker import ALL, Subscription
from app.models import TERMINAL, EventPublic, Job, JobStatus, LogsPublic
from app.service import Studio, public
from app.supervisor import log_path

KEEPALIVE_S = 15.0
LOG_WINDOW = 65_536

Limit = Annotated[int, Query(ge=1, le=500, description="Page size")]
Offset = Annotated[int, Query(ge=0, description="Items to skip")]
StatusFilter = Annotated[
    list[str] | None,
    Query(description="Status filter; repeat or comma-separate (queued,running,...)"),
]


def parse_statuses(values: list[str] | None) -> list[str]:
    out: list[str] = []
    for value in values or []:
        for item in value.split(","):
            item = item.strip()
            if not item:
                continue
            if item not in JobStatus.__members__:
                raise HTTPException(
                    422,
                    [
                        {
                            "loc": ["query", "status"],
                            "msg": f"unknown status {item!r}; one of {', '.join(JobStatus)}",
                            "type": "value_error",
                        }
                    ],
                )
            out.append(item)
    return out


def sse(event: str, data: Any) -> str:
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'), allow_nan=False)}\n\n"


SSE_HEADERS = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}


async def relay(sub: Subscription, request: Request) -> AsyncIterator[tuple[str, dict | None]]:
    """The broker's messages to one subscriber as SSE text, with keepalives.

    Yields (text, message): message is None for a keepalive, ``{"event": "shutdown"}`` when
    the server stops; ends when the client has gone.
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
            prefix = sse("resync", {"job_id": sub.topic} if sub.topic != ALL else {})
        yield prefix + sse(message["event"], message["data"]), message


def stream_job(studio: Studio, job: Job, request: Request) -> StreamingResponse:
    """SSE: ``hello`` (job + series summaries), then ``metrics``, ``progress``, ``event``,
    ``status``; ``end`` after the terminal status (then the server closes the stream)."""
    job_id: int = job.id  # type: ignore[assignment]
    sub = studio.broker.subscribe(job_id)  # before the snapshot: nothing falls in between

    async def events() -> AsyncIterator[str]:
        try:
            fresh = await run_in_threadpool(queries.get_job, studio.db, job_id) or job
            infos = await run_in_threadpool(queries.series_infos, studio.db, job_id)
            yield "retry: 3000\n\n"
            yield sse(
                "hello",
                {
                    "job": public(fresh).model_dump(mode="json"),
                    "series": [i.model_dump(mode="json") for i in infos],
                },
            )
            if fresh.status in TERMINAL:
                yield sse("end", {"job_id": job_id, "status": fresh.status})
                return
            async for text, message in relay(sub, request):
                if message is not None and message["event"] == "shutdown":
                    yield sse("end", {"job_id": job_id, "status": None, "reason": "shutdown"})
                    return
                yield text
                status = message["data"].get("status") if message else None
                if message and message["event"] == "status" and status in TERMINAL:
                    yield sse("end", {"job_id": job_id, "status": status})
                    return
        finally:
            studio.broker.unsubscribe(sub)

    return StreamingResponse(events(), media_type="text/event-stream", headers=SSE_HEADERS)


def stream_all(studio: Studio, request: Request) -> StreamingResponse:
    """SSE of every job's status changes (the runs table listens to this)."""
    sub = studio.broker.subscribe(ALL)

    async def events() -> AsyncIterator[str]:
        try:
            yield "retry: 3000\n\n"
            async for text, message in relay(sub, request):
                if message is not None and message["event"] == "shutdown":
                    return
                yield text
        finally:
            studio.broker.unsubscribe(sub)

    return StreamingResponse(events(), media_type="text/event-stream", headers=SSE_HEADERS)


def read_logs(studio: Studio, job: Job, offset: int | None, limit: int) -> LogsPublic:
    path = log_path(studio.settings, job.id)  # type: ignore[arg-type]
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
    text = raw.decode("utf-8", errors="replace")
    read = len(raw)
    events = queries.list_events(studio.db, job.id, 0, 1000)  # type: ignore[arg-type]
    return LogsPublic(
        job_id=job.id,  # type: ignore[arg-type]
        text=text,
        offset=start,
        next_offset=min(size, start + read),
        size=size,
        events=[EventPublic.model_validate(e) for e in events],
    )
