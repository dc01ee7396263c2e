"""/api/sweeps: create, aggregates, bad input, cancel and resume, queue capacity.

The in-process tests drive a FakeExecutor and report for the members over ingest as a group
worker would; the last test runs a tiny real sweep on a real server with real workers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    FakeExecutor,
    Server,
    ingest,
    make_settings,
    run_status,
    started,
    wait_for,
)
from fastapi.testclient import TestClient

from app.main import create_app
from ilpo.testing import TINY_BUDGETS

SWEEP: dict[str, Any] = {
    "env": "CartPole-v1",
    "methods": ["ilpo", "ilpo-mp"],
    "experts": ["deterministic"],
    "seeds": 2,
    "remaps": 2,
    "run": TINY_BUDGETS,
}


def summary(final: float, collapsed: bool = False) -> dict[str, Any]:
    return {
        "status": "succeeded",
        "final_return": final,
        "latents": 2,
        "expert_return": 100.0,
        "random_return": 0.0,
        "remap_runs": [
            {"seed": 0, "final_return": final - 1, "return_curve": []},
            {"seed": 1, "final_return": final + 1, "return_curve": []},
        ],
        "return_curve": [{"step": 0, "return": 1.0}, {"step": 30, "return": final}],
        "collapse": {
            "state": "collapsed" if collapsed else "healthy", "collapsed": collapsed,
            "ever_collapsed": collapsed, "collapsed_fraction": 0.0, "flagged_fraction": 0.0,
            "longest_streak": 0, "final_unique_latents": 1, "mean_unique_latents_end": 1.0,
            "steps": 10, "threshold": 1, "window": 5, "verdict": "-",
        },
    }  # fmt: skip


def report(client: TestClient, spec: Any, finals: dict[int, float]) -> None:
    """What the group worker sends: each member's points and result on its own run."""
    for member in spec.config["members"]:
        mid = member["job_id"]
        body = {"seq": 0, "points": [{"step": 5, "metrics": {"latent/unique_latents": 2.0}}]}
        assert ingest(client, mid, spec.token, body).status_code == 200
        if mid in finals:
            body = {"seq": 1, "result": summary(finals[mid], collapsed=finals[mid] < 20)}
            assert ingest(client, mid, spec.token, body).status_code == 200
    assert ingest(client, spec.job_id, spec.token, {"result": {"status": "succeeded"}}).is_success


def test_a_sweep_runs_as_groups_and_aggregates(client: TestClient, executor: FakeExecutor) -> None:
    resp = client.post("/api/sweeps", json=SWEEP)
    assert resp.status_code == 201, resp.text
    sweep = resp.json()
    # the supervisor may already have started a group when the reply is written
    assert sweep["status"] in ("queued", "running") and sweep["counts"]["total"] == 4
    groups = sweep["group_jobs"]
    assert len(groups) == 2
    # members are ordinary runs tagged with the sweep
    runs = client.get("/api/runs").json()["items"]
    assert len(runs) == 4 and {r["sweep_id"] for r in runs} == {sweep["id"]}
    specs = [started(executor, g) for g in groups]
    assert executor.running() == groups  # groups, not single runs, take the two workers
    spec = specs[0]
    assert spec.kind == "group" and spec.entry == "ilpo.running.group:run_group"
    assert spec.config["run"]["method"] == "ilpo" and spec.config["run"]["remap"]["repeats"] == 2
    member_ids = [m["job_id"] for m in spec.config["members"]]
    assert [m["seed"] for m in spec.config["members"]] == [0, 1]
    assert all(Path(m["out_dir"]).name == "out" for m in spec.config["members"])
    assert client.get(f"/api/runs/{member_ids[0]}").json()["status"] == "running"
    for s in specs:
        ids = [m["job_id"] for m in s.config["members"]]
        report(client, s, {ids[0]: 10.0, ids[1]: 30.0})
        executor.exit(s.job_id)
    body = wait_for(
        lambda: (
            (b := client.get(f"/api/sweeps/{sweep['id']}").json())["status"] == "succeeded" and b
        )
    )
    assert body["counts"]["succeeded"] == 4
    assert [m["run_id"] for m in body["members"]][:2] == member_ids
    first = body["groups"][0]
    assert first["group"] == "ilpo-deterministic" and first["finished"] == 2
    assert first["final_return"]["mean"] == pytest.approx(20.0)
    assert first["final_return"]["std"] == pytest.approx(14.142135, rel=1e-5)
    lo, hi = first["final_return"]["ci95"]
    assert lo == pytest.approx(20.0 - 12.7062047 * 10.0, rel=1e-5) and hi > 100
    assert first["normalized_score"] == pytest.approx(0.2)
    assert first["seeds_collapsed"] == 1
    assert body["members"][0]["final_returns"] == [9.0, 11.0]
    assert first["unique_latents"]["steps"] == [5] and first["unique_latents"]["n"] == [2]
    assert first["return_curve"]["mean"] == pytest.approx([1.0, 20.0])
    listed = client.get("/api/sweeps").json()
    assert listed["total"] == 1 and listed["items"][0]["status"] == "succeeded"
    # a finished sweep is deleted with its runs
    assert client.delete(f"/api/sweeps/{sweep['id']}").status_code == 204
    assert client.get("/api/runs").json()["total"] == 0
    assert client.get(f"/api/sweeps/{sweep['id']}").status_code == 404


