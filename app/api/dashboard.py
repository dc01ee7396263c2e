"""What the dashboard needs beside the runs API: labels (name, tags) and a dry-run validation.

- ``PATCH /api/runs/{id}`` sets a run's display name and tags.
- ``POST /api/runs/validate`` checks a run request exactly as ``POST /api/runs`` would (the
  same ``RunConfig``, the same dataset checks) and starts nothing: the New-run form shows every
  field error at once, its own (seeds, empty fields) beside the server's.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.deps import RunDep, StudioDep
from app.models import PlainText, RunCreate, RunPublic, row_id
from app.queries import jobs as job_queries
from ilpo.patterns import BLANK, NOT_BLANK

router = APIRouter(prefix="/api/runs", tags=["runs"])

Tag = Annotated[
    PlainText, Field(min_length=1, max_length=40, json_schema_extra={"pattern": NOT_BLANK})
]
"""A tag: not blank (``NOT_BLANK``); the ASCII white space around it is dropped."""


class RunLabels(BaseModel):
    """Omitted fields stay as they are; ``name: ""`` clears the name."""

    model_config = ConfigDict(extra="forbid")

    name: PlainText | None = Field(default=None, max_length=200)
    tags: list[Tag] | None = Field(default=None, max_length=20)

    @field_validator("tags")
    @classmethod
    def _clean(cls, tags: list[str] | None) -> list[str] | None:
        if tags is None:
            return None
        out: list[str] = []
        for tag in (t.strip(BLANK) for t in tags):
            if not tag:
                raise ValueError("a tag cannot be blank")
            if tag not in out:
                out.append(tag)
        return out


class Validated(BaseModel):
    ok: bool = True
    config: RunCreate
    """The request with every default filled in (what the run would store)."""


@router.post("/validate", response_model=Validated, summary="Check a run request, start nothing")
def validate_run(config: RunCreate, studio: StudioDep) -> Validated:
    """422 with every field error, as ``POST /api/runs`` would answer; 200 otherwise."""
    if config.dataset is not None:
        path = studio.resolve_dataset(config.dataset)
        studio._check_dataset_fits(path, config.env)
    return Validated(config=config)


@router.patch("/{run_id}", response_model=RunPublic, summary="Rename or tag a run")
def label_run(run: RunDep, body: RunLabels, studio: StudioDep) -> RunPublic:
    job = job_queries.set_labels(studio.db, row_id(run), name=body.name, tags=body.tags)
    if job is None:
        raise HTTPException(404, f"run {run.id} not found")
    studio.publish_status(job)
    return studio.view_as(RunPublic, job)
