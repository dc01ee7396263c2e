"""A server's start: process start to its first answered request, wall and CPU.

    python bench/bench_server_start.py                      # this checkout, 5 starts
    python bench/bench_server_start.py --baseline /tmp/old  # and another checkout, same run

Starts ``python -m app.cli serve`` from each checkout (this environment's interpreter, the
checkout first on ``PYTHONPATH``) on a fresh data directory, waits for ``/api/health``, then
asks ``/api/runs`` once, and prints the medians of: the wall time to the first answer, the
server process's CPU seconds at that moment (``/proc/PID/stat``) and after the second
request. The suite starts some 40 servers and 150 in-process apps, so a second of CPU here
is minutes of a test run. The starts alternate between the checkouts.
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

import httpx

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def start_once(checkout: Path) -> tuple[float, float, float]:
    """(wall s to the first health answer, CPU s then, CPU s after one run listing)."""
    port = _port()
    with tempfile.TemporaryDirectory() as data:
        env = dict(os.environ, PYTHONPATH=str(checkout))
        for var in ("ILPO_STUDIO_TOKEN", "DATABASE_URL"):
            env.pop(var, None)
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--data-dir",
             data, "--log-level", "warning"],
            env=env, cwd=checkout, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as http:
                while True:
                    try:
                        if http.get("/api/health").status_code == 200:
                            break
                    except httpx.HTTPError:
                        pass
                    if proc.poll() is not None:
                        raise RuntimeError(f"the server of {checkout} exited")
                    time.sleep(0.005)
                wall = time.perf_counter() - t0
                cpu_health = _cpu(proc.pid)
                assert http.get("/api/runs").status_code == 200
                cpu_runs = _cpu(proc.pid)
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(30)
    return wall, cpu_health, cpu_runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", type=Path, help="another checkout, measured alongside")
    parser.add_argument("--starts", type=int, default=5)
    args = parser.parse_args()
    checkouts = {"this": REPO}
    if args.baseline:
        checkouts["baseline"] = args.baseline.resolve()
    results: dict[str, list[tuple[float, float, float]]] = {name: [] for name in checkouts}
    for _ in range(args.starts):
        for name, checkout in checkouts.items():
            results[name].append(start_once(checkout))
    medians = {}
    for name, rows in results.items():
        wall, cpu, cpu_runs = (statistics.median(col) for col in zip(*rows, strict=True))
        medians[name] = (wall, cpu, cpu_runs)
        print(
            f"{name:>8} ({checkouts[name]}): first answer {wall:.2f} s wall, server CPU "
            f"{cpu:.2f} s, {cpu_runs:.2f} s after /api/runs (medians of {len(rows)})"
        )
    if "baseline" in medians:
        (w1, c1, r1), (w0, c0, r0) = medians["this"], medians["baseline"]
        print(
            f"ratio baseline/this: wall {w0 / w1:.2f}x, CPU {c0 / c1:.2f}x, "
            f"CPU incl. the listing {r0 / r1:.2f}x"
        )
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
