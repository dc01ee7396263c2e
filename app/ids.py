"""Job ids as a user meets them (issue 29 item 11).

Runs, analyses and a sweep's group jobs share one id sequence: the ``job`` table's primary
key, which is the id of every REST path, ingest URL and token, stream message, worker spec,
Ray actor name and job directory (``jobs/<id>/``). Numbering each kind densely would need a
second id translated at every one of those boundaries (and in every running worker's spec),
so the ids of one kind skip the others' instead, and every id resolves:

- ``GET /api/jobs/{id}`` says what any id is (``JobRef``: a run, an analysis, or sweep 3's
  group with its member runs) and where it lives (REST path and dashboard page);
- a run route given an analysis's or a group's id (and an analysis route given a run's)
  answers 404 saying what that id is instead (``not_found``).
"""

from __future__ import annotations

from pydantic import BaseModel

from app.models import Job, JobKind, JobStatus


class JobRef(BaseModel):
    """What a job id is, and where it lives."""

    id: int
    kind: JobKind
    status: JobStatus
    name: str | None
    url: str
    """Its REST resource: ``/api/runs/10``, ``/api/analyses/10``, or a group's sweep."""
    page: str
    """The dashboard's page of it: ``#/runs/10``, ``#/analyses/10``, ``#/sweeps/3``."""
    sweep_id: int | None = None
    group_id: int | None = None
    """A member run's group job."""
    members: list[int] = []
    """A group job's member runs (each a run of ``/api/runs``)."""
    description: str
    """In words: ``job 10 is sweep 3's group ilpo-deterministic, which trains runs 11, 12``."""


def _runs(ids: list[int]) -> str:
    if not ids:
        return "no runs"
    return f"run{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))}"


def describe(job: Job) -> JobRef:
    assert job.id is not None  # a stored row
    members: list[int] = []
    if job.kind == JobKind.group.value:
        members = [int(m) for m in (job.config or {}).get("members", [])]
        group = (job.config or {}).get("group") or "?"
        url, page = f"/api/sweeps/{job.sweep_id}", f"#/sweeps/{job.sweep_id}"
        text = (
            f"job {job.id} is sweep {job.sweep_id}'s group {group}, the worker job that trains "
            f"its {_runs(members)}"
        )
    elif job.kind == JobKind.analysis.value:
        url, page = f"/api/analyses/{job.id}", f"#/analyses/{job.id}"
        text = f"job {job.id} is analysis {job.id}"
    else:
        url, page = f"/api/runs/{job.id}", f"#/runs/{job.id}"
        text = f"job {job.id} is run {job.id}"
        if job.sweep_id is not None:
            text += f", a member of sweep {job.sweep_id}"
    return JobRef(
        id=job.id,
        kind=JobKind(job.kind),
        status=JobStatus(job.status),
        name=job.name,
        url=url,
        page=page,
        sweep_id=job.sweep_id,
        group_id=job.group_id,
        members=members,
        description=text,
    )


def not_found(wanted: JobKind, job_id: int, job: Job | None) -> str:
    """The 404 message of a ``wanted`` route given ``job_id`` (``job``: that id's row, if any)."""
    noun = "run" if wanted == JobKind.run else wanted.value
    if job is None:
        return f"{noun} {job_id} not found"
    ref = describe(job)
    return f"{noun} {job_id} not found: {ref.description} ({ref.url})"
