"""A job's queued -> running transition is one function (``app.queries.jobs.start_in``): a
single job's claim and a sweep group's members start the same way."""

from __future__ import annotations

import time
from pathlib import Path

from app.db import Database
from app.models import Job, JobKind, JobStatus
from app.queries import jobs as job_queries
from app.queries import sweeps as sweep_queries

STALE = {
    "last_heartbeat": 1.0,
    "result_status": "error",
    "error": "an earlier attempt's error",
    "log_tail": "an earlier attempt's log",
}


def _db(tmp_path: Path) -> Database:
    db = Database(f"sqlite:///{tmp_path / 'studio.db'}")
    db.migrate()
    return db


def _queued(db: Database, kind: JobKind, **fields: object) -> int:
    t = time.time()
    with db.write() as s:
        job = Job(kind=kind.value, status=JobStatus.queued.value, created_at=t, updated_at=t)
        for key, value in fields.items():
            setattr(job, key, value)
        s.add(job)
        s.flush()
        assert job.id is not None
        return job.id


def _started_fields(db: Database, job_id: int) -> dict[str, object]:
    job = job_queries.get_job(db, job_id)
    assert job is not None
    return {
        "status": job.status,
        "attempt": job.attempt,
        "token_hash": job.token_hash,
        "executor": job.executor,
        **{key: getattr(job, key) for key in STALE},
    }


def test_a_group_member_starts_as_a_single_job_does(tmp_path: Path) -> None:
    # A requeued member (a restart's recovery) must not keep its earlier attempt's heartbeat,
    # reported status or error: the supervisor would judge the new attempt by them.
    db = _db(tmp_path)
    single = _queued(db, JobKind.run, **STALE)
    members = [_queued(db, JobKind.run, config={"seed": s}, **STALE) for s in (0, 1)]
    group_id = _queued(db, JobKind.group, config={"members": members})
    group = job_queries.get_job(db, group_id)
    assert group is not None

    assert job_queries.claim_job(db, single, "h", "local") is not None
    started = sweep_queries.start_members(db, group, "h", "local")

    assert started == [{"job_id": members[0], "seed": 0}, {"job_id": members[1], "seed": 1}]
    expected = _started_fields(db, single)
    assert expected["last_heartbeat"] is None and expected["error"] is None
    for member in members:
        assert _started_fields(db, member) == expected
        job = job_queries.get_job(db, member)
        assert job is not None and job.worker_ref == f"group:{group_id}"
        assert job_queries.list_events(db, member)[-1].message == JobStatus.running.value


def test_a_member_no_longer_queued_is_not_started(tmp_path: Path) -> None:
    db = _db(tmp_path)
    member = _queued(db, JobKind.run, config={"seed": 0})
    with db.write() as s:
        job = s.get(Job, member)
        assert job is not None
        job.status = JobStatus.cancelled.value
        s.add(job)
    group_id = _queued(db, JobKind.group, config={"members": [member]})
    group = job_queries.get_job(db, group_id)
    assert group is not None
    assert sweep_queries.start_members(db, group, "h", "local") == []
    assert _started_fields(db, member)["status"] == JobStatus.cancelled.value


def test_the_worker_spec_is_typed_by_its_kind() -> None:
    import pytest
    from pydantic import ValidationError

    from app.executors.base import AnalysisJob, GroupJob, RunJob, WorkerSpec
    from ilpo.config import RunConfig

    common = {
        "job_id": 7, "out_dir": "o", "data_dir": "d", "log_path": "l",
        "server_url": "http://127.0.0.1:1", "token": "t", "entry": "m:f",
    }  # fmt: skip
    run = WorkerSpec(**common, kind="run", config={"env": "CartPole-v1", "seed": 3})
    assert isinstance(run.job, RunJob) and isinstance(run.job.config, RunConfig)
    assert run.job.config.seed == 3 and run.config["seed"] == 3
    group = WorkerSpec(
        **common,
        kind="group",
        config={
            "group": "ilpo-deterministic", "run": {"env": "CartPole-v1"},
            "members": [
                {"job_id": 8, "seed": 0, "out_dir": "a"}, {"job_id": 9, "seed": 1, "out_dir": "b"},
            ],
        },
    )  # fmt: skip
    assert isinstance(group.job, GroupJob)
    assert [(m.job_id, m.seed) for m in group.job.members] == [(8, 0), (9, 1)]
    analysis = WorkerSpec(**common, kind="analysis", config={"options": {}, "dataset_path": "x"})
    assert isinstance(analysis.job, AnalysisJob) and analysis.job.dataset_path == "x"
    for spec in (run, group, analysis):  # what travels to a worker comes back equal
        assert WorkerSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValidationError, match="seed"):  # a member without its seed
        WorkerSpec(**common, kind="group", config={
            "group": "g", "run": {"env": "CartPole-v1"}, "members": [{"job_id": 8, "out_dir": "a"}],
        })  # fmt: skip
    with pytest.raises(ValidationError):  # no such kind
        WorkerSpec(**common, kind="train", config={})
