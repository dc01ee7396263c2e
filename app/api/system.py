"""/api/health and the static front end (dashboard, vendored plotly.js, its colours)."""

from __future__ import annotations

import importlib.util
import time
from functools import lru_cache
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, Response, StreamingResponse

from app import __version__
from app.api import jobs
from app.api.runs import split_keys
from app.compression import static_file
from app.deps import StudioDep
from app.errors import EVENT_STREAM
from app.models import Health, JobStatus
from app.queries import jobs as job_queries
from ilpo import native
from ilpo.paper.figures import COLORS_FILE

router = APIRouter(tags=["system"])


@router.get("/api/health", response_model=Health, summary="Liveness and a little state")
def health(studio: StudioDep) -> Health:
    counts = job_queries.count_status(studio.db)
    return Health(
        status="ok",
        version=__version__,
        executor=studio.executor.name,
        max_workers=studio.settings.max_workers,
        running=counts.get(JobStatus.running.value, 0),
        queued=counts.get(JobStatus.queued.value, 0),
        database=studio.db.dialect,
        uptime_s=round(time.time() - studio.started_at, 3),
        native=native.probe(),
    )


@router.get(
    "/api/stream",
    summary="Status, progress and events of every job (SSE)",
    response_class=StreamingResponse,
    responses=EVENT_STREAM,
)
async def stream_all(
    studio: StudioDep,
    request: Request,
    follow: Annotated[
        list[jobs.IdList] | None,
        Query(
            max_length=jobs.MAX_IDS,
            description=f"Also the metrics of these jobs (1,2,3; at most {jobs.MAX_IDS})",
        ),
    ] = None,
    keys: Annotated[
        list[str] | None,
        Query(description="Only these metric keys of the followed jobs; globs work"),
    ] = None,
) -> StreamingResponse:
    # async: the broker's subscription belongs to the event loop, not a threadpool thread
    ids = jobs.parse_ids(follow, "follow")
    return jobs.stream_all(studio, request, ids, split_keys(keys))


@lru_cache(maxsize=1)
def plotly_js() -> Path | None:
    # find_spec locates the package without importing it (plotly is slow to import).
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "package_data" / "plotly.min.js"
    return path if path.is_file() else None


@router.get("/vendor/plotly.min.js", include_in_schema=False)
def vendor_plotly(request: Request) -> Response:
    path = plotly_js()
    if path is None:
        raise HTTPException(404, "plotly is not installed (pip install plotly)")
    return static_file(request, path, "application/javascript")


@router.get("/js/colors.json", include_in_schema=False)
def colors(request: Request) -> Response:
    """The dashboard's colours (static/js/charts.js imports them): ilpo's, shared with the
    figures of REPRODUCTION.md, so both draw a method in one colour."""
    return static_file(request, COLORS_FILE, "application/json")


PLACEHOLDER = """<!doctype html><html><head><meta charset="utf-8"><title>ILPO Studio</title></head>
<body><h1>ILPO Studio</h1><p>The dashboard (static/index.html) is not installed.
The API is documented at <a href="/docs">/docs</a>.</p></body></html>"""


def placeholder() -> HTMLResponse:
    return HTMLResponse(PLACEHOLDER)
