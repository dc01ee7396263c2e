"""Reliability regressions of issue 9 that need no worker process (in-process server)."""

from __future__ import annotations

import contextlib
import json
import random
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    check_buckets,
    free_port,
    ingest,
    is_worker,
    kill_pids,
    make_settings,
    started,
    wait_for,
    wait_status,
)
from fastapi.testclient import TestClient

from app.executors.local import LocalExecutor
from app.main import create_app
from app.queries import jobs as job_queries
from app.queries.metric_reads import MetricsQuery, ReadCache
from app.service import Studio
from ilpo.config import RunConfig


def running(client: TestClient, executor: FakeExecutor) -> tuple[int, str]:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    return run["id"], started(executor, run["id"]).token


def test_downsampled_count_with_descending_and_shuffled_steps(
    client: TestClient, executor: FakeExecutor
) -> None:
    # given series whose steps arrive in descending order, and in a shuffled order
    run_id, token = running(client, executor)
    rng = random.Random(3)
    # 6,000 points over 1,000 buckets still hold several points each (the old count was off
    # by a factor of about three at any size)
    n, size = 6_000, 1_500
    down = [(s, float(s % 97)) for s in range(n, 0, -1)]
    shuffled = [(s, rng.uniform(-1, 1)) for s in range(n)]
    rng.shuffle(shuffled)
    for seq, start in enumerate(range(0, 2 * n, size), 1):
        key, series = ("down", down) if start < n else ("mixed", shuffled)
        chunk = series[start % n : start % n + size]
        points = [{"step": s, "metrics": {key: v}} for s, v in chunk]
        assert ingest(client, run_id, token, {"seq": seq, "points": points}).status_code == 200
    # when read downsampled, then counts and buckets are exact (issue 9, item 8: the
    # descending series reported about three times its points)
    for key, points in (("down", down), ("mixed", shuffled)):
        for max_points in (1000, 37):
            params = {"keys": key, "max_points": max_points}
            got = client.get(f"/api/runs/{run_id}/metrics", params=params).json()["series"][key]
            check_buckets(got, points, max_points)


def test_a_large_batch_commits_in_chunks_and_a_retry_resumes_without_duplicates(
    tmp_path: Path,
) -> None:
    executor = FakeExecutor()
    settings = make_settings(tmp_path, max_series_per_job=2_000)
    with TestClient(create_app(settings, executor)) as client:
        _chunked_batch_resumes(client, executor)


def _chunked_batch_resumes(client: TestClient, executor: FakeExecutor) -> None:
    # given a batch of 2,000 new series (the wire's and this server's limit): 1,999 of one
    # value, one of 10,000
    run_id, token = running(client, executor)
    studio = client.app.state.studio  # type: ignore[attr-defined]
    writer = studio.writer
    points = [{"step": 1, "metrics": {f"s/{i}": float(i) for i in range(1_999)}}]
    points += [{"step": s, "metrics": {"loss": 1.0 / s}} for s in range(2, 10_002)]
    body = {"seq": 1, "points": points, "events": [{"kind": "info", "message": "batch 1"}]}
    # when the server fails after three chunks (a crash, a lost reply) ...
    real = writer._store_points
    calls = {"n": 0}

    def failing(*args: Any, **kwargs: Any) -> int:
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("the server died mid-batch")
        return real(*args, **kwargs)

    writer._store_points = failing
    with pytest.raises(RuntimeError):
        ingest(client, run_id, token, body)
    # then the committed chunks are stored but the batch is not acknowledged
    partial = client.get(f"/api/runs/{run_id}").json()
    assert partial["metric_points"] == 3 * writer.chunk_values
    assert not [e for e in client.get(f"/api/runs/{run_id}/events").json() if e["kind"] == "info"]
    # and the worker's retry of the same batch stores exactly the rest, once
    writer._store_points = real
    reply = ingest(client, run_id, token, body)
    assert reply.status_code == 200 and reply.json()["duplicate"] is False
    assert ingest(client, run_id, token, body).json()["duplicate"] is True
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["metric_points"] == 11_999
    keys = client.get(f"/api/runs/{run_id}/metrics/keys").json()
    assert len(keys) == 2_000 and all(k["count"] == 1 for k in keys if k["key"] != "loss")
    loss = next(k for k in keys if k["key"] == "loss")
    assert loss["count"] == 10_000 and loss["first_step"] == 2 and loss["last_step"] == 10_001
    events = client.get(f"/api/runs/{run_id}/events").json()
    assert [e["message"] for e in events if e["kind"] == "info"] == ["batch 1"]
    # and a later batch's new series is refused whole: the limit is reached
    over = {"seq": 2, "points": [{"step": 9, "metrics": {"one/too/many": 1.0}}]}
    assert ingest(client, run_id, token, over).status_code == 422


