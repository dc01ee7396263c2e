"""FastAPI dependencies (``Annotated`` aliases the routes declare)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request

from app.models import Job, JobKind
from app.queries import jobs as job_queries
from app.service import Studio


def get_studio(request: Request) -> Studio:
    return request.app.state.studio


StudioDep = Annotated[Studio, Depends(get_studio)]
JobId = Annotated[int, Path(ge=1, le=2**62, description="Job id")]


def get_run(run_id: JobId, studio: StudioDep) -> Job:
    job = job_queries.get_job(studio.db, run_id, JobKind.run)
    if job is None:
        raise HTTPException(404, f"run {run_id} not found")
    return job


def get_analysis(analysis_id: JobId, studio: StudioDep) -> Job:
    job = job_queries.get_job(studio.db, analysis_id, JobKind.analysis)
    if job is None:
        raise HTTPException(404, f"analysis {analysis_id} not found")
    return job


RunDep = Annotated[Job, Depends(get_run)]
AnalysisDep = Annotated[Job, Depends(get_analysis)]
