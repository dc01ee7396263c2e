"""Reads under load: 50 concurrent clients of the metrics endpoint while two runs train.

    python bench/bench_reads_load.py [--clients 50] [--requests 20] [--points 100000]

A real server on loopback (the fake pipeline of tests/, standard library only, so the two
training runs cost what their ingest costs, not torch), a finished run of ``--points``
points x 2 series, and two runs training throughout. Each client sends ``--requests``
``GET /api/runs/{id}/metrics?max_points=1000`` (half of them read the finished run, half a
training run), after one warm-up read of each; a watcher samples ``GET /api/runs`` and the
training runs' heartbeat age (now minus ``last_heartbeat`` when the reply arrives).

Printed for the same data in the same run, on two servers one after the other (the second
adopts the training workers of the first):

- baseline: the read cache off (``ILPO_STUDIO_READ_CACHE_MB=0``): every read queries SQLite;
- serial: one client, cache on;
- concurrent: ``--clients`` clients, cache on.      target: p99 <= 1 s

Bounded: at most clients x requests reads per phase and ``--seconds`` per phase.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
TARGET_P99 = 1.0
RUN: dict[str, Any] = {
    "env": "CartPole-v1",
    "method": "ilpo-mp",
    "expert": "deterministic",
    "remap": {"steps": 1_000_000},  # trains throughout the benchmark
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self, data_dir: Path, cache_mb: int) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests")]))
        env.pop("ILPO_STUDIO_TOKEN", None)
        env.update(
            ILPO_STUDIO_PIPELINE="app_fake_pipeline:fake_pipeline",
            FAKE_STEP_SLEEP="0.002",
            ILPO_STUDIO_READ_CACHE_MB=str(cache_mb),
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
             "--data-dir", str(data_dir), "--log-level", "warning", "--max-workers", "2"],
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        with httpx.Client(timeout=2.0) as http:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                try:
                    if http.get(f"{self.url}/api/health").status_code == 200:
                        return
                except httpx.HTTPError:
                    time.sleep(0.05)
        raise RuntimeError("the server did not start")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def preload(url: str, points: int) -> int:
    """A finished external run of ``points`` steps x 2 series."""
    with httpx.Client(base_url=url, timeout=120) as http:
        created = http.post("/api/runs/external", json={"name": "history"}).json()
        run_id, token = created["run"]["id"], created["ingest_token"]
        headers = {"Authorization": f"Bearer {token}"}
        seq = 0
        for start in range(0, points, 10_000):
            seq += 1
            batch = [
                {"step": s, "metrics": {"remap/loss": 1.0 / (s + 1), "eval/return": s % 500}}
                for s in range(start, min(points, start + 10_000))
            ]
            http.post(f"/api/ingest/{run_id}", json={"seq": seq, "points": batch}, headers=headers)
        http.post(
            f"/api/ingest/{run_id}", json={"seq": seq + 1, "final": "succeeded"}, headers=headers
        )
    return run_id


def stats(latencies: list[float], wall: float) -> dict[str, float]:
    q = statistics.quantiles(latencies, n=100, method="inclusive")
    return {
        "n": len(latencies),
        "p50": statistics.median(latencies),
        "p95": q[94],
        "p99": q[98],
        "rps": len(latencies) / wall,
    }


def show(name: str, s: dict[str, float]) -> None:
    print(
        f"{name:<34} n={s['n']:<5.0f} p50={s['p50'] * 1000:7.1f} ms  p95={s['p95'] * 1000:7.1f} ms"
        f"  p99={s['p99'] * 1000:7.1f} ms  {s['rps']:7.1f} req/s",
        flush=True,
    )


def load(
    url: str, targets: list[int], clients: int, requests: int, seconds: float
) -> dict[str, Any]:
    """``clients`` threads reading metrics; a watcher on /api/runs and the heartbeat age."""
    latencies: list[float] = []
    runs_latencies: list[float] = []
    ages: list[float] = []
    errors = [0]
    lock = threading.Lock()
    deadline = time.monotonic() + seconds
    done = threading.Event()

    def client(i: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            for _ in range(requests):
                if time.monotonic() > deadline:
                    return
                run_id = targets[i % len(targets)]
                t0 = time.perf_counter()
                resp = http.get(f"/api/runs/{run_id}/metrics", params={"max_points": 1000})
                dt = time.perf_counter() - t0
                with lock:
                    latencies.append(dt)
                    errors[0] += resp.status_code != 200

    def watcher() -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            while not done.is_set():
                t0 = time.perf_counter()
                items = http.get("/api/runs", params={"status": "running"}).json()["items"]
                runs_latencies.append(time.perf_counter() - t0)
                now = time.time()
                ages.extend(now - r["last_heartbeat"] for r in items if r["last_heartbeat"])
                done.wait(0.1)

    watch = threading.Thread(target=watcher)
    watch.start()
    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    done.set()
    watch.join()
    return {
        "metrics": stats(latencies, wall),
        "runs": stats(runs_latencies, wall) if len(runs_latencies) > 1 else None,
        "max_heartbeat_age": max(ages, default=float("nan")),
        "errors": errors[0],
    }


def phase(name: str, url: str, targets: list[int], clients: int, args: Any) -> dict[str, Any]:
    with httpx.Client(base_url=url, timeout=120) as http:  # warm-up: one read per target
        for run_id in sorted(set(targets)):
            http.get(f"/api/runs/{run_id}/metrics", params={"max_points": 1000})
    result = load(url, targets, clients, args.requests, args.seconds)
    show(f"{name}: metrics", result["metrics"])
    if result["runs"] is not None:
        show(f"{name}: GET /api/runs (watcher)", result["runs"])
    print(
        f"{name}: heartbeat age max {result['max_heartbeat_age']:.2f} s, errors {result['errors']}",
        flush=True,
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--requests", type=int, default=20, help="reads per client per phase")
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--seconds", type=float, default=90.0, help="time bound per phase")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-reads-"))
    server: Server | None = None
    try:
        server = Server(tmp / "data", cache_mb=0)
        history = preload(server.url, args.points)
        training = [
            httpx.post(
                f"{server.url}/api/runs",
                json={**RUN, "seed": i},
                timeout=30,
            ).json()["id"]
            for i in range(2)
        ]
        time.sleep(10)  # the runs are training and have a few thousand points each
        targets = [history, training[0], history, training[1]]
        print(
            f"{args.clients} clients x {args.requests} reads of max_points=1000; a finished run "
            f"of {args.points} x 2 points and two training runs",
            flush=True,
        )
        base = phase("baseline (no read cache)", server.url, targets, args.clients, args)
        server.stop()
        server = Server(tmp / "data", cache_mb=64)  # adopts the training workers
        time.sleep(2)
        serial = phase("serial (1 client)", server.url, targets, 1, args)
        new = phase("concurrent", server.url, targets, args.clients, args)
        p99 = new["metrics"]["p99"]
        print(
            f"p99 {p99:.3f} s (target <= {TARGET_P99} s: "
            f"{'met' if p99 <= TARGET_P99 else 'MISSED'})"
            f"; vs baseline p99 x{base['metrics']['p99'] / p99:.1f}, "
            f"req/s x{new['metrics']['rps'] / base['metrics']['rps']:.1f}; "
            f"serial p50 {serial['metrics']['p50'] * 1000:.1f} ms",
            flush=True,
        )
        with httpx.Client(base_url=server.url, timeout=30) as http:
            for run_id in training:
                http.post(f"/api/runs/{run_id}/cancel")
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and any(
                http.get(f"/api/runs/{r}").json()["status"] == "running" for r in training
            ):
                time.sleep(0.5)
    finally:
        if server is not None:
            server.stop()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
