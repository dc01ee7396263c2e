"""The ingest endpoint, metric reads (raw and downsampled), SSE, external runs, the client."""

from __future__ import annotations

import json
import math
import random
import threading
import time
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    check_buckets,
    ingest,
    make_settings,
    started,
    wait_for,
    wait_status,
)
from fastapi.testclient import TestClient
from hypothesis import given
from hypothesis import settings as examples
from hypothesis import strategies as st

from app.main import create_app
from app.rollup import SeriesState, add_points, bucketize, bucketize_points


def running(client: TestClient, executor: FakeExecutor) -> tuple[int, str]:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    return run["id"], started(executor, run["id"]).token


def test_ingest_needs_the_jobs_own_token(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    other_id, other_token = running(client, executor)
    body = {"points": [{"step": 1, "metrics": {"a": 1.0}}]}
    assert client.post(f"/api/ingest/{run_id}", json=body).status_code == 401
    assert ingest(client, run_id, "wrong", body).status_code == 401
    assert ingest(client, run_id, other_token, body).status_code == 401
    assert ingest(client, 999, token, body).status_code == 404
    ok = ingest(client, run_id, token, body)
    assert ok.status_code == 200
    assert ok.json() == {"accepted": 1, "duplicate": False, "stop": False, "status": "running"}
    # X-ILPO-Token works too
    alt = client.post(f"/api/ingest/{other_id}", json=body, headers={"X-ILPO-Token": other_token})
    assert alt.status_code == 200


def test_ingest_stores_points_progress_events_and_heartbeat(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, token = running(client, executor)
    assert client.get(f"/api/runs/{run_id}").json()["last_heartbeat"] is None  # not heard from
    before = time.time()
    batch = {
        "seq": 1,
        "points": [
            {"step": s, "metrics": {"latent/loss_min": 1 / s, "latent/unique_latents": 3}}
            for s in range(1, 11)
        ],
        "progress": {"phase": "latent", "step": 10, "total": 40},
        "events": [{"kind": "collapse", "message": "one latent for 500 batches"}],
    }
    assert ingest(client, run_id, token, batch).json()["accepted"] == 20
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["progress"] == {"phase": "latent", "step": 10, "total": 40, "fraction": 0.25}
    assert run["metric_points"] == 20 and run["last_heartbeat"] > before
    keys = {s["key"]: s for s in client.get(f"/api/runs/{run_id}/metrics/keys").json()}
    assert keys["latent/loss_min"]["count"] == 10 and keys["latent/loss_min"][
        "min"
    ] == pytest.approx(0.1)
    assert keys["latent/unique_latents"]["last_value"] == 3
    events = client.get(f"/api/runs/{run_id}/events").json()
    assert events[-1]["kind"] == "collapse"


def test_retried_batch_is_not_stored_twice(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    batch = {"seq": 5, "points": [{"step": 1, "metrics": {"a": 1.0}}]}
    assert ingest(client, run_id, token, batch).json()["accepted"] == 1
    again = ingest(client, run_id, token, batch).json()
    assert again["duplicate"] is True and again["accepted"] == 0
    assert ingest(client, run_id, token, {**batch, "seq": 4}).json()["duplicate"] is True
    assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == 1


def test_ingest_refused_after_the_job_ended(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    executor.exit(run_id, 0)
    wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["status"] != "running")
    assert ingest(client, run_id, token, {}).status_code == 409


def test_malformed_and_oversized_batches(tmp_path: Any) -> None:
    settings = make_settings(tmp_path, ingest_limit=4096)
    executor = FakeExecutor()
    with TestClient(create_app(settings, executor)) as client:
        run_id, token = running(client, executor)
        headers = {"Authorization": f"Bearer {token}"}
        bad = client.post(f"/api/ingest/{run_id}", content=b"{not json", headers=headers)
        assert bad.status_code == 422
        wrong = ingest(client, run_id, token, {"points": [{"step": "x", "metrics": {}}]})
        assert wrong.status_code == 422 and wrong.json()["detail"][0]["loc"][:2] == [
            "body",
            "points",
        ]
        big = {"points": [{"step": s, "metrics": {"a": 1.0}} for s in range(1000)]}
        assert ingest(client, run_id, token, big).status_code == 413
        long_key = {"points": [{"step": 1, "metrics": {"k" * 201: 1.0}}]}
        assert ingest(client, run_id, token, long_key).status_code == 422
        assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == 0


def test_nan_is_refused_and_null_is_stored(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    headers = {"Authorization": f"Bearer {token}"}
    nan = '{"points": [{"step": 1, "metrics": {"a": NaN}}]}'
    assert client.post(f"/api/ingest/{run_id}", content=nan, headers=headers).status_code == 422
    null = '{"points": [{"step": 1, "metrics": {"a": null}}, {"step": 2, "metrics": {"a": 1}}]}'
    assert client.post(f"/api/ingest/{run_id}", content=null, headers=headers).status_code == 200
    series = client.get(f"/api/runs/{run_id}/metrics").json()["series"]["a"]
    assert series["values"] == [None, 1.0]


def test_raw_reads_with_after_before_and_globs(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    points = [
        {"step": s, "metrics": {"latent/usage/0": s, "latent/usage/1": -s, "remap/loss": s / 2}}
        for s in range(1, 101)
    ]
    ingest(client, run_id, token, {"points": points})
    got = client.get(
        f"/api/runs/{run_id}/metrics", params={"keys": "latent/usage/*", "after": 90, "before": 95}
    ).json()
    assert set(got["series"]) == {"latent/usage/0", "latent/usage/1"}
    s0 = got["series"]["latent/usage/0"]
    assert s0["steps"] == [91, 92, 93, 94, 95] and s0["values"] == [91, 92, 93, 94, 95]
    assert s0["downsampled"] is False and s0["min"] is None
    both = client.get(
        f"/api/runs/{run_id}/metrics", params=[("keys", "remap/loss"), ("keys", "latent/usage/1")]
    ).json()
    assert set(both["series"]) == {"remap/loss", "latent/usage/1"}
    assert client.get(f"/api/runs/{run_id}/metrics", params={"max_points": 1}).status_code == 422


def test_downsampled_reads_are_exact_per_bucket(client: TestClient, executor: FakeExecutor) -> None:
    # given a 10,000-point series sent in uneven batches
    run_id, token = running(client, executor)
    rng = random.Random(0)
    series = [(s * 3, rng.uniform(-1, 1)) for s in range(10_000)]
    i, seq = 0, 0
    while i < len(series):
        n = rng.randint(1, 1500)
        seq += 1
        chunk = [{"step": s, "metrics": {"x": v}} for s, v in series[i : i + n]]
        ingest(client, run_id, token, {"seq": seq, "points": chunk})
        i += n
    # when read with several ranges and resolutions, then every bucket is exact
    for after, before, max_points in [
        (None, None, 1000), (None, None, 37), (1234, None, 500), (-5, 15_001, 250),
        (20_000, 20_500, 100), (29_000, None, 20),
    ]:  # fmt: skip
        params: dict[str, Any] = {"keys": "x", "max_points": max_points}
        if after is not None:
            params["after"] = after
        if before is not None:
            params["before"] = before
        got = client.get(f"/api/runs/{run_id}/metrics", params=params).json()["series"]["x"]
        lo = -(2**62) if after is None else after
        hi = 2**62 if before is None else before
        n_inside = sum(1 for s, _ in series if lo < s <= hi)
        if n_inside <= max_points:
            assert got["downsampled"] is False and len(got["steps"]) == n_inside
            continue
        # buckets partition the range into consecutive step intervals (prev step, step]:
        # each reports exactly the last value, min and max of its own points
        assert max_points // 3 <= len(got["steps"]) <= max_points, len(got["steps"])
        check_buckets(got, [(s, v) for s, v in series if lo < s <= hi], max_points, lo)


def test_rollup_blocks_equal_their_points() -> None:
    rng = random.Random(1)
    state = SeriesState(id=1)
    rows: dict[tuple[int, int], tuple] = {}
    pts = [(s, rng.random() if rng.random() > 0.05 else None) for s in range(20_000)]
    i = 0
    while i < len(pts):
        n = rng.randint(1, 700)
        inserts, updates = add_points(state, pts[i : i + n])
        for r in inserts:
            assert (r[1], r[2]) not in rows
            rows[(r[1], r[2])] = r
        for r in updates:
            assert (r[1], r[2]) in rows
            rows[(r[1], r[2])] = r
        i += n
    assert state.n == 20_000 and state.last_step == 19_999
    for (level, block), r in rows.items():
        size = 16**level
        seg = pts[block * size : (block + 1) * size]
        vals = [v for _, v in seg if v is not None]
        assert r[3:6] == (len(seg), seg[0][0], seg[-1][0])
        assert r[6] == seg[-1][1]
        assert r[7] == (min(vals) if vals else None) and r[8] == (max(vals) if vals else None)


def test_bucketize_merges_units_by_step() -> None:
    units = [(1, s, s, float(s), float(s), float(s)) for s in range(10)]
    steps, values, mins, maxs, count = bucketize(units, 5)
    assert steps == [1, 3, 5, 7, 9] and values == [1.0, 3.0, 5.0, 7.0, 9.0]
    assert mins == [0.0, 2.0, 4.0, 6.0, 8.0] and maxs == values and count == 10
    assert bucketize([], 5) == ([], [], [], [], 0)


@examples(max_examples=200, deadline=None)  # hypothesis; `settings` is the fixture
@given(
    st.integers(-(2**63), 2**63 - 1),
    st.lists(
        st.tuples(st.integers(0, 40), st.one_of(st.none(), st.floats(-9, 9), st.just(-0.0))),
        min_size=1,
        max_size=300,
    ),
    st.integers(2, 50),
)
def test_bucketize_points_is_bucketize_of_single_point_units(
    start: int, gaps: list[tuple[int, float | None]], max_points: int
) -> None:
    """The raw-point path of a downsampled read (no unit per point) gives the same buckets."""
    points, step = [], start
    for gap, value in gaps:
        step += gap
        if step > 2**63 - 1:
            break
        points.append((step, value))
    units = [(1, s, s, v, v, v) for s, v in points]
    assert repr(bucketize_points(points, max_points)) == repr(bucketize(units, max_points))


def read_sse(text: str) -> list[tuple[str, Any]]:
    out = []
    for block in text.split("\n\n"):
        lines = [ln for ln in block.splitlines() if not ln.startswith(":")]
        event = next((ln[7:] for ln in lines if ln.startswith("event: ")), None)
        data = next((ln[6:] for ln in lines if ln.startswith("data: ")), None)
        if event:
            out.append((event, json.loads(data) if data else None))
    return out


def test_sse_stream_of_a_finished_run(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    ingest(
        client,
        run_id,
        token,
        {"points": [{"step": 1, "metrics": {"a": 1.0}}], "result": {"status": "succeeded"}},
    )
    executor.exit(run_id, 0)
    wait_status(client, run_id, "succeeded")
    resp = client.get(f"/api/runs/{run_id}/stream")
    assert resp.headers["content-type"].startswith("text/event-stream")
    events = read_sse(resp.text)
    assert [e for e, _ in events] == ["hello", "end"]
    hello = events[0][1]
    assert hello["job"]["status"] == "succeeded" and hello["series"][0]["key"] == "a"


def test_sse_stream_follows_a_live_run(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    sub_count = client.app.state.studio.broker.subscribers  # type: ignore[attr-defined]

    def worker() -> None:
        wait_for(lambda: sub_count(run_id) >= 1)  # the stream is connected
        ingest(
            client,
            run_id,
            token,
            {"seq": 1, "points": [{"step": 5, "metrics": {"latent/unique_latents": 2}}]},
        )
        ingest(
            client, run_id, token, {"seq": 2, "progress": {"phase": "remap", "step": 1, "total": 2}}
        )
        ingest(client, run_id, token, {"seq": 3, "events": [{"kind": "info", "message": "hi"}]})
        ingest(client, run_id, token, {"seq": 4, "result": {"status": "succeeded"}})
        executor.exit(run_id, 0)

    thread = threading.Thread(target=worker)
    thread.start()
    text = client.get(f"/api/runs/{run_id}/stream").text  # returns when the stream ends
    thread.join()
    events = read_sse(text)
    names = [e for e, _ in events]
    assert names[0] == "hello" and names[-1] == "end"
    metrics = next(d for e, d in events if e == "metrics")
    assert metrics["series"]["latent/unique_latents"] == {"steps": [5], "values": [2.0]}
    assert next(d for e, d in events if e == "progress")["fraction"] == 0.5
    assert next(d for e, d in events if e == "event")["message"] == "hi"
    assert [d["status"] for e, d in events if e == "status"][-1] == "succeeded"
    assert sub_count(run_id) == 0


def test_external_run_logs_through_ingest(client: TestClient) -> None:
    # given an external run
    created = client.post("/api/runs/external", json={"name": "my script", "config": {"lr": 0.1}})
    assert created.status_code == 201
    body = created.json()
    run_id, token = body["run"]["id"], body["ingest_token"]
    assert body["run"]["status"] == "running" and body["run"]["external"] is True
    assert body["ingest_url"] == f"/api/ingest/{run_id}"
    # when it logs and ends itself
    ingest(client, run_id, token, {"points": [{"step": 1, "metrics": {"train/loss": 0.5}}]})
    reply = ingest(client, run_id, token, {"final": "succeeded", "result": {"final_return": 3.0}})
    # then
    assert reply.json()["status"] == "succeeded"
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "succeeded" and run["final_return"] == 3.0
    assert run["config"] == {"lr": 0.1} and run["name"] == "my script"
    assert client.post("/api/runs/external", json={"name": ""}).status_code == 422


def test_final_is_ignored_for_managed_runs(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    assert ingest(client, run_id, token, {"final": "succeeded"}).json()["status"] == "running"


def test_silent_external_run_is_crashed(tmp_path: Any) -> None:
    settings = make_settings(tmp_path, heartbeat_timeout=0.3)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        run = client.post("/api/runs/external", json={"name": "quiet"}).json()["run"]
        done = wait_status(client, run["id"], "crashed", timeout=5)
        assert "no data or heartbeat" in done["error"]


def test_studio_sink_batches_and_sees_stop(tmp_path: Any) -> None:
    """The worker-side sink against the real endpoint (TestClient as its HTTP client)."""
    from app.client import StudioSink

    executor = FakeExecutor()
    with TestClient(create_app(make_settings(tmp_path, cancel_grace=60), executor)) as client:
        _sink_session(client, executor, StudioSink)


def _sink_session(client: TestClient, executor: FakeExecutor, StudioSink: Any) -> None:
    run_id, token = running(client, executor)
    sink = StudioSink("http://testserver", run_id, token, flush_interval=0.05, client=client)
    sink.start()
    for step in range(1, 2001):
        sink.write(step, {"a": step, "b": math.nan})
    assert sink.flush(timeout=10)
    assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == 4000
    client.post(f"/api/runs/{run_id}/cancel")
    wait_for(lambda: sink.stop_requested.is_set(), timeout=5)
    sink.close()
    assert sink.finish(result={"status": "stopped", "x": math.inf})
    summary = client.get(f"/api/runs/{run_id}").json()["summary"]
    assert (summary["status"], summary["x"]) == ("stopped", None)
    sink._closing = True  # the TestClient is the caller's: do not close it (shutdown would)


def test_a_run_result_that_is_not_a_run_summary_is_refused(
    client: TestClient, executor: FakeExecutor
) -> None:
    # A run's result is read as ilpo.summary.RunSummary everywhere: a malformed one is a 422,
    # and the run keeps no summary (the run page would otherwise fail to render it).
    run = client.post("/api/runs", json={"env": "CartPole-v1"}).json()
    spec = started(executor, run["id"])
    bad = {"result": {"status": "exploded", "final_return": "lots"}}
    response = ingest(client, run["id"], spec.token, bad)
    assert response.status_code == 422
    assert client.get(f"/api/runs/{run['id']}").json()["summary"] is None
