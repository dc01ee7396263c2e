"""The supervisor's decisions (queue, heartbeats, endings, restart) and analysis jobs."""

from __future__ import annotations

import time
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
from test_app_security import dataset_bytes, upload

from app.executors.base import WorkerExit
from app.main import create_app


def test_queue_is_fifo_and_bounded(tmp_path: Path) -> None:
    executor = FakeExecutor()
    with TestClient(create_app(make_settings(tmp_path, max_workers=2), executor)) as client:
        ids = [
            client.post("/api/runs", json={**MINIMAL_RUN, "seed": i}).json()["id"] for i in range(5)
        ]
        wait_for(lambda: executor.running() == ids[:2])
        statuses = [client.get(f"/api/runs/{i}").json()["status"] for i in ids]
        assert statuses == ["running", "running", "queued", "queued", "queued"]
        executor.exit(ids[1], 0)
        wait_for(lambda: executor.running() == [ids[0], ids[2]])
        executor.exit(ids[0], 0)
        executor.exit(ids[2], 0)
        wait_for(lambda: executor.running() == ids[3:])
        assert sorted(executor.specs) == ids  # each started once, in order


def test_lost_heartbeat_kills_and_marks_crashed(tmp_path: Path) -> None:
    executor = FakeExecutor()
    settings = make_settings(tmp_path, heartbeat_timeout=0.4)
    with TestClient(create_app(settings, executor)) as client:
        run = client.post("/api/runs", json=MINIMAL_RUN).json()
        spec = started(executor, run["id"])
        ingest(client, run["id"], spec.token, {"points": [{"step": 1, "metrics": {"a": 1.0}}]})
        done = wait_status(client, run["id"], "crashed", timeout=5)
        assert "no heartbeat" in done["error"]
        assert f"fake:{run['id']}" in executor.killed
        assert done["metric_points"] == 1  # what it reported is kept


def test_heartbeats_keep_a_run_alive(tmp_path: Path) -> None:
    executor = FakeExecutor()
    with TestClient(create_app(make_settings(tmp_path, heartbeat_timeout=0.5), executor)) as client:
        run = client.post("/api/runs", json=MINIMAL_RUN).json()
        spec = started(executor, run["id"])
        for seq in range(12):
            ingest(client, run["id"], spec.token, {"seq": seq})
            time.sleep(0.1)
        assert client.get(f"/api/runs/{run['id']}").json()["status"] == "running"


