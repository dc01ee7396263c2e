"""/api/runs: submit, list, inspect, cancel, delete, metrics, stream, logs, export."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from app import compression, deps
from app.api.jobs import (
    MAX_ID,
    MAX_IDS,
    IdsFilter,
    Offset,
    StatusFilter,
    Step,
    parse_ids,
    parse_statuses,
    read_logs,
    stream_job,
)
from app.deps import JobId, RunDep, StudioDep
from app.errors import BINARY, ERRORS, EVENT_STREAM, EXPORT, dumps
from app.models import (
    EventPublic,
    ExternalRunCreate,
    ExternalRunCreated,
    Job,
    JobKind,
    LogsPublic,
    MetricsResponse,
    Page,
    RunCreate,
    RunPublic,
    SeriesInfo,
    row_id,
)
from app.queries import jobs as job_queries
from app.queries import metric_reads
from app.queries.metric_reads import MetricsQuery
from app.service import Studio
from app.supervisor import out_dir

router = APIRouter(prefix="/api/runs", tags=["runs"])

MAX_POINTS_LIMIT = 20_000
Keys = Annotated[
    list[str] | None,
    Query(description="Metric keys; repeat or comma-separate; globs like latent/usage/* work"),
]


def split_keys(keys: list[str] | None) -> list[str]:
    return [k.strip() for value in keys or [] for k in value.split(",") if k.strip()]


def run_view(studio: Studio, job: Job) -> RunPublic:
    return studio.view_as(RunPublic, job)


@router.post("", status_code=201, response_model=RunPublic, summary="Submit a run")
def submit_run(
    config: RunCreate,
    studio: StudioDep,
    name: Annotated[str | None, Query(max_length=200, description="Display name")] = None,
) -> RunPublic:
    """Queues a run. The body is the same ``RunConfig`` as ``ilpo run``: every field not
    given takes the paper's default. ``dataset`` must name a file in the data directory."""
    job = studio.submit_run(config, name=name)
    return run_view(studio, job)


@router.post(
    "/external",
    status_code=201,
    response_model=ExternalRunCreated,
    summary="Register an external run",
)
def create_external_run(body: ExternalRunCreate, studio: StudioDep) -> ExternalRunCreated:
    """A run trained by your own script: it logs through ``/api/ingest/{id}`` with the token
    returned here (once) and ends itself with ``{"final": "succeeded"}``."""
    job, token = studio.create_external_run(body)
    return ExternalRunCreated(
        run=run_view(studio, job),
        ingest_url=f"/api/ingest/{job.id}",
        ingest_token=token,
    )


@router.get("", response_model=Page[RunPublic], summary="List runs")
def list_runs(
    studio: StudioDep,
    status: StatusFilter = None,
    env: Annotated[str | None, Query(max_length=100)] = None,
    method: Annotated[str | None, Query(max_length=32)] = None,
    ids: IdsFilter = None,
    limit: Annotated[
        int | None,
        Query(ge=1, le=MAX_IDS, description="Page size (default 50; with ids: their number)"),
    ] = None,
    offset: Offset = 0,
    order: Annotated[Literal["newest", "oldest"], Query()] = "newest",
) -> Page[RunPublic]:
    """Runs, newest first, with their ``live`` flags (read for the whole page at once).
    ``ids`` restricts the list to those runs (unknown ids are simply absent)."""
    wanted = parse_ids(ids)
    if limit is None:
        limit = len(wanted) if wanted else 50
    items, total = job_queries.list_jobs(
        studio.db,
        JobKind.run,
        statuses=parse_statuses(status),
        env=env,
        method=method,
        ids=wanted or (),
        limit=limit,
        offset=offset,
        newest_first=order == "newest",
    )
    views = studio.views_as(RunPublic, items, brief=True)
    return Page(items=views, total=total, limit=limit, offset=offset)


@router.get("/{run_id}", response_model=RunPublic, summary="One run")
def get_run(run: RunDep, studio: StudioDep) -> RunPublic:
    return run_view(studio, run)


@router.post(
    "/{run_id}/cancel",
    status_code=202,
    response_model=RunPublic,
    summary="Cancel a run",
    responses=ERRORS(409),
)
def cancel_run(run: RunDep, studio: StudioDep) -> RunPublic:
    """A queued run is cancelled at once; a running one is stopped gracefully, then killed
    after the grace period; its status becomes ``cancelled`` when the worker has ended."""
    return run_view(studio, studio.cancel(run))


@router.delete("/{run_id}", status_code=204, summary="Delete a finished run", responses=ERRORS(409))
def delete_run(run: RunDep, studio: StudioDep) -> Response:
    studio.delete(run)
    return Response(status_code=204)


@router.get("/{run_id}/metrics/keys", response_model=list[SeriesInfo], summary="Metric series")
def metric_keys(run: RunDep, studio: StudioDep) -> list[SeriesInfo]:
    return metric_reads.series_infos(studio.db, row_id(run))


