"""HTTP-level tests of the runs API, catalog and system endpoints (TestClient, fake executor)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    ingest,
    make_settings,
    started,
    wait_for,
    wait_status,
)
from fastapi.testclient import TestClient

from app.main import create_app
from ilpo.diagnostics.collapse import CollapseDetector
from ilpo.paper.figures import GROUP_COLORS, PALETTE


def test_health_reports_the_service(client: TestClient) -> None:
    # when
    body = client.get("/api/health").json()
    # then
    assert body["status"] == "ok"
    assert body["executor"] == "fake"
    assert body["database"] == "sqlite"
    assert body["max_workers"] == 2


def test_minimal_submission_is_complete_and_gets_paper_defaults(client: TestClient) -> None:
    # when a run is submitted with four fields only
    resp = client.post("/api/runs", json=MINIMAL_RUN)
    # then it is created with every default filled in
    assert resp.status_code == 201
    run = resp.json()
    assert run["status"] in ("queued", "running")
    assert run["env"] == "CartPole-v1" and run["method"] == "ilpo-mp"
    assert run["config"]["latent"]["epochs"] == 50
    assert run["config"]["pretrain"]["epochs"] == 20
    assert run["config"]["remap"]["steps"] == 1000
    assert run["config"]["latents"] is None
    assert client.get(f"/api/runs/{run['id']}").json()["config"] == run["config"]


def test_name_query_is_stored(client: TestClient) -> None:
    run = client.post("/api/runs", params={"name": "baseline"}, json=MINIMAL_RUN).json()
    assert client.get(f"/api/runs/{run['id']}").json()["name"] == "baseline"


def test_invalid_configs_get_422_with_field_and_reason(client: TestClient) -> None:
    cases = [
        ({**MINIMAL_RUN, "env": "NoSuchEnv-v0"}, "env", "unknown environment"),
        ({**MINIMAL_RUN, "latents": 1}, "latents", "between 2 and 256"),
        ({**MINIMAL_RUN, "method": "bc"}, "method", "ilpo"),
        ({**MINIMAL_RUN, "seed": -1}, "seed", "greater than or equal"),
        ({**MINIMAL_RUN, "latent": {"epochs": "many"}}, "epochs", "integer"),
        # issue 29 (15): no latent learning, no run ("succeeded" with verdict not-run)
        ({**MINIMAL_RUN, "latent": {"epochs": 0}}, "epochs", "greater than or equal to 1"),
        ({**MINIMAL_RUN, "surprise": 1}, "surprise", "Extra inputs"),
    ]
    for body, field, reason in cases:
        # when
        resp = client.post("/api/runs", json=body)
        # then
        assert resp.status_code == 422, body
        errors = resp.json()["detail"]
        assert any(field in map(str, e["loc"]) and reason in e["msg"] for e in errors), errors


def test_dataset_outside_the_data_dir_is_refused(client: TestClient, tmp_path: Path) -> None:
    outside = tmp_path / "elsewhere.npz"
    outside.write_bytes(b"x")
    for path in (str(outside), "../elsewhere.npz", "/etc/passwd", "datasets/missing.npz"):
        resp = client.post("/api/runs", json={**MINIMAL_RUN, "dataset": path})
        assert resp.status_code == 422, path
        assert resp.json()["detail"][0]["loc"] == ["body", "dataset"]


def test_list_filters_and_paginates(client: TestClient) -> None:
    # given 5 runs on two envs and methods
    for i in range(3):
        client.post("/api/runs", json={**MINIMAL_RUN, "seed": i})
    for i in range(2):
        client.post("/api/runs", json={"env": "Acrobot-v1", "method": "ilpo", "seed": i})
    # then
    page = client.get("/api/runs", params={"limit": 2}).json()
    assert page["total"] == 5 and len(page["items"]) == 2 and page["limit"] == 2
    assert page["items"][0]["id"] > page["items"][1]["id"]  # newest first
    oldest = client.get("/api/runs", params={"limit": 2, "order": "oldest", "offset": 1}).json()
    assert [r["id"] for r in oldest["items"]] == [2, 3]
    assert client.get("/api/runs", params={"env": "Acrobot-v1"}).json()["total"] == 2
    assert client.get("/api/runs", params={"method": "ilpo-mp"}).json()["total"] == 3
    queued = client.get("/api/runs", params={"status": "queued,running"}).json()
    assert queued["total"] == 5
    assert client.get("/api/runs", params={"status": "succeeded"}).json()["total"] == 0
    assert client.get("/api/runs", params={"status": "exploded"}).status_code == 422
    assert client.get("/api/runs", params={"limit": 0}).status_code == 422


def test_unknown_ids_are_404(client: TestClient) -> None:
    for method, path in [
        ("GET", "/api/runs/999"),
        ("POST", "/api/runs/999/cancel"),
        ("DELETE", "/api/runs/999"),
        ("GET", "/api/runs/999/metrics"),
        ("GET", "/api/runs/999/metrics/keys"),
        ("GET", "/api/runs/999/metrics/export"),
        ("GET", "/api/runs/999/stream"),
        ("GET", "/api/runs/999/logs"),
        ("GET", "/api/runs/999/events"),
        ("GET", "/api/runs/999/artifacts"),
        ("GET", "/api/analyses/999"),
        ("GET", "/api/datasets/999"),
        ("DELETE", "/api/datasets/999"),
    ]:
        assert client.request(method, path).status_code == 404, path
    assert client.get("/api/runs/abc").status_code == 422


def test_cancel_a_queued_run_at_once(tmp_path: Path) -> None:
    # given a full queue (one slot, taken)
    settings = make_settings(tmp_path, max_workers=1)
    executor = FakeExecutor()
    with TestClient(create_app(settings, executor)) as client:
        first = client.post("/api/runs", json=MINIMAL_RUN).json()
        started(executor, first["id"])
        second = client.post("/api/runs", json=MINIMAL_RUN).json()
        assert client.get(f"/api/runs/{second['id']}").json()["status"] == "queued"
        # when
        resp = client.post(f"/api/runs/{second['id']}/cancel")
        # then
        assert resp.status_code == 202
        assert resp.json()["status"] == "cancelled"
        assert second["id"] not in executor.specs
        assert client.post(f"/api/runs/{second['id']}/cancel").status_code == 409


def test_cancel_a_running_run_stops_then_records_cancelled(
    client: TestClient, executor: FakeExecutor
) -> None:
    # given a running run
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    # when it is cancelled
    resp = client.post(f"/api/runs/{run['id']}/cancel")
    assert resp.status_code == 202 and resp.json()["cancel_requested"] is True
    # then the worker is asked to stop (ingest reply and terminate) but status waits for it
    reply = ingest(client, run["id"], spec.token, {"seq": 1}).json()
    assert reply["stop"] is True and reply["status"] == "running"
    wait_for(lambda: f"fake:{run['id']}" in executor.terminated)
    ingest(client, run["id"], spec.token, {"seq": 2, "result": {"status": "stopped"}})
    executor.exit(run["id"], 0)
    done = wait_status(client, run["id"], "cancelled")
    assert done["finished_at"] is not None


def test_cancel_kills_a_worker_that_does_not_stop(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    started(executor, run["id"])
    client.post(f"/api/runs/{run['id']}/cancel")
    # the fake worker never exits by itself: after the grace period (0.5 s) it is killed
    done = wait_status(client, run["id"], "cancelled", timeout=5)
    assert f"fake:{run['id']}" in executor.killed
    assert done["status"] == "cancelled"


def test_delete_only_finished_runs(client: TestClient, executor: FakeExecutor) -> None:
    # given a running run with metrics
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    ingest(client, run["id"], spec.token, {"points": [{"step": 1, "metrics": {"a": 1.0}}]})
    # then it cannot be deleted while running
    assert client.delete(f"/api/runs/{run['id']}").status_code == 409
    # when it has finished
    ingest(client, run["id"], spec.token, {"result": {"status": "succeeded", "final_return": 1.0}})
    executor.exit(run["id"], 0)
    wait_status(client, run["id"], "succeeded")
    # then it can, and everything about it is gone
    assert client.delete(f"/api/runs/{run['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}").status_code == 404
    assert client.get(f"/api/runs/{run['id']}/metrics").status_code == 404


def test_succeeded_run_carries_summary_and_final_return(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    verdict = CollapseDetector(threshold=1, window=2).verdict().model_dump()
    summary = {"status": "succeeded", "final_return": 187.5, "collapse": verdict}
    ingest(client, run["id"], spec.token, {"progress": {"phase": "eval", "step": 1, "total": 1}})
    ingest(client, run["id"], spec.token, {"result": summary})
    executor.exit(run["id"], 0)
    done = wait_status(client, run["id"], "succeeded")
    assert done["summary"]["final_return"] == 187.5
    assert done["summary"]["collapse"]["state"] == "not-run"
    assert done["final_return"] == 187.5
    assert done["progress"]["fraction"] == 1.0
    assert done["error"] is None


def test_failed_run_keeps_error_and_log_tail(client: TestClient, executor: FakeExecutor) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    Path(spec.log_path).write_text("line 1\nTraceback...\nValueError: bad\n")
    ingest(
        client, run["id"], spec.token, {"error": {"message": "ValueError: bad", "traceback": "tb"}}
    )
    executor.exit(run["id"], 1)
    done = wait_status(client, run["id"], "failed")
    assert done["error"].startswith("ValueError: bad")
    assert "ValueError: bad" in done["log_tail"]


def test_logs_events_and_artifacts(client: TestClient, executor: FakeExecutor) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    Path(spec.log_path).write_text("hello\nworld\n")
    Path(spec.out_dir).mkdir(parents=True)
    (Path(spec.out_dir) / "summary.json").write_text('{"status": "succeeded"}')
    ingest(client, run["id"], spec.token, {"events": [{"kind": "collapse", "message": "z=1"}]})
    # logs: tail by default, paging by offset
    logs = client.get(f"/api/runs/{run['id']}/logs").json()
    assert logs["text"] == "hello\nworld\n" and logs["size"] == 12
    page = client.get(f"/api/runs/{run['id']}/logs", params={"offset": 6, "limit": 3}).json()
    assert page["text"] == "wor" and page["next_offset"] == 9
    kinds = [e["kind"] for e in logs["events"]]
    assert kinds[:2] == ["status", "status"] and "collapse" in kinds
    events = client.get(f"/api/runs/{run['id']}/events", params={"after": 1}).json()
    assert events[0]["id"] > 1
    # artifacts: listed by name, downloadable, nothing else
    assert client.get(f"/api/runs/{run['id']}/artifacts").json() == [
        {"name": "summary.json", "bytes": 23}
    ]
    got = client.get(f"/api/runs/{run['id']}/artifacts/summary.json")
    assert got.status_code == 200 and got.json() == {"status": "succeeded"}
    assert client.get(f"/api/runs/{run['id']}/artifacts/..%2Fworker.log").status_code == 404
    assert client.get(f"/api/runs/{run['id']}/artifacts/spec.json").status_code == 404


def test_export_csv_and_json(client: TestClient, executor: FakeExecutor) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    points = [{"step": s, "metrics": {"a": s * 0.5, "b/c": -s}} for s in range(1, 6)]
    points.append({"step": 6, "metrics": {"a": None}})
    ingest(client, run["id"], spec.token, {"points": points})
    csv_text = client.get(f"/api/runs/{run['id']}/metrics/export").text
    lines = csv_text.strip().splitlines()
    assert lines[0] == "step,key,value"
    assert "1,a,0.5" in lines and "5,b/c,-5.0" in lines and "6,a," in lines
    assert len(lines) == 1 + 11
    data = json.loads(
        client.get(f"/api/runs/{run['id']}/metrics/export", params={"format": "json"}).text
    )
    assert data["run_id"] == run["id"]
    assert data["series"]["a"][:2] == [[1, 0.5], [2, 1.0]] and data["series"]["a"][-1] == [6, None]
    only_b = json.loads(
        client.get(
            f"/api/runs/{run['id']}/metrics/export", params={"format": "json", "keys": "b/*"}
        ).text
    )
    assert list(only_b["series"]) == ["b/c"]


def test_envs_experts_schema(client: TestClient) -> None:
    envs = {e["env_id"]: e for e in client.get("/api/envs").json()}
    assert envs["CartPole-v1"]["n_actions"] == 2 and envs["CartPole-v1"]["expert_shipped"]
    assert envs["MountainCar-v0"]["n_actions"] == 3
    experts = client.get("/api/experts").json()
    assert any(e["env_id"] == "CartPole-v1" and e["weights_present"] for e in experts)
    run_schema = client.get("/api/schema/run").json()
    assert run_schema["defaults"]["latent"]["epochs"] == 50
    assert "latents" in run_schema["schema"]["properties"]
    # issue 29 (9): the New-run form starts each method at the |Z| a sweep gives it
    from ilpo.sweeps.runner import SweepConfig

    by_method = run_schema["latents_by_method"]
    assert by_method == {"ilpo": None, "ilpo-mp": "auto", "guided": "auto"}
    assert all(SweepConfig().latents_of(m) == [z] for m, z in by_method.items())
    analysis = client.get("/api/schema/analysis").json()
    assert analysis["defaults"]["k_max"] == 20
    assert client.get("/api/schema/nope").status_code == 404


def test_openapi_documents_every_endpoint(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    for path in [
        "/api/runs", "/api/runs/{run_id}", "/api/runs/{run_id}/cancel",
        "/api/runs/{run_id}/metrics", "/api/runs/{run_id}/stream", "/api/runs/{run_id}/logs",
        "/api/runs/{run_id}/metrics/export", "/api/envs", "/api/health", "/api/ingest/{job_id}",
        "/api/analyses", "/api/analyses/{analysis_id}/figures/{name}", "/api/datasets",
    ]:  # fmt: skip
        assert path in paths, path
    assert "IngestBatch" in spec["components"]["schemas"]
    assert "RunConfig" in spec["components"]["schemas"]
    assert client.get("/docs").status_code == 200


def test_front_end_and_vendored_plotly(tmp_path: Path) -> None:
    static = tmp_path / "static"
    static.mkdir()
    (static / "index.html").write_text("<h1>dashboard</h1>")
    (static / "app.js").write_text("console.log(1)")
    settings = make_settings(tmp_path, static_dir=static)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        assert client.get("/").text == "<h1>dashboard</h1>"
        assert client.get("/app.js").status_code == 200
        js = client.get("/vendor/plotly.min.js")
        assert js.status_code == 200 and js.headers["content-type"].startswith(
            "application/javascript"
        )
        assert len(js.content) > 1_000_000
        # the charts' colours are ilpo's, the ones REPRODUCTION.md's figures use
        colors = client.get("/js/colors.json")
        assert colors.status_code == 200 and colors.headers["content-type"] == "application/json"
        assert colors.json()["groups"] == GROUP_COLORS and colors.json()["palette"] == PALETTE
        assert client.get("/api/health").status_code == 200  # the mount does not shadow the API
        assert client.get("/../../etc/passwd").status_code == 404


def test_placeholder_page_without_static_dir(client: TestClient) -> None:
    assert "ILPO Studio" in client.get("/").text


def test_server_process_never_imports_torch() -> None:
    # given a fresh interpreter that builds the app and serves a few requests
    code = """
