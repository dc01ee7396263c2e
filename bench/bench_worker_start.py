"""A local job's start: submission to the worker's first report, fork server on vs off.

    python bench/bench_worker_start.py            # 5 runs each, medians
    python bench/bench_worker_start.py --runs 9

Starts two servers from this checkout (``python -m app.cli serve``, fresh data directories),
one with ``ILPO_STUDIO_FORK_SERVER=1`` and one with ``=0``, submits one tiny CartPole run to
each as a warm-up (the fork server's first job waits for its imports, as a Popen worker
spends them itself), then alternates ``--runs`` runs between them, one at a time, and prints
the medians of: the time from the submission to the run's first heartbeat (the worker's
first ingest, ``last_heartbeat``) and to its first stored metric point, and the worker
process's CPU seconds at its first heartbeat (``/proc/PID/stat``; a forked worker's imports
were paid once by its fork server, whose CPU is printed too), with the ratios off / on.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")
TINY_RUN: dict[str, Any] = {
    "env": "CartPole-v1", "method": "ilpo-mp", "expert": "deterministic", "seed": 0,
    "dataset_size": 300, "pretrain": {"epochs": 1}, "latent": {"epochs": 1},
    "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
}  # fmt: skip


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


class Studio:
    def __init__(self, fork_server: bool, data: Path) -> None:
        self.fork_server = fork_server
        port = _port()
        env = dict(os.environ, PYTHONPATH=str(REPO), ILPO_STUDIO_FORK_SERVER=str(int(fork_server)))
        for var in ("ILPO_STUDIO_TOKEN", "DATABASE_URL"):
            env.pop(var, None)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--data-dir",
             str(data), "--log-level", "warning"],
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if self.http.get("/api/health").status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.02)
        raise RuntimeError("the server did not start")

    def run_once(self) -> tuple[float, float, float]:
        """(s to the first heartbeat, s to the first metric point, worker CPU s then)."""
        t0 = time.time()
        resp = self.http.post("/api/runs", json=TINY_RUN)
        resp.raise_for_status()
        run_id = resp.json()["id"]
        heartbeat = cpu = None
        while True:
            run = self.http.get(f"/api/runs/{run_id}").json()
            if heartbeat is None and run["last_heartbeat"] is not None:
                heartbeat = run["last_heartbeat"] - t0
                cpu = _cpu(int(run["worker_ref"].split(":")[1]))
            if run["metric_points"] > 0 and heartbeat is not None:
                metric = time.time() - t0
                break
            if run["status"] in ("failed", "crashed", "cancelled"):
                raise RuntimeError(f"run {run_id}: {run['status']}: {run['error']}")
            time.sleep(0.01)
        while run["status"] not in ("succeeded", "failed", "crashed", "cancelled"):
            time.sleep(0.1)
            run = self.http.get(f"/api/runs/{run_id}").json()
        if run["status"] != "succeeded":
            raise RuntimeError(f"run {run_id}: {run['status']}: {run['error']}")
        return heartbeat, metric, cpu if cpu is not None else float("nan")

    def fork_server_cpu(self) -> float | None:
        for pid in _children(self.proc.pid):
            if b"--fork-server" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return _cpu(pid)
        return None

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(30)
        self.http.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        on, off = Studio(True, Path(tmp) / "on"), Studio(False, Path(tmp) / "off")
        try:
            results: dict[bool, list[tuple[float, float, float]]] = {True: [], False: []}
            for studio in (on, off):
                h, m, c = studio.run_once()
                print(
                    f"warm-up, fork server {'on ' if studio.fork_server else 'off'}: first "
                    f"heartbeat {h:.2f} s, first metric {m:.2f} s, worker CPU {c:.2f} s"
                )
            for _ in range(args.runs):
                for studio in (on, off):
                    results[studio.fork_server].append(studio.run_once())
            fork_cpu = on.fork_server_cpu()
        finally:
            on.stop()
            off.stop()
    med = {k: [statistics.median(x[i] for x in v) for i in range(3)] for k, v in results.items()}
    print(f"medians of {args.runs} tiny CartPole runs (after the warm-up):")
    names = ("submission -> first heartbeat", "submission -> first metric", "worker CPU at hb")
    for i, name in enumerate(names):
        ratio = med[False][i] / med[True][i] if med[True][i] > 0 else float("inf")
        print(
            f"  {name:31s} fork server on {med[True][i]:6.2f} s   off {med[False][i]:6.2f} s"
            f"   off/on {ratio:5.1f}x"
        )
    if fork_cpu is not None:
        print(f"  the fork server's own CPU (its imports, once per server): {fork_cpu:.2f} s")


if __name__ == "__main__":
    main()