@pytest.mark.parametrize(
    ("change", "where"),
    [
        ({"methods": []}, "methods"),
        ({"experts": []}, "experts"),
        ({"seeds": 0}, "seeds"),
        ({"remaps": 0}, "remaps"),
        ({"env": "CartPole-v0", "methods": ["guided"]}, "mode prior"),
        ({"run": {"seed": 1}}, "set by the sweep"),
    ],
)
def test_bad_sweeps_are_422_and_create_nothing(
    client: TestClient, change: dict[str, Any], where: str
) -> None:
    resp = client.post("/api/sweeps", json={**SWEEP, **change})
    assert resp.status_code == 422, resp.text
    assert where in resp.text
    assert client.get("/api/sweeps").json()["total"] == 0
    assert client.get("/api/runs").json()["total"] == 0


def test_cancel_then_resume_runs_only_the_unfinished(
    client: TestClient, executor: FakeExecutor
) -> None:
    sweep = client.post("/api/sweeps", json={**SWEEP, "methods": ["ilpo"], "seeds": 3}).json()
    (group,) = sweep["group_jobs"]
    spec = started(executor, group)
    ids = [m["job_id"] for m in spec.config["members"]]
    # seed 0 finishes; then the sweep is cancelled while seeds 1 and 2 train
    body = {"seq": 0, "result": summary(50.0)}
    assert ingest(client, ids[0], spec.token, body).status_code == 200
    resp = client.post(f"/api/sweeps/{sweep['id']}/cancel")
    assert resp.status_code == 202
    assert f"fake:{group}" in wait_for(lambda: executor.terminated)
    # the members hear the stop on their next report
    assert ingest(client, ids[1], spec.token, {"seq": 0}).json()["stop"] is True
    executor.exit(group)
    wait_for(lambda: client.get(f"/api/sweeps/{sweep['id']}").json()["status"] == "cancelled")
    statuses = [client.get(f"/api/runs/{i}").json()["status"] for i in ids]
    assert statuses == ["succeeded", "cancelled", "cancelled"]
    # resume: a new group for seeds 1 and 2 only; seed 0 is kept
    resp = client.post(f"/api/sweeps/{sweep['id']}/resume")
    assert resp.status_code == 202, resp.text
    resumed = resp.json()
    assert len(resumed["group_jobs"]) == 2
    spec2 = started(executor, resumed["group_jobs"][1])
    assert [m["seed"] for m in spec2.config["members"]] == [1, 2]
    new_ids = [m["job_id"] for m in spec2.config["members"]]
    assert not set(new_ids) & set(ids)
    report(client, spec2, {new_ids[0]: 40.0, new_ids[1]: 60.0})
    executor.exit(spec2.job_id)
    done = wait_for(
        lambda: (
            (b := client.get(f"/api/sweeps/{sweep['id']}").json())["status"] == "succeeded" and b
        )
    )
    assert [m["run_id"] for m in done["members"]] == [ids[0], *new_ids]
    assert done["groups"][0]["final_return"]["mean"] == pytest.approx(50.0)
    # the older attempts stay in the runs API
    assert len(client.get(f"/api/sweeps/{sweep['id']}/runs").json()) == 5
    assert client.post(f"/api/sweeps/{sweep['id']}/resume").status_code == 409


def test_a_crashed_group_settles_its_members(client: TestClient, executor: FakeExecutor) -> None:
    sweep = client.post("/api/sweeps", json={**SWEEP, "methods": ["ilpo"]}).json()
    spec = started(executor, sweep["group_jobs"][0])
    ids = [m["job_id"] for m in spec.config["members"]]
    assert ingest(client, ids[0], spec.token, {"seq": 0, "result": summary(5.0)}).is_success
    executor.exit(spec.job_id, code=-9, crashed=True)
    wait_for(lambda: client.get(f"/api/sweeps/{sweep['id']}").json()["status"] == "crashed")
    first, second = (client.get(f"/api/runs/{i}").json() for i in ids)
    assert first["status"] == "succeeded"
    assert second["status"] == "crashed" and "group" in second["error"]