import sys, tempfile, pathlib
from fastapi.testclient import TestClient
from app.executors.base import Executor
from app.main import create_app
from app.settings import Settings

class Idle(Executor):  # starts nothing: this test is about the server process only
    name = "idle"
    def start(self, spec): return "idle"
    def poll(self, ref): return None
    def terminate(self, ref): pass
    def kill(self, ref): pass

d = pathlib.Path(tempfile.mkdtemp())
app = create_app(Settings.from_env(env={}, data_dir=d / 'data', max_workers=1,
                                   allowed_hosts='testserver'), Idle())
with TestClient(app) as c:
    c.get('/api/envs'); c.get('/api/experts'); c.get('/api/datasets'); c.get('/api/schema/run')
    c.get('/api/schema/analysis')
    assert c.post('/api/runs', json={'env': 'CartPole-v1'}).status_code == 201
    r = c.post('/api/analyses', json={'recording': {'env': 'CartPole-v1', 'size': 100},
                                      'config': {'k_max': 5}})
    assert r.status_code == 201, r.text
    assert c.post('/api/analyses', json={'recording': {'env': 'CartPole-v1'},
                                         'config': {'k_max': 1}}).status_code == 422
print('torch' in sys.modules)
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )  # fmt: skip
    # then torch was never imported
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False"