def test_death_without_report_is_crashed_with_the_log_tail(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    Path(spec.log_path).write_text("".join(f"line {i}\n" for i in range(100)) + "last words\n")
    executor.exit(run["id"], -9, crashed=True)
    done = wait_status(client, run["id"], "crashed")
    assert done["log_tail"].endswith("last words")
    assert "line 99" in done["log_tail"] and "line 10\n" not in done["log_tail"]


def test_clean_exit_without_report_uses_the_summary_on_disk(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    Path(spec.out_dir).mkdir(parents=True)
    (Path(spec.out_dir) / "summary.json").write_text('{"status": "succeeded", "final_return": 9.5}')
    executor.exit(run["id"], 0)
    done = wait_status(client, run["id"], "succeeded")
    assert done["final_return"] == 9.5


def test_clean_exit_without_any_result_is_failed(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    started(executor, run["id"])
    executor.exit(run["id"], 0)
    done = wait_status(client, run["id"], "failed")
    assert "without reporting a result" in done["error"]


def test_restart_marks_orphans_crashed_and_adopts_live_workers(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, max_workers=3)
    first = FakeExecutor(outlive=True)
    with TestClient(create_app(settings, first)) as client:
        ids = [
            client.post("/api/runs", json={**MINIMAL_RUN, "seed": i}).json()["id"] for i in range(3)
        ]
        wait_for(lambda: first.running() == ids)
    # the server is gone; run 0's worker died meanwhile, run 1's lives, run 2 finished to disk
    spec2 = first.specs[ids[2]]
    Path(spec2.out_dir).mkdir(parents=True)
    (Path(spec2.out_dir) / "summary.json").write_text(
        '{"status": "succeeded", "final_return": 1.0}'
    )
    second = FakeExecutor(outlive=True)
    second.adoptable = {f"fake:{ids[1]}"}
    with TestClient(create_app(settings, second)) as client:
        assert client.get(f"/api/runs/{ids[0]}").json()["status"] == "crashed"
        assert "server restarted" in client.get(f"/api/runs/{ids[0]}").json()["error"]
        assert client.get(f"/api/runs/{ids[1]}").json()["status"] == "running"
        assert client.get(f"/api/runs/{ids[2]}").json()["status"] == "succeeded"
        # the adopted worker goes on reporting with its token and ends normally
        token = first.specs[ids[1]].token
        assert ingest(client, ids[1], token, {"result": {"status": "succeeded"}}).status_code == 200
        second.exits[f"fake:{ids[1]}"] = WorkerExit(None, "the adopted worker exited")
        wait_status(client, ids[1], "succeeded")


def test_workers_that_cannot_outlive_the_server_are_closed_out(tmp_path: Path) -> None:
    executor = FakeExecutor(outlive=False)
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings, executor)) as client:
        run = client.post("/api/runs", json=MINIMAL_RUN).json()
        started(executor, run["id"])
    with TestClient(create_app(settings, FakeExecutor())) as client:
        done = client.get(f"/api/runs/{run['id']}").json()
        assert done["status"] == "crashed" and "shut down" in done["error"]


def test_executor_start_failure_fails_the_run(client: TestClient, executor: FakeExecutor) -> None:
    def broken(spec):  # type: ignore[no-untyped-def]
        raise OSError("no more processes")

    executor.start = broken  # type: ignore[method-assign]
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    done = wait_status(client, run["id"], "failed")
    assert "could not start a worker: no more processes" in done["error"]


def test_analysis_job_of_an_uploaded_dataset(client: TestClient, executor: FakeExecutor) -> None:
    # given an uploaded dataset
    ds = upload(client, dataset_bytes()).json()
    # when an analysis is submitted
    resp = client.post("/api/analyses", json={"dataset_id": ds["id"], "config": {"k_max": 6}})
    assert resp.status_code == 201, resp.text
    job = resp.json()
    assert job["kind"] == "analysis" and job["config"]["options"] == {"k_max": 6}
    spec = started(executor, job["id"])
    assert spec.kind == "analysis" and spec.entry.endswith(":run_analysis")
    assert Path(spec.config["dataset_path"]).is_file()
    # and the worker reports the analysis
    result = {
        "format": "ilpo-analysis",
        "table1": {"state_action": 0.9, "transition_action": 0.2, "samples": 50},
        "selection": {"k": [2, 3], "transitions_vs_clusters": [0.5, 0.4], "chosen_k": 3},
        "clusterability": {"message": "clusterable", "recommendation": "ilpo-mp"},
        "figures": {"pca": {"x": list(range(3000))}},
    }
    ingest(client, job["id"], spec.token, {"result": result})
    executor.exit(job["id"], 0)
    done = wait_status(client, job["id"], "succeeded", path="analyses")
    # then the figures' data are served and the job row keeps the headline only
    assert done["summary"]["selection"]["chosen_k"] == 3 and "figures" not in done["summary"]
    base = f"/api/analyses/{job['id']}"
    assert client.get(f"{base}/figures/table1").json()["transition_action"] == 0.2
    assert client.get(f"{base}/figures/selection").json()["chosen_k"] == 3
    assert len(client.get(f"{base}/figures/pca").json()["x"]) == 3000
    assert client.get(f"{base}/figures/distance_matrices").status_code == 404
    assert client.get(f"{base}/figures/secrets").status_code == 422
    assert client.get(f"{base}/result").json()["format"] == "ilpo-analysis"
    # analyses and runs do not mix
    assert client.get(f"/api/runs/{job['id']}").status_code == 404
    assert client.get("/api/analyses").json()["total"] == 1
    assert client.get("/api/runs").json()["total"] == 0


def test_analysis_requests_are_validated(client: TestClient) -> None:
    assert client.post("/api/analyses", json={}).status_code == 422
    assert client.post("/api/analyses", json={"dataset_id": 99}).status_code == 422
    both = {"dataset_id": 1, "recording": {"env": "CartPole-v1"}}
    assert client.post("/api/analyses", json=both).status_code == 422
    bad = client.post(
        "/api/analyses",
        json={"recording": {"env": "CartPole-v1"}, "config": {"k_min": 9, "k_max": 3}},
    )
    assert bad.status_code == 422 and "k_min" in bad.json()["detail"][0]["msg"]
    unknown = client.post(
        "/api/analyses", json={"recording": {"env": "CartPole-v1"}, "config": {"nope": 1}}
    )
    assert unknown.status_code == 422 and unknown.json()["detail"][0]["loc"] == [
        "body",
        "config.nope",
    ]
    ok = client.post("/api/analyses", json={"recording": {"env": "MountainCar-v0", "size": 500}})
    assert ok.status_code == 201 and ok.json()["config"]["recording"]["size"] == 500


def test_analysis_without_result_has_no_figures(client: TestClient, executor: FakeExecutor) -> None:
    job = client.post("/api/analyses", json={"recording": {"env": "CartPole-v1"}}).json()
    started(executor, job["id"])
    assert client.get(f"/api/analyses/{job['id']}/figures/selection").status_code == 404
    assert client.post(f"/api/analyses/{job['id']}/cancel").status_code == 202
    wait_status(client, job["id"], "cancelled", path="analyses", timeout=5)
    assert client.delete(f"/api/analyses/{job['id']}").status_code == 204


def test_analysis_stream_and_logs(client: TestClient, executor: FakeExecutor) -> None:
    job = client.post("/api/analyses", json={"recording": {"env": "CartPole-v1"}}).json()
    spec = started(executor, job["id"])
    Path(spec.log_path).write_text("analysing\n")
    ingest(client, job["id"], spec.token, {"result": {"selection": {"chosen_k": 2}}})
    executor.exit(job["id"], 0)
    wait_status(client, job["id"], "succeeded", path="analyses")
    text = client.get(f"/api/analyses/{job['id']}/stream").text
    assert "event: hello" in text and "event: end" in text
    logs = client.get(f"/api/analyses/{job['id']}/logs").json()
    assert logs["text"] == "analysing\n"
    assert [e["kind"] for e in logs["events"]][:2] == ["status", "status"]
