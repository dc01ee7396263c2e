"""Service benchmarks (the issue's speed targets), medians of repeats on a real server.

    python bench/bench_service.py            # everything, 3 repeats
    python bench/bench_service.py --repeats 5 --only ingest,read
    python bench/bench_service.py --database-url postgresql+psycopg://user@host/db  # + PostgreSQL
    python bench/bench_service.py --postgres-temp   # + a throw-away local PostgreSQL server

1. ingest: metric points/s sustained into SQLite through the workers' path (StudioSink ->
   HTTP batch ingest -> SQLite), producers in their own processes.       target >= 50,000/s
2. read:   a max_points=1000 read of a 1,000,000-point series over HTTP.  target <= 100 ms
3. live:   report -> SSE client latency with 8 runs reporting at once.    target p95 <= 500 ms
4. start:  server process start to a healthy /api/health (no torch).      target <= 3 s

The machine is shared and noisy: each figure is the median of ``--repeats`` runs; every
individual result is printed too. With ``--database-url`` (or ``--postgres-temp``: Debian's
binaries, a temp dir, ``synchronous_commit=off`` like SQLite's ``synchronous=NORMAL``) figures
1-3 are measured for SQLite and for that database in the same run and printed side by side.
The database is not emptied: each measurement makes runs of its own.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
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
sys.path.insert(0, str(REPO))

from app.client import StudioSink  # noqa: E402

TARGETS = {"ingest": 50_000, "read": 0.100, "live": 0.500, "start": 3.0}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self, data_dir: Path, database_url: str | None = None) -> None:
        self.data_dir = data_dir
        self.database_url = database_url
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> float:
        env = dict(os.environ, PYTHONPATH=str(REPO))
        env.pop("ILPO_STUDIO_TOKEN", None)
        env.pop("DATABASE_URL", None)
        if self.database_url:
            env["DATABASE_URL"] = self.database_url
        t0 = time.perf_counter()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
             "--data-dir", str(self.data_dir), "--log-level", "warning"],
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        with httpx.Client(timeout=1.0) as http:
            while True:
                try:
                    if http.get(f"{self.url}/api/health").status_code == 200:
                        return time.perf_counter() - t0
                except httpx.HTTPError:
                    pass
                if self.proc.poll() is not None:
                    raise RuntimeError("server exited")
                time.sleep(0.005)

    def torch_loaded(self) -> bool:
        assert self.proc is not None
        return "libtorch" in Path(f"/proc/{self.proc.pid}/maps").read_text()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def external_run(url: str, name: str) -> tuple[int, str]:
    with httpx.Client(base_url=url, timeout=30) as http:
        body = http.post("/api/runs/external", json={"name": name}).json()
    return body["run"]["id"], body["ingest_token"]


# ----------------------------------------------------------------------------- 1. ingest


def _producer(url: str, run_id: int, token: str, steps: int, keys: int, out: Any) -> None:
    sink = StudioSink(url, run_id, token, flush_interval=0.05, max_batch=10_000)
    sink.start()
    names = [f"latent/metric_{k}" for k in range(keys)]
    for step in range(steps):
        sink.write(step, {name: step * 0.001 + i for i, name in enumerate(names)})
        if step % 2000 == 0:  # keep the buffer bounded, as a training loop would
            while sink._n_values > 200_000:
                time.sleep(0.001)
    sink.flush(timeout=300)
    out.put(sink.sent_points)
    sink.shutdown()


def bench_ingest(url: str, points: int = 1_000_000, producers: int = 2, keys: int = 10) -> float:
    runs = [external_run(url, f"ingest-{i}") for i in range(producers)]
    steps = points // (producers * keys)
    queue: Any = mp.Queue()
    procs = [
        mp.Process(target=_producer, args=(url, rid, tok, steps, keys, queue)) for rid, tok in runs
    ]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    sent = sum(queue.get() for _ in procs)
    elapsed = time.perf_counter() - t0
    for p in procs:
        p.join()
    with httpx.Client(base_url=url, timeout=30) as http:
        stored = sum(http.get(f"/api/runs/{rid}").json()["metric_points"] for rid, _ in runs)
    assert stored == sent == steps * keys * producers, (stored, sent)
    return stored / elapsed


def bench_ingest_unbatched(url: str, points: int = 2_000) -> float:
    """Baseline: the same path with one point per request (what a naive logger would do)."""
    run_id, token = external_run(url, "ingest-unbatched")
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=url, timeout=30, headers=headers) as http:
        t0 = time.perf_counter()
        for step in range(points):
            body = {"seq": step + 1, "points": [{"step": step, "metrics": {"latent/m": 0.5}}]}
            http.post(f"/api/ingest/{run_id}", json=body).raise_for_status()
        return points / (time.perf_counter() - t0)


# ----------------------------------------------------------------------------- 2. read


def fill_series(url: str, n: int) -> int:
    run_id, token = external_run(url, "read")
    sink = StudioSink(url, run_id, token, flush_interval=0.05, max_batch=20_000)
    sink.start()
    for step in range(n):
        sink.write(step, {"latent/loss_min": ((step * 7919) % 1000) / 1000.0})
        if step % 20_000 == 0:
            while sink._n_values > 200_000:
                time.sleep(0.001)
    sink.flush(timeout=600)
    sink.shutdown()
    return run_id


def bench_read(url: str, run_id: int, repeats: int = 21) -> dict[str, float]:
    out: dict[str, float] = {}
    with httpx.Client(base_url=url, timeout=30) as http:
        for label, params in [
            ("whole", {}),
            ("after=500000", {"after": 500_000}),
            ("400000<step<=600000", {"after": 400_000, "before": 600_000}),
        ]:
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                resp = http.get(
                    f"/api/runs/{run_id}/metrics",
                    params={"keys": "latent/loss_min", "max_points": 1000, **params},
                )
                times.append(time.perf_counter() - t0)
                series = resp.json()["series"]["latent/loss_min"]
                assert series["downsampled"] and len(series["steps"]) <= 1000
            out[label] = statistics.median(times)
        assert series["count"] == 200_000
    return out


def bench_read_raw(url: str, run_id: int) -> float:
    """Baseline: the whole series without downsampling (the raw JSON export)."""
    with httpx.Client(base_url=url, timeout=300) as http:
        t0 = time.perf_counter()
        params = {"format": "json", "keys": "latent/loss_min"}
        resp = http.get(f"/api/runs/{run_id}/metrics/export", params=params)
        resp.raise_for_status()
        len(resp.content)
        return time.perf_counter() - t0


# ----------------------------------------------------------------------------- 3. live


def _reporter(url: str, run_id: int, token: str, seconds: float, ready: Any) -> None:
    sink = StudioSink(url, run_id, token, flush_interval=0.2)
    sink.start()
    ready.wait()
    end = time.time() + seconds
    step = 0
    while time.time() < end:
        step += 1
        # A training loop's rate: one point of 12 metrics every 10 ms; "t" is the report time.
        sink.write(step, {"t": time.time(), **{f"latent/m{k}": float(k) for k in range(11)}})
        time.sleep(0.01)
    sink.flush(timeout=30)
    sink.shutdown()


def bench_live(url: str, runs: int = 8, seconds: float = 10.0) -> dict[str, float]:
    jobs = [external_run(url, f"live-{i}") for i in range(runs)]
    latencies: list[float] = []
    lock = threading.Lock()
    connected = threading.Barrier(runs + 1)
    stop = threading.Event()

    def listen(run_id: int) -> None:
        with httpx.stream("GET", f"{url}/api/runs/{run_id}/stream", timeout=None) as resp:
            event = None
            for line in resp.iter_lines():
                if line.startswith("event: "):
                    event = line[7:]
                    if event == "hello":
                        connected.wait()
                elif line.startswith("data: ") and event == "metrics":
                    now = time.time()
                    sent = json.loads(line[6:])["series"].get("t", {}).get("values", [])
                    with lock:
                        latencies.extend(now - t for t in sent)
                if stop.is_set():
                    return

    listeners = [threading.Thread(target=listen, args=(rid,), daemon=True) for rid, _ in jobs]
    for t in listeners:
        t.start()
    connected.wait()
    ready = mp.Event()
    reporters = [
        mp.Process(target=_reporter, args=(url, rid, tok, seconds, ready)) for rid, tok in jobs
    ]
    for p in reporters:
        p.start()
    ready.set()
    for p in reporters:
        p.join()
    time.sleep(1.0)
    stop.set()
    with httpx.Client(base_url=url, timeout=30) as http:  # end the streams
        for rid, tok in jobs:
            http.post(f"/api/ingest/{rid}", json={"final": "succeeded"},
                      headers={"Authorization": f"Bearer {tok}"})  # fmt: skip
    for t in listeners:
        t.join(timeout=5)
    latencies.sort()
    n = len(latencies)
    return {
        "n": n,
        "p50": latencies[n // 2],
        "p95": latencies[int(n * 0.95)],
        "p99": latencies[int(n * 0.99)],
        "max": latencies[-1],
    }


# ----------------------------------------------------------------------------- main


def measure(args: argparse.Namespace, root: Path, url: str | None) -> dict[str, Any]:
    """The selected figures on one database (None: SQLite in each server's data dir)."""
    only = set(args.only.split(","))
    results: dict[str, Any] = {}

    def server(name: str) -> Server:
        return Server(root / name, url)

    if "start" in only:
        times, torch = [], []
        for i in range(max(args.repeats, 5)):
            srv = server(f"start-{i % 2}")  # fresh, then existing database
            times.append(srv.start())
            torch.append(srv.torch_loaded())
            srv.stop()
        results["start"] = statistics.median(times)
        runs = ", ".join(f"{t:.2f}" for t in times)
        print(f"start -> healthy: median {results['start']:.2f} s  "
              f"(runs: {runs}; torch imported: {any(torch)})")  # fmt: skip
    if "ingest" in only:
        rates = []
        for i in range(args.repeats):
            srv = server(f"ingest-{i}")
            srv.start()
            rates.append(bench_ingest(srv.url))
            srv.stop()
        results["ingest"] = statistics.median(rates)
        print(f"ingest: median {results['ingest']:,.0f} points/s  "
              f"(runs: {', '.join(f'{r:,.0f}' for r in rates)}; 1,000,000 points, "
              "2 producer processes x 10 keys, batches <= 10,000)", flush=True)  # fmt: skip
        srv = server("ingest-unbatched")
        srv.start()
        baseline = bench_ingest_unbatched(srv.url)
        srv.stop()
        print(f"  baseline, one point per request: {baseline:,.0f} points/s; "
              f"batched ingest is {results['ingest'] / baseline:,.0f}x faster")  # fmt: skip
    if "read" in only:
        srv = server("read")
        srv.start()
        t0 = time.perf_counter()
        run_id = fill_series(srv.url, args.read_points)
        print(f"read: stored a {args.read_points:,}-point series in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)  # fmt: skip
        medians = [bench_read(srv.url, run_id) for _ in range(args.repeats)]
        raw = statistics.median(bench_read_raw(srv.url, run_id) for _ in range(3))
        srv.stop()
        for label in medians[0]:
            value = statistics.median(m[label] for m in medians)
            results[f"read {label}"] = value
            runs = ", ".join(f"{m[label] * 1000:.1f}" for m in medians)
            print(f"read max_points=1000 ({label}): median {value * 1000:.1f} ms  "
                  f"(runs: {runs})")  # fmt: skip
        results["read"] = results["read whole"]
        print(f"  baseline, the whole series without downsampling: {raw * 1000:,.0f} ms; "
              f"the downsampled read is {raw / results['read']:,.0f}x faster")  # fmt: skip
    if "live" in only:
        p95s = []
        for i in range(args.repeats):
            srv = server(f"live-{i}")
            srv.start()
            stats = bench_live(srv.url)
            srv.stop()
            p95s.append(stats["p95"])
            print(f"live run {i}: {stats['n']} points, p50 {stats['p50'] * 1000:.0f} ms, "
                  f"p95 {stats['p95'] * 1000:.0f} ms, p99 {stats['p99'] * 1000:.0f} ms, "
                  f"max {stats['max'] * 1000:.0f} ms", flush=True)  # fmt: skip
        results["live"] = statistics.median(p95s)
        print(f"live (8 runs at once, report -> SSE client): median p95 "
              f"{results['live'] * 1000:.0f} ms")  # fmt: skip
    return results


def _unit(key: str, value: float) -> str:
    return {"ingest": f"{value:,.0f} points/s", "read": f"{value * 1000:.1f} ms",
            "live": f"p95 {value * 1000:.0f} ms", "start": f"{value:.2f} s"}[key]  # fmt: skip


GOALS = {"ingest": ">= 50,000 points/s", "read": "<= 100 ms", "live": "<= 500 ms",
         "start": "<= 3 s"}  # fmt: skip


def _passed(key: str, value: float) -> bool:
    return value >= TARGETS[key] if key == "ingest" else value <= TARGETS[key]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", default="start,ingest,read,live")
    parser.add_argument("--read-points", type=int, default=1_000_000)
    parser.add_argument(
        "--database-url", help="also measure on this SQLAlchemy URL (e.g. PostgreSQL)"
    )
    parser.add_argument(
        "--postgres-temp", action="store_true",
        help="also measure on a throw-away local PostgreSQL server (tests/postgres_server.py)",
    )  # fmt: skip
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="ilpo-bench-"))
    print(f"ILPO Studio service bench ({os.cpu_count()} CPUs, {args.repeats} repeats)", flush=True)
    pg: Any = None
    backends: dict[str, dict[str, Any]] = {}
    try:
        other = args.database_url
        if args.postgres_temp:
            sys.path.insert(0, str(REPO / "tests"))
            from postgres_server import PostgresServer

            pg = PostgresServer.start(options="-c synchronous_commit=off")
            other = pg.create_database("bench")
        print("\n== sqlite (one file per server, WAL)", flush=True)
        backends["sqlite"] = measure(args, root / "sqlite", None)
        if other:
            name = other.split(":", 1)[0].split("+")[0]
            print(f"\n== {name} ({other.split('@')[-1]})", flush=True)
            backends[name] = measure(args, root / name, other)
    finally:
        if pg is not None:
            pg.stop()
        shutil.rmtree(root, ignore_errors=True)

    names = list(backends)
    print("\nsummary (target):" if len(names) == 1 else "\nside by side (target):")
    print("  " + f"{'':<8}" + "".join(f"{n:<24}" for n in names) + "goal")
    ok = True
    for key in TARGETS:
        if key not in backends["sqlite"]:
            continue
        cells = []
        for n in names:
            value = backends[n][key]
            passed = _passed(key, value)
            ok &= passed
            cells.append(f"{_unit(key, value) + ('' if passed else ' MISSED'):<24}")
        print(f"  {key:<8}" + "".join(cells) + GOALS[key])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
