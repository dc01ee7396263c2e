"""/api/sweeps: the paper's protocol as one object (create, list, inspect, cancel, resume,
delete). A sweep's members are runs of /api/runs (``sweep_id`` set)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Response

from app import sweeps
from app.api.jobs import Offset
from app.deps import StudioDep
from app.errors import ERRORS
from app.models import JobKind, Page, RunPublic, Sweep, row_id
from app.queries import sweeps as sweep_queries
from app.service import Conflict, Studio
from app.sweeps import SweepCreate, SweepListItem, SweepPublic

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])

SweepId = Annotated[int, Path(ge=1, le=2**62, description="Sweep id")]


def _get(studio: Studio, sweep_id: int) -> Sweep:
    row = sweep_queries.get_sweep(studio.db, sweep_id)
    if row is None:
        raise HTTPException(404, f"sweep {sweep_id} not found")
    return row


@router.post(
    "",
    status_code=201,
    response_model=SweepPublic,
    summary="Create a sweep",
    responses=ERRORS(409),
)
def create_sweep(body: SweepCreate, studio: StudioDep) -> SweepPublic:
    """Queues every member of the sweep: one run per (method, expert, |Z|, seed), trained by
    one worker per group. The body is ``ilpo sweep``'s ``SweepConfig``; ``run`` holds the
    ``RunConfig`` fields the members share. Refused (409), with nothing created, when the
    members do not fit the queue (``ILPO_STUDIO_MAX_QUEUED``)."""
    try:
        row = sweeps.create(studio, body)
    except sweeps.QueueFull as exc:
        raise Conflict(str(exc)) from None
    return sweeps.view(studio.db, row)


@router.get("", response_model=Page[SweepListItem], summary="List sweeps")
def list_sweeps(
    studio: StudioDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Offset = 0,
) -> Page[SweepListItem]:
    """Sweeps, newest first, with their members' statuses counted."""
    return sweeps.list_sweeps(studio.db, limit, offset)


@router.get("/{sweep_id}", response_model=SweepPublic, summary="One sweep, with aggregates")
def get_sweep(sweep_id: SweepId, studio: StudioDep) -> SweepPublic:
    """Every member (the newest run per group and seed) and, per (method, expert, |Z|), the
    final return's mean, std and 95% interval, the normalized score, the seeds collapsed and
    the mean +- std curves of return and of unique latent actions per batch."""
    return sweeps.view(studio.db, _get(studio, sweep_id))


@router.post(
    "/{sweep_id}/cancel", status_code=202, response_model=SweepPublic, summary="Cancel a sweep"
)
def cancel_sweep(sweep_id: SweepId, studio: StudioDep) -> SweepPublic:
    """Cancels every queued and running group and member (running ones stop gracefully)."""
    row = _get(studio, sweep_id)
    sweeps.cancel(studio, row)
    return sweeps.view(studio.db, row)


@router.post(
    "/{sweep_id}/resume",
    status_code=202,
    response_model=SweepPublic,
    summary="Resume a sweep",
    responses=ERRORS(409),
)
def resume_sweep(sweep_id: SweepId, studio: StudioDep) -> SweepPublic:
    """Queues new runs for the members that did not succeed (cancelled, failed, crashed);
    the succeeded ones are kept. 409 while the sweep still runs or when nothing is left."""
    row = _get(studio, sweep_id)
    try:
        sweeps.resume(studio, row)
    except sweeps.QueueFull as exc:
        raise Conflict(str(exc)) from None
    return sweeps.view(studio.db, row)


@router.get("/{sweep_id}/runs", response_model=list[RunPublic], summary="A sweep's member runs")
def sweep_runs(sweep_id: SweepId, studio: StudioDep) -> list[RunPublic]:
    """Every run of the sweep, older attempts included, oldest first."""
    row = _get(studio, sweep_id)
    jobs = sweep_queries.jobs_of(studio.db, row_id(row), JobKind.run)
    return studio.views_as(RunPublic, jobs, brief=True)


@router.delete(
    "/{sweep_id}", status_code=204, summary="Delete a finished sweep", responses=ERRORS(409)
)
def delete_sweep(sweep_id: SweepId, studio: StudioDep) -> Response:
    """Deletes the sweep and all of its runs (409 while any of them is queued or running)."""
    sweeps.delete(studio, _get(studio, sweep_id))
    return Response(status_code=204)
