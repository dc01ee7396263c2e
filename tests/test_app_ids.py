"""Issue 29 item 11: "run ids skip (group jobs take ids; ``/api/runs/10`` and
``/api/analyses/10`` both 404)". Runs, analyses and sweep groups share one id sequence
(``app.ids``); every id resolves: ``/api/jobs/{id}`` says what it is, and a run or analysis
route given another kind's id says so in its 404."""

from __future__ import annotations

from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import FakeExecutor
from fastapi.testclient import TestClient

from app.ids import JobRef
from ilpo.testing import TINY_BUDGETS

SWEEP: dict[str, Any] = {"env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"],
                         "seeds": 2, "remaps": 1, "run": TINY_BUDGETS}  # fmt: skip


def test_every_job_id_resolves_and_a_wrong_kinds_404_says_what_it_is(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json={"env": "CartPole-v1"}).json()["id"]
    analysis = client.post("/api/analyses", json={"recording": {"env": "CartPole-v1"}}).json()["id"]
    sweep = client.post("/api/sweeps", json=SWEEP).json()
    group = sweep["group_jobs"][0]
    members = [m["run_id"] for m in sweep["members"]]
    # the ids of one kind skip the others': the run ids a user sees are 1, 4, 5
    assert (run, analysis, group) == (1, 2, 3) and members == [4, 5]
    # every id up to the newest resolves to what it is, and where it lives
    refs = {}
    for job_id in range(1, max(members) + 1):
        resp = client.get(f"/api/jobs/{job_id}")
        assert resp.status_code == 200, (job_id, resp.text)
        refs[job_id] = JobRef.model_validate(resp.json())
    assert [refs[i].kind for i in refs] == ["run", "analysis", "group", "run", "run"]
    assert refs[group].url == f"/api/sweeps/{sweep['id']}" and refs[group].members == members
    assert refs[group].page == f"#/sweeps/{sweep['id']}"
    assert refs[analysis].url == f"/api/analyses/{analysis}" and refs[run].page == f"#/runs/{run}"
    assert refs[members[0]].group_id == group and refs[members[0]].sweep_id == sweep["id"]
    assert client.get("/api/jobs/99").status_code == 404
    # a run route given a group's id: 404 naming the sweep and the runs it trains
    resp = client.get(f"/api/runs/{group}")
    assert resp.status_code == 404
    sid, (a, b) = sweep["id"], members
    assert resp.json()["detail"] == (
        f"run {group} not found: job {group} is sweep {sid}'s group ilpo-deterministic, "
        f"the worker job that trains its runs {a}, {b} (/api/sweeps/{sid})"
    )
    for path in (f"/api/runs/{group}/metrics", f"/api/runs/{group}/logs"):
        assert "sweep" in client.get(path).json()["detail"], path
    # and given an analysis's id, or an analysis route given a run's
    detail = client.get(f"/api/runs/{analysis}").json()["detail"]
    n = analysis
    assert detail == f"run {n} not found: job {n} is analysis {n} (/api/analyses/{n})"
    detail = client.get(f"/api/analyses/{run}").json()["detail"]
    assert detail == f"analysis {run} not found: job {run} is run {run} (/api/runs/{run})"
    detail = client.get(f"/api/analyses/{members[0]}").json()["detail"]
    assert f"a member of sweep {sweep['id']}" in detail
    assert client.get("/api/runs/99").json()["detail"] == "run 99 not found"


def test_row_id_is_a_stored_rows_id_and_refuses_an_unsaved_one() -> None:
    """``app.models.row_id``: the typed read of a table row's ``int | None`` primary key that
    the service passes on as an ``int`` (issue 26): a new row's missing id raises, never
    travels on as ``None``."""
    from app.models import Job, Sweep, row_id

    assert row_id(Job(id=7, kind="run", status="queued", created_at=0.0, updated_at=0.0)) == 7
    assert row_id(Sweep(id=3, env="CartPole-v1", created_at=0.0, updated_at=0.0)) == 3
    with pytest.raises(ValueError, match="Job has no id yet"):
        row_id(Job(kind="run", status="queued", created_at=0.0, updated_at=0.0))
