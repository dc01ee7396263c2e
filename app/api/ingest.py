"""/api/ingest/{job_id}: the one path metrics take into the studio.

Local workers, Ray workers and external scripts all post here, authenticated by the job's
own token (``Authorization: Bearer``), not the studio token. The batch is authorised once,
by the ``IngestJob`` dependency, before its body is read; its model is ``app.wire``'s.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from app.deps import JobId, StudioDep
from app.errors import ERRORS, validation_error
from app.models import Job, JobStatus, row_id
from app.queries import jobs as job_queries
from app.queries.metric_writes import IngestRejected
from app.security import bearer
from app.wire import IngestBatch, IngestResponse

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


def authorised_job(job_id: JobId, request: Request, studio: StudioDep) -> Job:
    """The job a batch is for, if the request carries that job's own token (else 401/404),
    and it still accepts data (else 409). The writer re-checks the status under its lock."""
    token = bearer({k.lower(): v for k, v in request.headers.items()})
    studio.heard(job_id, token)  # in memory, before the database is asked anything
    job = job_queries.get_job(studio.db, job_id)
    if job is None:
        raise HTTPException(404, f"job {job_id} not found")
    if not job_queries.token_matches(job, token):
        raise HTTPException(401, "invalid or missing ingest token", {"WWW-Authenticate": "Bearer"})
    if job.status != JobStatus.running.value:
        raise HTTPException(409, f"job {job_id} is {job.status}: not accepting data")
    return job


IngestJob = Annotated[Job, Depends(authorised_job)]


@router.post(
    "/{job_id}",
    response_model=IngestResponse,
    summary="Report metrics, progress, events, logs, the result (workers, scripts)",
    responses=ERRORS(401, 404, 409, 413),
    openapi_extra={
        "requestBody": {
            "required": False,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/IngestBatch"}}
            },
        }
    },
)
async def ingest(job: IngestJob, request: Request, studio: StudioDep) -> IngestResponse:
    """An empty batch is a heartbeat. The reply's ``stop`` asks the worker to stop."""
    body = await read_limited(request, studio.settings.ingest_limit)
    try:
        batch = IngestBatch.model_validate_json(body or b"{}")  # pydantic's fast JSON path
    except ValidationError as exc:
        raise validation_error(exc, "body") from None
    token = bearer({k.lower(): v for k, v in request.headers.items()})
    # Liveness in memory: a worker waiting on a slow database is not a silent one.
    with studio.serving(row_id(job), token):
        try:
            return await run_in_threadpool(studio.ingest, job, batch)
        except IngestRejected as exc:
            if exc.status_code == 422:
                raise HTTPException(
                    422, [{"loc": ["body"], "msg": exc.detail, "type": "value_error"}]
                ) from None
            raise HTTPException(exc.status_code, exc.detail) from None
