"""FastAPI dependencies (``Annotated`` aliases the routes declare)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request

from app.ids import not_found
from app.models import Job, JobKind
from app.queries import jobs as job_queries
from app.service import Studio


def get_studio(request: Request) -> Studio:
    return request.app.state.studio


StudioDep = Annotated[Studio, Depends(get_studio)]
JobId = Annotated[int, Path(ge=1, le=2**62, description="Job id")]


def get_kind(studio: Studio, job_id: int, kind: JobKind) -> Job:
    """The job of that id and kind; 404 otherwise, saying what the id is (``app.ids``)."""
    job = job_queries.get_job(studio.db, job_id)
    if job is None or job.kind != kind.value:
        raise HTTPException(404, not_found(kind, job_id, job))
    return job


def get_run(run_id: JobId, studio: StudioDep) -> Job:
    return get_kind(studio, run_id, JobKind.run)


def get_analysis(analysis_id: JobId, studio: StudioDep) -> Job:
    return get_kind(studio, analysis_id, JobKind.analysis)


RunDep = Annotated[Job, Depends(get_run)]
AnalysisDep = Annotated[Job, Depends(get_analysis)]
