"""What the dashboard's pages need without polling: ``GET /api/runs?ids=``, the runs' ``live``
flags, and the all-jobs stream ``/api/stream`` (status, throttled progress, events, and the
metrics of followed jobs)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    ingest,
    read_sse,
    started,
    wait_for,
    wait_status,
)
from fastapi.testclient import TestClient
from sqlalchemy import event

from app.broker import ALL, Throttle
from app.service import ALL_PROGRESS_INTERVAL


def running(client: TestClient, executor: FakeExecutor, seed: int = 0) -> tuple[int, str]:
    run = client.post("/api/runs", json={**MINIMAL_RUN, "seed": seed}).json()
    return run["id"], started(executor, run["id"]).token


def all_stream(
    client: TestClient, worker: Callable[[], None], path: str = "/api/stream"
) -> list[tuple[str, Any]]:
    """Reads ``path`` while ``worker`` runs in a thread; then waits for the throttled
    progress to go out and ends the stream (the broker's shutdown message)."""
    studio = client.app.state.studio  # type: ignore[attr-defined]
    failure: list[BaseException] = []

    def run() -> None:
        try:
            wait_for(lambda: studio.broker.subscribers(ALL) >= 1)
            worker()
            wait_for(lambda: studio.all_progress.waiting() == 0)
        except BaseException as exc:  # reported by the test, not lost in the thread
            failure.append(exc)
        finally:
            studio.broker.close()

    thread = threading.Thread(target=run)
    thread.start()
    text = client.get(path).text
    thread.join()
    if failure:
        raise failure[0]
    return read_sse(text)


# ----------------------------------------------------------------------------- ?ids=


def test_list_filters_by_ids(client: TestClient) -> None:
    ids = [client.post("/api/runs", json={**MINIMAL_RUN, "seed": i}).json()["id"] for i in range(5)]
    # when
    page = client.get("/api/runs", params={"ids": f"{ids[0]},{ids[2]},{ids[4]}"}).json()
    # then
    assert [r["id"] for r in page["items"]] == [ids[4], ids[2], ids[0]]
    assert page["total"] == 3 and page["limit"] == 3  # the limit defaults to the ids' number
    # repeated, duplicated, unknown ids and other filters combine
    repeated = client.get("/api/runs", params=[("ids", str(ids[1])), ("ids", f"{ids[3]},{ids[1]}")])
    assert sorted(r["id"] for r in repeated.json()["items"]) == [ids[1], ids[3]]
    unknown = client.get("/api/runs", params={"ids": f"{ids[1]},9999"}).json()
    assert [r["id"] for r in unknown["items"]] == [ids[1]] and unknown["total"] == 1
    none = client.get("/api/runs", params={"ids": str(ids[0]), "method": "ilpo"}).json()
    assert none["items"] == [] and none["total"] == 0
    paged = client.get("/api/runs", params={"ids": ",".join(map(str, ids)), "limit": 2}).json()
    assert len(paged["items"]) == 2 and paged["total"] == 5
    assert client.get("/api/runs").json()["limit"] == 50


def test_bad_ids_are_422(client: TestClient) -> None:
    client.post("/api/runs", json=MINIMAL_RUN)
    for bad in ("abc", "0", "-1", "1.5", "1,x", "", ",", "١", "1" * 50, str(2**63)):
        resp = client.get("/api/runs", params={"ids": bad})
        assert resp.status_code == 422, bad
        assert resp.json()["detail"][0]["loc"] == ["query", "ids"], bad
    unknown = client.get("/api/runs", params={"ids": str(2**63 - 1)})
    assert unknown.status_code == 200 and unknown.json()["items"] == []
    many = ",".join(str(i) for i in range(1, 502))
    resp = client.get("/api/runs", params={"ids": many})
    assert resp.status_code == 422 and "at most 500" in resp.json()["detail"][0]["msg"]
    ok = client.get("/api/runs", params={"ids": ",".join(str(i) for i in range(1, 501))})
    assert ok.status_code == 200 and ok.json()["total"] == 1
    assert client.get("/api/runs", params={"ids": "1", "limit": 501}).status_code == 422


# ----------------------------------------------------------------------------- live flags


def test_runs_carry_live_flags_from_the_series_summaries(
    client: TestClient, executor: FakeExecutor
) -> None:
    # given a run that logged the collapse signal, and one that logged nothing
    run_id, token = running(client, executor)
    quiet = client.post("/api/runs", json={**MINIMAL_RUN, "seed": 1}).json()
    assert quiet["live"] == {"unique_latents": None, "collapsed": None, "alarm": None}
    points = [
        {"step": 10, "metrics": {"latent/unique_latents": 3.0, "latent/collapsed": 0.0}},
        {"step": 20, "metrics": {"latent/unique_latents": 1.0, "latent/collapsed": 1.0}},
    ]
    assert ingest(client, run_id, token, {"points": points}).status_code == 200
    # then the run, the list and the stream's hello show the last values
    live = {"unique_latents": 1.0, "collapsed": True, "alarm": None}
    assert client.get(f"/api/runs/{run_id}").json()["live"] == live
    items = {r["id"]: r for r in client.get("/api/runs").json()["items"]}
    assert items[run_id]["live"] == live
    assert items[quiet["id"]]["live"] == {"unique_latents": None, "collapsed": None, "alarm": None}
    # recovered, and a null (NaN) unique count
    ingest(client, run_id, token, {"points": [{"step": 30, "metrics": {
        "latent/unique_latents": None, "latent/collapsed": 0.0}}]})  # fmt: skip
    assert client.get(f"/api/runs/{run_id}").json()["live"] == {
        "unique_latents": None,
        "collapsed": False,
        "alarm": None,
    }
    # the combined alarm (a quorum of window signals) flags the run before the unique latents
    ingest(client, run_id, token, {"points": [{"step": 40, "metrics": {
        "latent/unique_latents": 2.0, "latent/collapsed": 0.0, "latent/alarm": 1.0}}]})  # fmt: skip
    assert client.get(f"/api/runs/{run_id}").json()["live"] == {
        "unique_latents": 2.0,
        "collapsed": True,
        "alarm": True,
    }


def test_the_list_reads_live_flags_in_one_query(client: TestClient, executor: FakeExecutor) -> None:
    for seed in range(6):
        run_id, token = running(client, executor, seed)
        ingest(client, run_id, token, {"points": [{"step": 1, "metrics": {
            "latent/unique_latents": float(seed), "other": 1.0}}],
            "result": {"status": "succeeded"}})  # fmt: skip
        executor.exit(run_id, 0)
        wait_status(client, run_id, "succeeded")  # a free slot for the next one
    engine = client.app.state.studio.db.engine  # type: ignore[attr-defined]
    statements: list[str] = []

    def record(_conn: Any, _cursor: Any, statement: str, *_: Any) -> None:
        statements.append(statement)

    event.listen(engine, "before_cursor_execute", record)
    try:
        page = client.get("/api/runs").json()
    finally:
        event.remove(engine, "before_cursor_execute", record)
    assert len(page["items"]) == 6
    assert sorted(r["live"]["unique_latents"] for r in page["items"]) == [0, 1, 2, 3, 4, 5]
    assert sum("metric_series" in s for s in statements) == 1, statements


def test_openapi_documents_live_and_ids(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    assert "live" in schema["components"]["schemas"]["RunPublic"]["properties"]
    params = {p["name"] for p in schema["paths"]["/api/runs"]["get"]["parameters"]}
    assert {"ids", "limit", "status"} <= params
    stream = {p["name"] for p in schema["paths"]["/api/stream"]["get"]["parameters"]}
    assert {"follow", "keys"} <= stream


# ----------------------------------------------------------------------------- /api/stream


def test_all_stream_forwards_throttled_progress_with_job_ids(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, token = running(client, executor)
    other_id, other_token = running(client, executor, seed=1)
    timing: dict[str, float] = {}
    per_run: list[str] = []

    def follow_run() -> None:  # the run's own stream, read at the same time
        per_run.append(client.get(f"/api/runs/{run_id}/stream").text)

    reader = threading.Thread(target=follow_run)

    def worker() -> None:
        studio = client.app.state.studio  # type: ignore[attr-defined]
        reader.start()
        wait_for(lambda: studio.broker.subscribers(run_id) >= 1)
        t0 = time.monotonic()
        seq = 0
        for step in range(1, 31):  # 30 reports as fast as ingest goes
            seq += 1
            ingest(client, run_id, token, {"seq": seq, "points": [
                {"step": step, "metrics": {"latent/unique_latents": 2.0}}],
                "progress": {"phase": "latent", "step": step, "total": 30}})  # fmt: skip
        timing["latent"] = time.monotonic() - t0
        ingest(client, other_id, other_token, {"progress": {"phase": "latent", "step": 1}})
        # a phase change goes out at once, even right after a forwarded message
        wait_for(lambda: studio.all_progress.waiting() == 0)
        for step in (1, 2, 3):
            seq += 1
            ingest(client, run_id, token, {"seq": seq, "progress": {
                "phase": "remap", "step": step, "total": 3}})  # fmt: skip
        wait_for(lambda: studio.all_progress.waiting() == 0)
        ingest(client, run_id, token, {"seq": seq + 1, "result": {"status": "succeeded"}})
        executor.exit(run_id, 0)
        wait_status(client, run_id, "succeeded")
        reader.join(10)

    events = all_stream(client, worker)
    progress = [d for e, d in events if e == "progress"]
    mine = [d for d in progress if d["job_id"] == run_id]
    latent = [d for d in mine if d["phase"] == "latent"]
    # throttled: the first at once, then at most one per interval, the last one trailing
    assert 2 <= len(latent) <= 2 + timing["latent"] / ALL_PROGRESS_INTERVAL, latent
    assert latent[0]["step"] == 1 and latent[-1]["step"] == 30
    assert latent[-1]["fraction"] == 1.0 and latent[-1]["total"] == 30
    assert [d["step"] for d in latent] == sorted(d["step"] for d in latent)
    assert latent[-1]["live"] == {"unique_latents": 2.0}  # what the writer holds
    remap = [d["step"] for d in mine if d["phase"] == "remap"]
    assert remap[0] == 1 and remap[-1] == 3 and len(remap) <= 3
    assert [d["job_id"] for d in progress if d["job_id"] != run_id] == [other_id]
    # status changes still come, with the job (and its live flags)
    statuses = [d for e, d in events if e == "status" and d["id"] == run_id]
    assert statuses[-1]["status"] == "succeeded"
    assert statuses[-1]["live"] == {"unique_latents": 2.0, "collapsed": None, "alarm": None}
    # no metrics unless asked for; the run's own stream keeps every progress message
    assert "metrics" not in {e for e, _ in events}
    own = [d for e, d in read_sse(per_run[0]) if e == "progress"]
    assert [d["step"] for d in own] == [*range(1, 31), 1, 2, 3]
    assert all("live" not in d for d in own)
    assert client.app.state.studio.all_progress.waiting() == 0  # type: ignore[attr-defined]


def test_all_stream_forwards_events_with_job_ids(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, token = running(client, executor)
    other_id, other_token = running(client, executor, seed=1)
    kinds = ["phase", "info", "collapse", "recovered", "warning", "custom"]

    def worker() -> None:
        ingest(client, run_id, token, {"events": [
            {"kind": k, "message": f"{k} message"} for k in kinds]})  # fmt: skip
        ingest(client, other_id, other_token, {"events": [{"kind": "collapse", "message": "c"}]})

    events = [d for e, d in all_stream(client, worker) if e == "event"]
    assert [(d["job_id"], d["kind"]) for d in events] == [
        (run_id, "phase"), (run_id, "info"), (run_id, "collapse"), (run_id, "recovered"),
        (run_id, "warning"), (other_id, "collapse"),
    ]  # fmt: skip
    assert events[2]["message"] == "collapse message" and isinstance(events[2]["time"], float)
    # the run's own stream has every kind
    stored = client.get(f"/api/runs/{run_id}/events").json()
    assert [e["kind"] for e in stored if e["kind"] != "status"] == kinds


def test_all_stream_follows_the_metrics_of_chosen_jobs(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, token = running(client, executor)
    other_id, other_token = running(client, executor, seed=1)

    def worker() -> None:
        for rid, tok in ((run_id, token), (other_id, other_token)):
            ingest(client, rid, tok, {"points": [{"step": 5, "metrics": {
                "eval/return": 10.0, "latent/loss_min": 0.5}}]})  # fmt: skip
            ingest(client, rid, tok, {"points": [{"step": 6, "metrics": {"latent/loss_min": 0.4}}]})
            ingest(client, rid, tok, {"points": [{"step": 7, "metrics": {"eval/return": 12.0}}]})

    path = f"/api/stream?follow={run_id}&keys=eval/return,latent/unique_*"
    metrics = [d for e, d in all_stream(client, worker, path) if e == "metrics"]
    # only the followed job, only the keys asked for, batches without them skipped
    assert metrics == [
        {"job_id": run_id, "series": {"eval/return": {"steps": [5], "values": [10.0]}}},
        {"job_id": run_id, "series": {"eval/return": {"steps": [7], "values": [12.0]}}},
    ]

    # every key without keys=
    def more() -> None:
        ingest(client, run_id, token, {"points": [{"step": 8, "metrics": {"a": 1.0, "b": 2.0}}]})

    path = f"/api/stream?follow={run_id},{other_id}"
    everything = [d for e, d in all_stream(client, more, path) if e == "metrics"]
    assert everything == [
        {"job_id": run_id, "series": {"a": {"steps": [8], "values": [1.0]},
                                      "b": {"steps": [8], "values": [2.0]}}},
    ]  # fmt: skip
    studio = client.app.state.studio  # type: ignore[attr-defined]
    assert studio.broker.subscribers(ALL) == 0 and not studio.broker._followers


def test_all_stream_refuses_bad_follow_ids(client: TestClient) -> None:
    for bad in ("x", "0", "1,-2"):
        resp = client.get("/api/stream", params={"follow": bad})
        assert resp.status_code == 422, bad
        assert resp.json()["detail"][0]["loc"] == ["query", "follow"]


def test_throttle_keeps_the_latest_and_never_reorders() -> None:
    class Recorder:
        def __init__(self) -> None:
            self.sent: list[tuple[int, dict[str, Any]]] = []

        def publish(self, topic: int, message: dict[str, Any]) -> None:
            self.sent.append((topic, message))

    broker = Recorder()
    throttle = Throttle(broker, ALL, 0.2)  # type: ignore[arg-type]
    try:
        assert throttle.offer(1, {"n": 1}) is True  # the first at once
        assert throttle.offer(1, {"n": 2}) is False  # too soon: waits ...
        assert throttle.offer(1, {"n": 3}) is False  # ... and is replaced by the newer one
        assert throttle.offer(2, {"n": 10}) is True  # other keys are independent
        wait_for(lambda: throttle.waiting() == 0, timeout=2)
        assert [m["n"] for _, m in broker.sent] == [1, 10, 3]
        assert throttle.offer(1, {"n": 4}) is False
        assert throttle.offer(1, {"n": 5}, force=True) is True  # at once, the waiting one dropped
        assert [m["n"] for _, m in broker.sent] == [1, 10, 3, 5]
        assert throttle.offer(1, {"n": 6}) is False
        throttle.forget(1)  # its job ended: nothing of it goes out any more
        time.sleep(0.3)
        assert [m["n"] for _, m in broker.sent] == [1, 10, 3, 5]
        assert throttle.offer(1, {"n": 7}) is True  # forgotten: like a new key
        assert {t for t, _ in broker.sent} == {ALL}
    finally:
        throttle.close()
    assert throttle.offer(1, {"n": 8}) is False and broker.sent[-1][1]["n"] == 7
