"""End to end: the real server (uvicorn), a real worker process, the real pipeline. The
module's tests share one server (two worker slots): each follows its own job to its end."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import TINY_RUN, Server, serving


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("e2e") / "data", max_workers=2) as started:
        yield started


def sse_events(lines: Iterator[str]) -> Iterator[tuple[str, Any]]:
    event: str | None = None
    for line in lines:
        if line.startswith("event: "):
            event = line[7:]
        elif line.startswith("data: ") and event is not None:
            yield event, json.loads(line[6:])
            event = None


def follow(url: str, timeout: float = 120.0) -> list[tuple[str, Any]]:
    """Reads an SSE stream until its ``end`` event."""
    events: list[tuple[str, Any]] = []
    deadline = time.monotonic() + timeout
    with httpx.stream("GET", url, timeout=httpx.Timeout(timeout, connect=5.0)) as resp:
        assert resp.status_code == 200
        assert resp.headers["content-type"].startswith("text/event-stream")
        for event, data in sse_events(resp.iter_lines()):
            events.append((event, data))
            if event == "end" or time.monotonic() > deadline:
                break
    return events


def maps_mention_torch(pid: int) -> bool:
    """True if the process has libtorch mapped (i.e. it imported torch)."""
    return "libtorch" in Path(f"/proc/{pid}/maps").read_text()


def test_tiny_cartpole_run_over_http(server: Server) -> None:
    # given a real server with local workers
    # its start-up time is a bench's figure (bench/bench_service.py), not a test's: a loaded
    # machine took 6.7 s
    assert server.startup_s is not None
    assert server.proc is not None
    # when a tiny run is submitted over HTTP and followed on its SSE stream
    run = server.submit(TINY_RUN)
    events = follow(f"{server.url}/api/runs/{run['id']}/stream")
    # then the stream shows it running, its metrics, and its end
    names = [e for e, _ in events]
    assert names[0] == "hello" and names[-1] == "end", names
    statuses = [d["status"] for e, d in events if e == "status"]
    hello_status = events[0][1]["job"]["status"]
    assert [hello_status, *statuses][-1] == "succeeded", (hello_status, statuses)
    streamed = {k for e, d in events if e == "metrics" for k in d["series"]}
    assert "latent/unique_latents" in streamed and "eval/return" in streamed
    assert any(e == "progress" for e, _ in events)  # the latest progress of each flush
    phase_events = {d["message"] for e, d in events if e == "event" and d["kind"] == "phase"}
    assert {"pretrain started", "latent started", "remap finished"} <= phase_events
    # and the run record holds the summary of `ilpo run`
    done = server.run(run["id"])
    assert done["status"] == "succeeded" and done["error"] is None
    assert isinstance(done["final_return"], float)
    assert done["summary"]["collapse"]["verdict"]
    assert done["summary"]["latents"] == 2
    # and the metrics are in the database, unique latent actions per batch included
    metrics = server.http.get(
        f"/api/runs/{run['id']}/metrics", params={"keys": "latent/unique_latents,eval/return"}
    ).json()["series"]
    unique = metrics["latent/unique_latents"]["values"]
    assert unique and all(1 <= v <= 2 for v in unique)
    assert [p for p in metrics["eval/return"]["steps"]] == [0, 30, 60]
    keys = {s["key"] for s in server.http.get(f"/api/runs/{run['id']}/metrics/keys").json()}
    assert {"latent/loss_min", "latent/loss_exp", "latent/usage_entropy", "remap/loss"} <= keys
    artifacts = {a["name"] for a in server.http.get(f"/api/runs/{run['id']}/artifacts").json()}
    assert {"summary.json", "metrics.jsonl", "latent_model.pt", "arn.pt"} <= artifacts
    logs = server.http.get(f"/api/runs/{run['id']}/logs").json()
    assert "[worker] finished: succeeded" in logs["text"]
    # and the server never imported torch (the worker did)
    assert not maps_mention_torch(server.proc.pid)


def test_dataset_analysis_over_http(server: Server) -> None:
    # given a real server, when an analysis of a fresh recording is submitted
    body = {
        "recording": {"env": "CartPole-v1", "expert": "deterministic", "size": 300, "seed": 0},
        "config": {"k_max": 5, "pca_samples": 100, "heatmap_samples": 20},
    }
    resp = server.http.post("/api/analyses", json=body)
    assert resp.status_code == 201, resp.text
    job = resp.json()
    events = follow(f"{server.url}/api/analyses/{job['id']}/stream")
    # then it ran in a worker and its figures' data are served
    done = server.http.get(f"/api/analyses/{job['id']}").json()
    assert done["status"] == "succeeded", (done["error"], done["log_tail"])
    assert events[-1][0] == "end"
    base = f"/api/analyses/{job['id']}"
    selection = server.http.get(f"{base}/figures/selection").json()
    assert selection["k"] == [2, 3, 4, 5] and selection["chosen_k"] in selection["k"]
    assert server.http.get(f"{base}/figures/table1").json()["samples"] == 300
    assert len(server.http.get(f"{base}/figures/pca").json()) > 0
    assert done["summary"]["selection"]["chosen_k"] == selection["chosen_k"]
    assert "clusterability" in done["summary"]
    logs = server.http.get(f"{base}/logs").json()
    assert "[worker] finished" in logs["text"]
    # and the recording is now a listed dataset
    datasets = server.http.get("/api/datasets").json()
    assert any(d["source"] == "cache" and d["size"] == 300 for d in datasets)
