"""/api/analyses: dataset analyses (``ilpo analyze``) as jobs, and their figures' data."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse, StreamingResponse

from app.api.jobs import MAX_ID, Limit, Offset, StatusFilter, parse_statuses, read_logs, stream_job
from app.deps import AnalysisDep, StudioDep
from app.errors import ERRORS, EVENT_STREAM, JSON_FILE
from app.models import AnalysisCreate, AnalysisPublic, JobKind, LogsPublic, Page
from app.queries import jobs as job_queries
from ilpo.diagnostics.return_vs_k import ReturnVsKTable, load_return_vs_k

router = APIRouter(prefix="/api/analyses", tags=["analyses"])

#: Parts of analysis.json served one by one (``figures.*`` are the figure data).
Figure = Literal[
    "table1",
    "selection",
    "evidence",
    "criteria",
    "clusterability",
    "pca",
    "distance_matrices",
]


@router.post("", status_code=201, response_model=AnalysisPublic, summary="Analyse a dataset")
def submit_analysis(body: AnalysisCreate, studio: StudioDep) -> AnalysisPublic:
    """Queues an analysis of a registered dataset (``dataset_id``, see ``/api/datasets``) or
    of a recording from a shipped expert (``recording``, recorded by the worker first)."""
    return studio.view_as(AnalysisPublic, studio.submit_analysis(body))


@router.get("", response_model=Page[AnalysisPublic], summary="List analyses")
def list_analyses(
    studio: StudioDep,
    status: StatusFilter = None,
    env: Annotated[str | None, Query(max_length=100)] = None,
    limit: Limit = 50,
    offset: Offset = 0,
    order: Annotated[Literal["newest", "oldest"], Query()] = "newest",
) -> Page[AnalysisPublic]:
    items, total = job_queries.list_jobs(
        studio.db, JobKind.analysis, statuses=parse_statuses(status), env=env, limit=limit,
        offset=offset, newest_first=order == "newest",
    )  # fmt: skip
    views = studio.views_as(AnalysisPublic, items, brief=True)
    return Page(items=views, total=total, limit=limit, offset=offset)


# Before "/{analysis_id}": a literal segment must win over the id.
@router.get(
    "/return-vs-k",
    response_model=ReturnVsKTable,
    summary="Measured ILPO-MP final return against k",
    responses=ERRORS(404),
)
def return_vs_k(
    env: Annotated[str | None, Query(max_length=100)] = None,
    expert: Annotated[str | None, Query(max_length=32)] = None,
) -> ReturnVsKTable:
    """The shipped return-vs-k table (``experiments/k_grid.py``, ``experiments/k_selection.py``):
    per (env, expert) ILPO-MP's final return for a grid of k, the protocol it was measured
    with, the paper's k and each cluster-count criterion's k; ``env`` / ``expert`` filter."""
    table = load_return_vs_k()
    if table is None:
        raise HTTPException(404, "this installation ships no return-vs-k table")
    entries = [
        e
        for e in table.entries
        if (env is None or e.env == env) and (expert is None or e.expert == expert)
    ]
    return table.model_copy(update={"entries": entries})


@router.get("/{analysis_id}", response_model=AnalysisPublic, summary="One analysis")
def get_analysis(analysis: AnalysisDep, studio: StudioDep) -> AnalysisPublic:
    return studio.view_as(AnalysisPublic, analysis)


@router.post(
    "/{analysis_id}/cancel",
    status_code=202,
    response_model=AnalysisPublic,
    responses=ERRORS(409),
)
def cancel_analysis(analysis: AnalysisDep, studio: StudioDep) -> AnalysisPublic:
    return studio.view_as(AnalysisPublic, studio.cancel(analysis))


@router.delete("/{analysis_id}", status_code=204, responses=ERRORS(409))
def delete_analysis(analysis: AnalysisDep, studio: StudioDep) -> Response:
    studio.delete(analysis)
    return Response(status_code=204)


def _result(studio: StudioDep, analysis: AnalysisDep) -> dict[str, Any]:
    path = studio.analysis_result_path(analysis)
    if not path.is_file():
        raise HTTPException(404, f"analysis {analysis.id} has no result (status {analysis.status})")
    return json.loads(path.read_text())


@router.get(
    "/{analysis_id}/result",
    summary="The whole analysis.json",
    response_class=FileResponse,
    responses=JSON_FILE,
)
def result(analysis: AnalysisDep, studio: StudioDep) -> FileResponse:
    path = studio.analysis_result_path(analysis)
    if not path.is_file():
        raise HTTPException(404, f"analysis {analysis.id} has no result (status {analysis.status})")
    return FileResponse(path, media_type="application/json")


@router.get("/{analysis_id}/figures/{name}", summary="Data of one figure or table")
def figure(analysis: AnalysisDep, studio: StudioDep, name: Figure) -> Any:
    """``table1`` (Table 1), ``selection`` (Fig. 7 curves, chosen k), ``evidence`` (the
    configured cluster-count criterion's choice), ``criteria`` (every one), ``clusterability``
    (verdict), ``pca`` (Fig. 4 points), ``distance_matrices`` (Fig. 3 heatmaps)."""
    data = _result(studio, analysis)
    if name in data:
        return data[name]
    figures = data.get("figures") or {}
    if name in figures:
        return figures[name]
    raise HTTPException(404, f"analysis {analysis.id} has no {name} (see its notes)")


@router.get(
    "/{analysis_id}/stream",
    summary="Progress and status (Server-Sent Events)",
    response_class=StreamingResponse,
    responses=EVENT_STREAM,
)
async def stream_analysis(
    analysis: AnalysisDep, studio: StudioDep, request: Request
) -> StreamingResponse:
    return stream_job(studio, analysis, request)


@router.get("/{analysis_id}/logs", response_model=LogsPublic)
def logs(
    analysis: AnalysisDep,
    studio: StudioDep,
    offset: Annotated[int | None, Query(ge=0, le=MAX_ID)] = None,
    limit: Annotated[int, Query(ge=1, le=1_048_576)] = 65_536,
) -> LogsPublic:
    return read_logs(studio, analysis, offset, limit)
