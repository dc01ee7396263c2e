"""Issue 9 regressions with real server and worker processes (the fake pipeline).

Short configured intervals (heartbeat timeout of a few seconds, a 2 s report budget) keep
them quick; every wait is generous, for a loaded 2-core machine. The fake pipeline journals
to out/metrics.jsonl as the real one does (test_app_e2e checks the real run's journal).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, Server, is_worker, wait_for

FAST = {"FAKE_STEP_SLEEP": "0.02", "ILPO_STUDIO_HEARTBEAT_INTERVAL": "0.2"}


def long_run(steps: int, seed: int = 0) -> dict[str, Any]:
    return {**MINIMAL_RUN, "seed": seed, "remap": {"steps": steps}}


def reporting(server: Server, run_id: int, points: int) -> dict[str, Any]:
    def check() -> dict[str, Any] | None:
        run = server.run(run_id)
        return run if run["status"] == "running" and run["metric_points"] >= points else None

    return wait_for(check, timeout=60, interval=0.05)


def assert_complete(server: Server, run_id: int, steps: int) -> dict[str, Any]:
    """Succeeded, with every point the fake pipeline logged (2 per step, 1 eval)."""
    run = server.wait(run_id, ("succeeded", "failed", "crashed", "cancelled"), timeout=120)
    assert run["status"] == "succeeded", (run["status"], run["error"])
    assert run["metric_points"] == 2 * steps + 1
    keys = {k["key"]: k for k in server.http.get(f"/api/runs/{run_id}/metrics/keys").json()}
    assert keys["latent/loss_min"]["count"] == steps
    got = server.http.get(
        f"/api/runs/{run_id}/metrics", params={"keys": "latent/loss_min", "max_points": 10_000}
    ).json()["series"]["latent/loss_min"]
    assert got["steps"] == list(range(1, steps + 1))
    return run


def test_a_batch_of_10000_new_series_kills_no_healthy_run(servers: Callable[..., Server]) -> None:
    # given a run training with a short heartbeat timeout
    server = servers(fake=True, env={**FAST, "ILPO_STUDIO_HEARTBEAT_TIMEOUT": "5"}).start()
    steps = 400
    run = server.submit(long_run(steps))
    reporting(server, run["id"], points=20)
    # when an external script creates 10,000 series (and 10 points each) as fast as it can:
    # one batch of them is refused at once (the wire allows 2,000 keys a batch) ...
    created = server.http.post("/api/runs/external", json={"name": "wide"}).json()
    ext, token = created["run"]["id"], created["ingest_token"]
    auth = {"Authorization": f"Bearer {token}"}

    def batch(keys: range) -> list[dict[str, object]]:
        return [
            {"step": s, "metrics": {f"wide/{i}": float(i + s) for i in keys}} for s in range(10)
        ]

    whole = httpx.post(
        f"{server.url}/api/ingest/{ext}", json={"points": batch(range(10_000))}, headers=auth
    )
    assert whole.status_code == 422
    # ... so it sends five of 2,000
    t0 = time.monotonic()
    for seq, start in enumerate(range(0, 10_000, 2_000), start=1):
        reply = httpx.post(
            f"{server.url}/api/ingest/{ext}",
            json={"seq": seq, "points": batch(range(start, start + 2_000))},
            headers=auth,
            timeout=300,
        )
        assert reply.status_code == 200, reply.text
        assert reply.json()["accepted"] == 20_000
    took = time.monotonic() - t0
    # then the training run is not killed and loses nothing (the batches took {took:.1f} s)
    done = assert_complete(server, run["id"], steps)
    assert "heartbeat" not in (done["error"] or ""), took
    assert server.run(ext)["metric_points"] == 100_000


def test_an_outside_write_lock_longer_than_the_heartbeat_timeout(
    servers: Callable[..., Server],
) -> None:
    # given two runs training, with a 3 s heartbeat timeout
    server = servers(fake=True, env={**FAST, "ILPO_STUDIO_HEARTBEAT_TIMEOUT": "3"}).start()
    steps = 500
    runs = [server.submit(long_run(steps, seed=i)) for i in range(2)]
    for run in runs:
        reporting(server, run["id"], points=20)
    # when another process holds the database's write lock for 8 s
    held = threading.Event()

    def hold() -> None:
        conn = sqlite3.connect(server.data_dir / "studio.db", timeout=30, isolation_level=None)
        conn.execute("BEGIN IMMEDIATE")
        held.set()
        time.sleep(8)
        conn.execute("ROLLBACK")
        conn.close()

    holder = threading.Thread(target=hold)
    holder.start()
    assert held.wait(30)
    # then the server answers reads meanwhile, and shows the workers alive
    t0 = time.monotonic()
    while holder.is_alive():
        for run in runs:
            body = server.run(run["id"])
            assert body["status"] == "running", body["error"]
            assert time.time() - body["last_heartbeat"] < 3
        time.sleep(0.5)
    holder.join()
    assert time.monotonic() - t0 > 5
    # and both runs succeed with every point
    for run in runs:
        assert_complete(server, run["id"], steps)


def test_an_outage_longer_than_the_workers_retry_budget_is_backfilled(
    servers: Callable[..., Server],
) -> None:
    # given a run training, its workers retrying their report for 2 s at most
    env = {**FAST, "ILPO_STUDIO_REPORT_TIMEOUT": "2", "FAKE_STEP_SLEEP": "0.01"}
    first = servers(fake=True, env=env).start()
    steps = 400
    run = first.submit(long_run(steps))
    live = reporting(first, run["id"], points=20)
    pid = int(live["worker_ref"].split(":")[1])
    # when the server stops and stays down until the worker has finished and given up
    first.stop()
    wait_for(lambda: not is_worker(pid), timeout=120, interval=0.2)
    out = first.data_dir / "jobs" / str(run["id"]) / "out"
    journal = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(journal) == steps + 1  # the worker trained to the end, journaling every point
    log = (first.data_dir / "jobs" / str(run["id"]) / "worker.log").read_text()
    assert "could not report" in log  # and said so
    # then a restarted server backfills what it did not get from the worker's journal
    second = servers(fake=True, env=env).start()
    done = assert_complete(second, run["id"], steps)
    assert done["missing_points"] == 0 and done["incomplete"] is False
    events = [e["message"] for e in second.http.get(f"/api/runs/{run['id']}/events").json()]
    assert any(m.startswith("backfilled ") for m in events), events