@router.get(
    "/{run_id}/metrics",
    response_model=MetricsResponse,
    summary="Metric series data",
    responses={304: {"description": "Not modified: ``If-None-Match`` names the reply's ETag"}},
)
async def metrics(
    run_id: JobId,
    studio: StudioDep,
    request: Request,
    keys: Keys = None,
    after: Annotated[Step | None, Query(description="Only steps > after")] = None,
    before: Annotated[Step | None, Query(description="Only steps <= before")] = None,
    max_points: Annotated[int, Query(ge=2, le=MAX_POINTS_LIMIT)] = 2000,
    digits: Annotated[
        int | None,
        Query(ge=3, le=17, description="Significant digits of the values; default: all"),
    ] = None,
) -> Response:
    """Each series downsampled in the database to at most ``max_points`` buckets (last value,
    min and max per bucket) when it holds more points in the range; raw points otherwise.
    ``digits`` rounds the values for display (the dashboard asks 6: half the JSON). The reply
    carries an ``ETag``: ``If-None-Match`` with it answers 304 while the data is unchanged."""
    query = MetricsQuery(run_id, tuple(split_keys(keys)), after, before, max_points, digits)
    # Many clients poll the same series: a reply checked moments ago needs no thread, and it
    # was gzipped when it was made (the gzip middleware passes it through).
    reply = studio.cached_metrics(query)
    if reply is None:
        reply = await run_in_threadpool(_read_metrics, studio, query)
    return compression.serve(request, reply, "application/json", "no-cache")


def _read_metrics(studio: Studio, query: MetricsQuery) -> compression.Encoded:
    deps.get_run(query.job_id, studio)  # 404 for no such run
    return studio.read_metrics(query)


@router.get(
    "/{run_id}/metrics/export",
    summary="Export all metric points (CSV or JSON)",
    response_class=StreamingResponse,
    responses=EXPORT,
)
def export_metrics(
    run: RunDep,
    studio: StudioDep,
    format: Annotated[Literal["csv", "json"], Query()] = "csv",
    keys: Keys = None,
) -> StreamingResponse:
    """Every raw point, streamed: CSV ``step,key,value`` or JSON
    ``{"run_id": 1, "series": {"key": [[step, value], ...]}}``."""
    assert run.id is not None  # a stored row
    selected = metric_reads.select_series(studio.db, run.id, split_keys(keys))
    points = metric_reads.iter_points(studio.db, selected)
    name = f"run-{run.id}-metrics.{format}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    if format == "csv":
        return StreamingResponse(_csv(points), media_type="text/csv", headers=headers)
    return StreamingResponse(
        _json(run.id, points),
        media_type="application/json",
        headers=headers,
    )


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def cell(text: str) -> str:
    """A text cell a spreadsheet shows as text: one starting like a formula (``=HYPERLINK``,
    ``+``, ``-``, ``@``) gets a leading apostrophe (OWASP's CSV-injection rule)."""
    return "'" + text if text.startswith(FORMULA_START) else text


def _csv(points: Iterator[tuple[str, int, float | None]]) -> Iterator[str]:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["step", "key", "value"])
    for n, (key, step, value) in enumerate(points, 1):
        writer.writerow(
            [step, cell(key), "" if value is None or not math.isfinite(value) else repr(value)]
        )
        if n % 5000 == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    yield buf.getvalue()


def _json(run_id: int, points: Iterator[tuple[str, int, float | None]]) -> Iterator[str]:
    yield f'{{"run_id":{run_id},"series":{{'
    current: str | None = None
    chunk: list[str] = []
    for key, step, value in points:
        if key != current:
            if chunk:
                yield "".join(chunk)
                chunk = []
            prefix = "]," if current is not None else ""
            chunk.append(f"{prefix}{json.dumps(key)}:[")
            current = key
            first = True
        chunk.append(("" if first else ",") + dumps([step, value]))
        first = False
        if len(chunk) >= 5000:
            yield "".join(chunk)
            chunk = []
    if chunk:
        yield "".join(chunk)
    yield ("]" if current is not None else "") + "}}"


@router.get(
    "/{run_id}/stream",
    summary="Live metrics and status (Server-Sent Events)",
    response_class=StreamingResponse,
    responses=EVENT_STREAM,
)
async def stream_run(run: RunDep, studio: StudioDep, request: Request) -> StreamingResponse:
    return stream_job(studio, run, request)


@router.get("/{run_id}/logs", response_model=LogsPublic, summary="Worker log and events")
def logs(
    run: RunDep,
    studio: StudioDep,
    offset: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="Byte offset; default: the tail")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1_048_576)] = 65_536,
) -> LogsPublic:
    return read_logs(studio, run, offset, limit)


@router.get("/{run_id}/events", response_model=list[EventPublic], summary="Status changes, events")
def events(
    run: RunDep,
    studio: StudioDep,
    after: Annotated[int, Query(ge=0, le=MAX_ID, description="Only events with id > after")] = 0,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> list[EventPublic]:
    return [
        EventPublic.model_validate(e)
        for e in job_queries.list_events(studio.db, row_id(run), after, limit)
    ]


@router.get("/{run_id}/artifacts", summary="Files the run wrote (weights, summary, metrics)")
def artifacts(run: RunDep, studio: StudioDep) -> list[dict[str, int | str]]:
    root = out_dir(studio.settings, row_id(run))
    if not root.is_dir():
        return []
    return [
        {"name": p.name, "bytes": p.stat().st_size}
        for p in sorted(root.iterdir())
        if p.is_file() and not p.is_symlink()
    ]


@router.get(
    "/{run_id}/artifacts/{name}",
    summary="Download one artifact",
    response_class=FileResponse,
    responses=BINARY,
)
def artifact(run: RunDep, studio: StudioDep, name: str) -> FileResponse:
    root = out_dir(studio.settings, row_id(run))
    # Only names listed in the run's own directory: no separators, no links, no traversal.
    files = (
        {p.name: p for p in root.iterdir() if p.is_file() and not p.is_symlink()}
        if root.is_dir()
        else {}
    )
    if name not in files:
        raise HTTPException(404, f"run {run.id} has no artifact {name!r}")
    return FileResponse(files[name], filename=name)
