"""/api/ingest/{job_id}: the one path metrics take into the studio.

Local workers, Ray workers and external scripts all post here, authenticated by the job's
own token (``Authorization: Bearer``), not the studio token.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from app.deps import JobId, StudioDep
from app.models import IngestBatch, IngestResponse
from app.queries.metric_writes import IngestRejected
from app.security import bearer

router = APIRouter(prefix="/api/ingest", tags=["ingest"])


async def read_limited(request: Request, limit: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise HTTPException(413, f"request body over {limit} bytes")
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise HTTPException(413, f"request body over {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


@router.post(
    "/{job_id}",
    response_model=IngestResponse,
    summary="Report metrics, progress, events, logs, the result (workers, scripts)",
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/IngestBatch"}}
            },
        }
    },
)
async def ingest(job_id: JobId, request: Request, studio: StudioDep) -> IngestResponse:
    """An empty batch is a heartbeat. The reply's ``stop`` asks the worker to stop."""
    body = await read_limited(request, studio.settings.ingest_limit)
    try:
        batch = IngestBatch.model_validate_json(body or b"{}")  # pydantic's fast JSON path
    except ValidationError as exc:
        errors = [
            {"loc": ["body", *e["loc"]], "msg": e["msg"], "type": e["type"]}
            for e in exc.errors()[:20]
        ]
        raise HTTPException(422, errors) from None
    token = bearer({k.lower(): v for k, v in request.headers.items()})
    # Liveness first, in memory: a worker waiting on a slow database is not a silent one.
    with studio.serving(job_id, token):
        try:
            return await run_in_threadpool(studio.ingest, job_id, token, batch)
        except IngestRejected as exc:
            raise HTTPException(exc.status_code, exc.detail) from None
