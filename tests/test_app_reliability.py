"""Reliability regressions of issue 9 that need no worker process (in-process server)."""

from __future__ import annotations

import random
from typing import Any

from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, ingest, started
from fastapi.testclient import TestClient


def running(client: TestClient, executor: FakeExecutor) -> tuple[int, str]:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    return run["id"], started(executor, run["id"]).token


def check_buckets(got: dict[str, Any], points: list[tuple[int, float]], max_points: int) -> None:
    """Every bucket (prev step, step] reports exactly the last value, min, max of its points."""
    ordered = sorted(points, key=lambda p: p[0])  # stable: equal steps keep arrival order
    assert got["downsampled"] is True
    assert got["count"] == len(points)
    assert len(got["steps"]) <= max_points
    prev = -(2**62)
    for step, value, vmin, vmax in zip(
        got["steps"], got["values"], got["min"], got["max"], strict=True
    ):
        bucket = [v for s, v in ordered if prev < s <= step]
        assert bucket, (prev, step)
        assert (value, vmin, vmax) == (bucket[-1], min(bucket), max(bucket))
        prev = step
    assert prev == ordered[-1][0]


def test_downsampled_count_with_descending_and_shuffled_steps(
    client: TestClient, executor: FakeExecutor
) -> None:
    # given series whose steps arrive in descending order, and in a shuffled order
    run_id, token = running(client, executor)
    rng = random.Random(3)
    n = 40_000
    down = [(s, float(s % 97)) for s in range(n, 0, -1)]
    shuffled = [(s, rng.uniform(-1, 1)) for s in range(n)]
    rng.shuffle(shuffled)
    for seq, start in enumerate(range(0, 2 * n, 8000), 1):
        key, series = ("down", down) if start < n else ("mixed", shuffled)
        chunk = series[start % n : start % n + 8000]
        points = [{"step": s, "metrics": {key: v}} for s, v in chunk]
        assert ingest(client, run_id, token, {"seq": seq, "points": points}).status_code == 200
    # when read downsampled, then counts and buckets are exact (issue 9, item 8: the
    # descending series reported about three times its points)
    for key, points in (("down", down), ("mixed", shuffled)):
        for max_points in (1000, 37):
            params = {"keys": key, "max_points": max_points}
            got = client.get(f"/api/runs/{run_id}/metrics", params=params).json()["series"][key]
            check_buckets(got, points, max_points)
