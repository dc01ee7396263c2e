"""``GET /api/jobs/{job_id}``: what any job id is (a run, an analysis or a sweep's group) and
where it lives (``app.ids``: runs, analyses and groups share one id sequence)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.deps import JobId, StudioDep
from app.ids import JobRef, describe
from app.queries import jobs as job_queries

router = APIRouter(prefix="/api/jobs", tags=["jobs"])


@router.get("/{job_id}", response_model=JobRef, summary="What a job id is")
def job_ref(job_id: JobId, studio: StudioDep) -> JobRef:
    """Any id of ``/api/runs``, ``/api/analyses`` or a sweep's ``group_jobs``: its kind, status,
    REST path and dashboard page, and for a group its sweep and member runs."""
    job = job_queries.get_job(studio.db, job_id)
    if job is None:
        raise HTTPException(404, f"job {job_id} not found")
    return describe(job)