def test_a_sweep_over_the_queue_capacity_is_refused_whole(
    tmp_path: Path, executor: FakeExecutor
) -> None:
    settings = make_settings(tmp_path, max_queued=5, max_workers=1)
    with TestClient(create_app(settings, executor)) as client:
        assert client.post("/api/runs", json={"env": "CartPole-v1"}).status_code == 201
        resp = client.post("/api/sweeps", json=SWEEP)  # 4 members + 1 queued > 5? no: fits
        assert resp.status_code == 201
        resp = client.post("/api/sweeps", json=SWEEP)
        assert resp.status_code == 409
        assert "queue" in resp.json()["detail"] and "nothing was created" in resp.json()["detail"]
        assert client.get("/api/sweeps").json()["total"] == 1
        assert client.get("/api/runs").json()["total"] == 5


@pytest.mark.slow
def test_a_tiny_real_sweep_succeeds_on_a_real_server(servers: Any) -> None:
    server: Server = servers().start()
    resp = server.http.post("/api/sweeps", json={**SWEEP, "seeds": 1, "experts": ["deterministic"]})
    assert resp.status_code == 201, resp.text
    sweep_id = resp.json()["id"]

    def done() -> dict[str, Any] | None:
        body = server.http.get(f"/api/sweeps/{sweep_id}").json()
        return body if body["status"] not in ("queued", "running") else None

    body = wait_for(done, timeout=240, interval=0.5)
    assert body["status"] == "succeeded", body
    for g in body["groups"]:
        assert g["finished"] == 1 and g["final_return"]["n"] == 1
        assert g["unique_latents"]["steps"]
    member = server.run(body["members"][0]["run_id"])
    assert member["summary"]["remap_runs"] and len(body["members"][0]["final_returns"]) == 2
    files = server.http.get(f"/api/runs/{member['id']}/artifacts").json()
    assert {"summary.json", "metrics.jsonl"} <= {f["name"] for f in files}


def test_after_a_restart_a_lost_group_crashes_its_members_and_resume_reruns_them(
    tmp_path: Path,
) -> None:
    settings = make_settings(tmp_path)
    first = FakeExecutor()
    with TestClient(create_app(settings, first)) as client:
        sweep = client.post("/api/sweeps", json={**SWEEP, "methods": ["ilpo"]}).json()
        spec = started(first, sweep["group_jobs"][0])
        ids = [m["job_id"] for m in spec.config["members"]]
        assert ingest(client, ids[0], spec.token, {"seq": 0, "result": summary(7.0)}).is_success
    # the server restarts; the group's worker is gone (a new executor cannot adopt it)
    second = FakeExecutor()
    with TestClient(create_app(settings, second)) as client:
        body = client.get(f"/api/sweeps/{sweep['id']}").json()
        assert body["status"] == "crashed"
        assert [client.get(f"/api/runs/{i}").json()["status"] for i in ids] == [
            "succeeded",
            "crashed",
        ]
        resumed = client.post(f"/api/sweeps/{sweep['id']}/resume").json()
        spec2 = started(second, resumed["group_jobs"][-1])
        assert [m["seed"] for m in spec2.config["members"]] == [1]


def test_health_counts_a_sweeps_runs_once(tmp_path: Path) -> None:
    # issue 29 (11): the header read "8 running" with 2 workers (groups and members both)
    executor = FakeExecutor()
    with TestClient(create_app(make_settings(tmp_path), executor)) as client:
        body = {"env": "CartPole-v1", "methods": ["ilpo", "ilpo-mp"],
                "experts": ["deterministic"], "seeds": 3, "remaps": 1}  # fmt: skip
        assert client.post("/api/sweeps", json=body).status_code == 201
        wait_for(lambda: len(executor.running()) == 2)  # one group job a worker
        runs = client.get("/api/runs", params={"limit": 100}).json()
        health = client.get("/api/health").json()
        assert runs["total"] == 6
        active = sum(r["status"] in ("running", "queued") for r in runs["items"])
        assert health["running"] + health["queued"] == active == 6


def test_a_supervisor_tick_reads_no_row_of_a_running_groups_members(
    client: TestClient, executor: FakeExecutor
) -> None:
    # issue 30: every tick (4 a second) read each running member's row and parsed its config
    # only to skip it (its group's worker runs it): 12 % of a core for a 300-member group
    from sqlalchemy import event

    from app.models import Job

    sweep = {**SWEEP, "methods": ["ilpo"], "seeds": 30, "remaps": 1}
    created = client.post("/api/sweeps", json=sweep).json()
    spec = started(executor, created["group_jobs"][0])
    members = {m["job_id"] for m in spec.config["members"]}
    assert len(members) == 30
    wait_for(lambda: all(run_status(client, m) == "running" for m in members))
    loaded: list[int] = []

    def on_load(job: Job, _context: Any) -> None:
        loaded.append(job.id or 0)

    studio = client.app.state.studio  # type: ignore[attr-defined]  # Starlette's State is Any
    event.listen(Job, "load", on_load)
    try:
        studio.supervisor.tick()
    finally:
        event.remove(Job, "load", on_load)
    assert spec.job_id in loaded  # the group itself is supervised
    assert not members & set(loaded), sorted(members & set(loaded))
