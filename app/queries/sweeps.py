"""Sweep rows and their jobs: a sweep's jobs, a group's members, and a group's start.

Functions take the ``Database`` and return table objects or plain data; they know nothing
about HTTP. A group's members start through ``jobs.start_in``, the transition every job
takes from queued to running.
"""

from __future__ import annotations

import time
from typing import Any

from sqlmodel import col, select

from app.db import Database
from app.models import Job, JobKind, Sweep
from app.queries import jobs as job_queries


def get_sweep(db: Database, sweep_id: int) -> Sweep | None:
    with db.read() as s:
        return s.get(Sweep, sweep_id)


def jobs_of(db: Database, sweep_id: int, kind: JobKind | None = None) -> list[Job]:
    with db.read() as s:
        stmt = select(Job).where(col(Job.sweep_id) == sweep_id)
        if kind is not None:
            stmt = stmt.where(col(Job.kind) == kind.value)
        return list(s.exec(stmt.order_by(col(Job.id))).all())


def members_of(db: Database, group_id: int) -> list[Job]:
    with db.read() as s:
        stmt = select(Job).where(col(Job.group_id) == group_id).order_by(col(Job.id))
        return list(s.exec(stmt).all())


def start_members(db: Database, group: Job, token_hash: str, executor: str) -> list[dict[str, Any]]:
    """The group's members still queued -> running (``jobs.start_in``), with the group's
    ingest token (one worker reports for all of them). Returns ``[{job_id, seed}]`` for the
    worker, empty when every member was cancelled meanwhile."""
    t = time.time()
    out: list[dict[str, Any]] = []
    with db.write() as s:
        for member_id in group.config.get("members", []):
            ref = f"group:{group.id}"
            if not job_queries.start_in(s, member_id, token_hash, executor, t, worker_ref=ref):
                continue
            member = s.get(Job, member_id)
            seed = int(member.config.get("seed", 0)) if member is not None else 0
            out.append({"job_id": member_id, "seed": seed})
    return out