def test_journal_points_the_server_never_got_are_backfilled_or_counted_missing(
    tmp_path: Path,
) -> None:
    executor = FakeExecutor()
    settings = make_settings(tmp_path, max_series_per_job=2)
    with TestClient(create_app(settings, executor)) as client:
        # given a run whose server got 10 of its 100 "a" points (an outage) ...
        run_id, token = running(client, executor)
        spec = executor.specs[run_id]
        sent = [{"step": s, "metrics": {"a": float(s)}} for s in range(90, 100)]
        assert ingest(client, run_id, token, {"seq": 1, "points": sent}).status_code == 200
        # ... and whose journal has all of them, and a third series over the limit of 2
        out = Path(spec.out_dir)
        out.mkdir(parents=True)
        lines = [json.dumps({"step": s, "a": float(s), "b": -s}) for s in range(100)]
        lines += [json.dumps({"step": 100, "c": 1.0}), '{"step": 101, "a": 1.0']  # cut short
        (out / "metrics.jsonl").write_text("\n".join(lines))
        (out / "summary.json").write_text('{"status": "succeeded", "final_return": 1.0}')
        # when the worker exits without its report reaching the server
        executor.exit(run_id, 0)
        done = wait_status(client, run_id, "succeeded")
        # then every journaled point it could store is there, in order ...
        assert done["metric_points"] == 200
        got = client.get(f"/api/runs/{run_id}/metrics", params={"keys": "a"}).json()
        assert got["series"]["a"]["steps"] == list(range(100))
        # ... and the one it could not is counted: the run says it is incomplete
        assert done["missing_points"] == 1 and done["incomplete"] is True
        messages = [e["message"] for e in client.get(f"/api/runs/{run_id}/events").json()]
        assert "backfilled 190 points from the journal" in messages
        assert any(m.startswith("incomplete: 1 of 201 journaled points") for m in messages)


def test_supervisor_state_changes_only_after_the_status_write(tmp_path: Path) -> None:
    # given a real worker process whose server is unreachable (it never heartbeats)
    settings = make_settings(
        tmp_path,
        heartbeat_timeout=1.0,
        start_timeout=1.0,
        port=free_port(),
        pipeline="app_fake_pipeline:fake_pipeline",
    )
    studio = Studio(settings, LocalExecutor())
    studio.startup()
    studio.supervisor.stop()  # the test drives the ticks, as its loop does

    def tick() -> None:
        with contextlib.suppress(Exception):  # the loop logs a failed tick and goes on
            studio.supervisor.tick()

    try:
        job = studio.submit_run(RunConfig.model_validate({**MINIMAL_RUN, "remap": {"steps": 9000}}))
        tick()
        ref = job_queries.get_job(studio.db, job.id).worker_ref  # type: ignore[arg-type,union-attr]
        assert ref and ref.startswith("pid:")
        pid = int(ref.split(":")[1])
        # when the database refuses writes (read-only) while the silent worker is killed
        real_write = studio.db.write

        refused = {"writes": 0}

        @contextlib.contextmanager
        def read_only() -> Iterator[Any]:
            refused["writes"] += 1
            raise sqlite3.OperationalError("attempt to write a readonly database")
            yield

        studio.db.write = read_only  # type: ignore[method-assign]
        # The executor's own thread reaps the worker; until it has, poll() knows no exit (a
        # loaded machine may deschedule it for seconds), so the test waits for the supervisor
        # to have tried the final write, not merely for the process to be gone.
        wait_for(lambda: (tick(), refused["writes"] > 0 and not is_worker(pid))[1], timeout=30)
        for _ in range(5):
            tick()  # the status write fails on every tick
        assert job_queries.get_job(studio.db, job.id).status == "running"  # type: ignore[arg-type,union-attr]
        # and writes work again
        studio.db.write = real_write  # type: ignore[method-assign]
        tick()
        # then the run is recorded as killed for its silence, not as an adopted worker's exit
        done = job_queries.get_job(studio.db, job.id)  # type: ignore[arg-type]
        assert done is not None and done.status == "crashed"
        assert done.error is not None and "did not report within 1 s" in done.error, done.error
    finally:
        studio.db.write = real_write  # type: ignore[method-assign]
        kill_pids([pid])
        studio.shutdown()


def test_read_cache_serves_many_readers_from_one_read_and_never_a_stale_one() -> None:
    cache = ReadCache(1 << 20, fresh_s=60)
    calls = {"n": 0}
    gate = threading.Event()

    def compute() -> bytes:
        calls["n"] += 1
        gate.wait(5)
        return b"v1"

    # concurrent misses of one reply compute it once
    k = MetricsQuery(1, ())
    results: list[bytes] = []
    threads = [
        threading.Thread(target=lambda: results.append(cache.get(k, 1, 0.0, compute).raw))
        for _ in range(20)
    ]
    for t in threads:
        t.start()
    gate.set()
    for t in threads:
        t.join()
    assert results == [b"v1"] * 20 and calls["n"] == 1
    # a checked reply is served without a query; a write to its job makes it need a check
    key = MetricsQuery(7, ("x",), None, None, 1000)
    cache.get(key, ("v", 1), time.monotonic(), lambda: b"one")
    assert (hit := cache.fresh(key)) is not None and hit.raw == b"one"
    cache.touch(7)
    assert cache.fresh(key) is None
    assert cache.get(key, ("v", 2), time.monotonic(), lambda: b"two").raw == b"two"
    assert (hit := cache.fresh(key)) is not None and hit.raw == b"two"
    cache.forget_job(7)
    assert cache.fresh(key) is None
    # off: every read computes
    off = ReadCache(0)
    assert off.get(k, 1, 0.0, lambda: b"a").raw == b"a" and off.fresh(k) is None
