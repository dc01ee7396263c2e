"""Issue 9 regressions with real server and worker processes (the fake pipeline).

Short configured intervals (heartbeat timeout of a few seconds, a 2 s report budget) keep
them quick; every wait is generous, for a loaded 2-core machine. The fake pipeline journals
to out/metrics.jsonl as the real one does (test_app_e2e checks the real run's journal). A run
that must train through what the test does trains until the test releases it
(``FAKE_UNTIL``), not for a step count long enough to outlast it.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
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


def trained_steps(server: Server, run_id: int) -> int:
    """The steps the worker trained, from its own summary (the test released it)."""
    summary = server.data_dir / "jobs" / str(run_id) / "out" / "summary.json"
    return int(json.loads(summary.read_text())["steps"])


def assert_complete(server: Server, run_id: int, at_least: int) -> dict[str, Any]:
    """Succeeded, with every point the fake pipeline logged (2 per step, 1 eval)."""
    run = server.wait(run_id, ("succeeded", "failed", "crashed", "cancelled"), timeout=120)
    assert run["status"] == "succeeded", (run["status"], run["error"])
    steps = trained_steps(server, run_id)
    assert steps >= at_least
    assert run["metric_points"] == 2 * steps + 1
    keys = {k["key"]: k for k in server.http.get(f"/api/runs/{run_id}/metrics/keys").json()}
    assert keys["latent/loss_min"]["count"] == steps
    got = server.http.get(
        f"/api/runs/{run_id}/metrics", params={"keys": "latent/loss_min", "max_points": 10_000}
    ).json()["series"]["latent/loss_min"]
    assert got["steps"] == list(range(1, steps + 1))
    return run


def test_a_batch_of_10000_new_series_kills_no_healthy_run(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given a run training (until released) with a short heartbeat timeout
    env = {**FAST, "ILPO_STUDIO_HEARTBEAT_TIMEOUT": "5", "FAKE_UNTIL": str(tmp_path)}
    server = servers(fake=True, env=env).start()
    steps = 20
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
    (tmp_path / "release-0").touch()  # it trained through every batch
    # then the training run is not killed and loses nothing (the batches took {took:.1f} s)
    done = assert_complete(server, run["id"], steps)
    assert "heartbeat" not in (done["error"] or ""), took
    assert server.run(ext)["metric_points"] == 100_000


def test_an_outside_write_lock_longer_than_the_heartbeat_timeout(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given two runs training (until released), with a 3 s heartbeat timeout
    env = {**FAST, "ILPO_STUDIO_HEARTBEAT_TIMEOUT": "3", "FAKE_UNTIL": str(tmp_path)}
    server = servers(fake=True, env=env).start()
    steps = 20
    runs = [server.submit(long_run(steps, seed=i)) for i in range(2)]
    for run in runs:
        reporting(server, run["id"], points=20)
    # when another process holds the database's write lock for 5 s
    held = threading.Event()

    def hold() -> None:
        conn = sqlite3.connect(server.data_dir / "studio.db", timeout=30, isolation_level=None)
        conn.execute("BEGIN IMMEDIATE")
        held.set()
        time.sleep(5)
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
    assert time.monotonic() - t0 > 4  # past the heartbeat timeout, both training throughout
    # and both runs succeed with every point
    for seed in range(2):
        (tmp_path / f"release-{seed}").touch()
    for run in runs:
        assert_complete(server, run["id"], steps)


def test_an_outage_longer_than_the_workers_retry_budget_is_backfilled(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given a run training (until released after the server is down), its workers retrying
    # their report for 2 s at most
    release = tmp_path / "release"
    release.mkdir()
    env = {**FAST, "ILPO_STUDIO_REPORT_TIMEOUT": "2", "FAKE_STEP_SLEEP": "0.01"}
    first = servers(fake=True, env={**env, "FAKE_UNTIL": str(release)}).start()
    steps = 100
    run = first.submit(long_run(steps))
    live = reporting(first, run["id"], points=20)
    pid = int(live["worker_ref"].split(":")[1])
    # when the server stops and stays down until the worker has finished and given up
    first.stop()
    (release / "release-0").touch()  # it trains on while the server is down
    wait_for(lambda: not is_worker(pid), timeout=120, interval=0.2)
    out = first.data_dir / "jobs" / str(run["id"]) / "out"
    journal = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    trained = trained_steps(first, run["id"])
    assert trained >= steps
    assert len(journal) == trained + 1  # the worker trained to the end, journaling every point
    log = (first.data_dir / "jobs" / str(run["id"]) / "worker.log").read_text()
    assert "could not report" in log  # and said so
    # then a restarted server backfills what it did not get from the worker's journal
    second = servers(fake=True, env=env).start()
    done = assert_complete(second, run["id"], steps)
    assert done["missing_points"] == 0 and done["incomplete"] is False
    events = [e["message"] for e in second.http.get(f"/api/runs/{run['id']}/events").json()]
    assert any(m.startswith("backfilled ") for m in events), events
