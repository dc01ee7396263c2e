"""Issue 30's targets, side by side with the old code in the same run.

    python bench/bench_memory.py [--old REV] [--only rss,readers,group]

Each figure is measured on a real server on loopback, first running the code of ``--old``
(default ``6a8dcce``, before issue 30: ``git archive`` into a temporary directory), then
this checkout's; both use this checkout's tests/ helpers (the fake pipeline and fake group,
standard library only: no torch).

- rss: the server's peak RSS growth (``VmHWM`` reset through ``/proc/PID/clear_refs``) for
  one request of each kind: an external run with a 50 MB config, the run listing after it,
  4 concurrent reads of that run, a 30 MB upload whose zip directory holds 600,000 entries,
  the issue's 5.3 KB sweep (50 noises x 255 |Z| x 1,000 seeds).   target: <= 256 MiB each
- readers: ``--clients`` concurrent gzip readers of 1-2 MB metric replies while two runs
  train: p50/p99 latency, the server's CPU per read, and the training runs' points per
  second against the same two runs without readers (``--revalidate``: each reader sends the
  last reply's ETag back, as a browser's cache does: unchanged data answers 304).
                                               target: p99 <= 1 s, training slowed <= 10 %
- group: a 300-member sweep group idling in the fake group: the server's CPU seconds per
  second and the worker's threads.              target: one sink's heartbeats, not 300
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
MIB = 1024 * 1024


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self, code: Path, data_dir: Path, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        full = dict(os.environ, PYTHONPATH=os.pathsep.join([str(code), str(TESTS)]))
        full.pop("ILPO_STUDIO_TOKEN", None)
        full.update(ILPO_STUDIO_PIPELINE="app_fake_pipeline:fake_pipeline", **env)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
             "--data-dir", str(data_dir), "--log-level", "warning", "--max-workers", "2"],
            env=full, cwd=code, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.http = httpx.Client(base_url=self.url, timeout=600)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if self.http.get("/api/health").status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("the server did not start")

    def status(self, field: str) -> int:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
        return 0

    def reset_peak(self) -> None:
        Path(f"/proc/{self.proc.pid}/clear_refs").write_text("5")

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        self.http.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def peak_growth(server: Server, request: Any) -> tuple[float, str]:
    """(MiB the server's peak RSS grew by during ``request()``, what it answered)."""
    base = server.status("VmRSS")
    server.reset_peak()
    t0 = time.perf_counter()
    answer = request()
    dt = time.perf_counter() - t0
    return (server.status("VmHWM") - base) / MIB, f"{answer} in {dt:.1f} s"


def crafted_upload(entries: int) -> bytes:
    """A small valid .npz whose central directory repeats its first record ``entries``
    times (the issue's attack file held 5,000,000)."""
    import numpy as np

    buf = io.BytesIO()
    states = np.zeros((10, 4), dtype=np.float32)
    meta = {"format": "ilpo-dataset", "version": 1, "env_id": "CartPole-v1", "size": 10}
    np.savez(buf, states=states, next_states=states, episodes=np.zeros(10, dtype=np.int32),
             metadata=np.array(json.dumps(meta)))  # fmt: skip
    data = buf.getvalue()
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        zf.infolist()
    eocd = data.rfind(b"PK\x05\x06")
    *_, cd_offset, _ = struct.unpack_from("<4s4H2LH", data, eocd)
    n, m, k = struct.unpack_from("<3H", data, cd_offset + 28)
    record = data[cd_offset : cd_offset + 46 + n + m + k]
    directory = record * entries
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, len(directory),
                      cd_offset, 0)  # fmt: skip
    return data[:cd_offset] + directory + end


SWEEP_ATTACK = {
    "env": "CartPole-v1",
    "methods": ["ilpo", "ilpo-mp", "guided"],
    "experts": [f"noisy:{n / 100:.2f}" for n in range(1, 51)],
    "latents": {m: list(range(2, 257)) for m in ("ilpo", "ilpo-mp", "guided")},
    "seeds": 1000,
}


def bench_rss(code: Path, tmp: Path) -> dict[str, float]:
    server = Server(code, tmp / "data")
    out: dict[str, float] = {}
    try:
        http = server.http
        config = {"blob": "x" * (50 * MIB)}
        small = {"blob": "x" * (900 * 1024)}  # under the new body limit: stored by both
        http.post("/api/runs/external", json={"name": "small", "config": small})

        def external() -> int:
            return http.post(
                "/api/runs/external", json={"name": "big", "config": config}
            ).status_code

        def listing() -> str:
            resp = http.get("/api/runs")
            return f"{resp.status_code}, {len(resp.content) / MIB:.1f} MiB"

        def four_reads() -> str:
            codes: list[int] = []
            run_id = http.get("/api/runs").json()["items"][0]["id"]  # the newest run

            def one() -> None:
                with httpx.Client(base_url=server.url, timeout=600) as h:
                    codes.append(h.get(f"/api/runs/{run_id}").status_code)

            threads = [threading.Thread(target=one) for _ in range(4)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            return ",".join(map(str, codes))

        upload = crafted_upload(600_000)

        def crafted() -> int:
            headers = {"Content-Type": "application/octet-stream"}
            return http.post("/api/datasets", content=upload, headers=headers).status_code

        def sweep() -> int:
            return http.post("/api/sweeps", json=SWEEP_ATTACK).status_code

        for name, request in (
            ("external run, 50 MB config", external),
            ("GET /api/runs after it", listing),
            ("4 concurrent GET /api/runs/{id}", four_reads),
            (f"upload {len(upload) / MIB:.0f} MB, 600,000 zip entries", crafted),
            ("sweep 50 x 255 x 1000 (5 KB)", sweep),
        ):
            try:
                grown, what = peak_growth(server, request)
            except (httpx.HTTPError, IndexError, KeyError) as exc:
                grown, what = float("nan"), f"error {type(exc).__name__}"
            out[name] = grown
            print(f"  {name:<44} peak RSS +{grown:8.1f} MiB   ({what})", flush=True)
    finally:
        server.stop()
    return out


def bench_readers(
    code: Path, tmp: Path, clients: int, seconds: float, revalidate: bool = False
) -> dict[str, float]:
    server = Server(code, tmp / "data", FAKE_STEP_SLEEP="0.002")
    try:
        http = server.http
        created = http.post("/api/runs/external", json={"name": "history"}).json()
        run_id, token = created["run"]["id"], created["ingest_token"]
        headers = {"Authorization": f"Bearer {token}"}
        keys = [f"remap/k{i}" for i in range(8)]
        for seq, start in enumerate(range(0, 40_000, 5_000)):
            batch = [{"step": s, "metrics": dict.fromkeys(keys, 1.0 / (s + 1))}
                     for s in range(start, start + 5_000)]  # fmt: skip
            http.post(f"/api/ingest/{run_id}", json={"seq": seq, "points": batch}, headers=headers)
        run = {"env": "CartPole-v1", "method": "ilpo-mp", "expert": "deterministic",
               "remap": {"steps": 1_000_000}}  # fmt: skip
        training = [http.post("/api/runs", json={**run, "seed": i}).json()["id"] for i in (1, 2)]
        time.sleep(8)

        def trained() -> int:
            return sum(http.get(f"/api/runs/{r}").json()["metric_points"] for r in training)

        a = trained()
        time.sleep(seconds / 2)
        idle_rate = (trained() - a) / (seconds / 2)
        url = f"/api/runs/{run_id}/metrics"
        params = {"max_points": 5000}
        size = len(http.get(url, params=params, headers={"Accept-Encoding": "identity"}).content)

        def readers(duration: float) -> tuple[list[float], int, int]:
            """(latencies, replies 304, errors) of ``clients`` readers for ``duration``."""
            latencies: list[float] = []
            counts = [0, 0]
            stop = time.monotonic() + duration
            lock = threading.Lock()

            def reader() -> None:
                etag = None  # a browser's cache: the last reply's ETag, sent back (--revalidate)
                with httpx.Client(base_url=server.url, timeout=60) as h:  # sends Accept-Encoding
                    while time.monotonic() < stop:
                        t0 = time.perf_counter()
                        sent = {"If-None-Match": etag} if revalidate and etag else {}
                        try:
                            resp = h.get(url, params=params, headers=sent)
                        except httpx.HTTPError:
                            with lock:
                                counts[1] += 1
                            continue
                        etag = resp.headers.get("etag", etag)
                        with lock:
                            latencies.append(time.perf_counter() - t0)
                            counts[0] += resp.status_code == 304

            threads = [threading.Thread(target=reader) for _ in range(clients)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            return latencies, counts[0], counts[1]

        b, cpu0, t0 = trained(), server.cpu_s(), time.monotonic()
        latencies, unchanged, errors = readers(seconds)
        busy = time.monotonic() - t0
        busy_rate = (trained() - b) / busy
        cpu_per_read = (server.cpu_s() - cpu0) / max(1, len(latencies))
        for r in training:
            http.post(f"/api/runs/{r}/cancel")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(
            http.get(f"/api/runs/{r}").json()["status"] == "running" for r in training
        ):
            time.sleep(0.5)
        # the reads alone (no run trains): the server's CPU per read, less load-sensitive
        cpu1 = server.cpu_s()
        quiet, _, _ = readers(seconds / 2)
        quiet_cpu = (server.cpu_s() - cpu1) / max(1, len(quiet))
        q = statistics.quantiles(latencies, n=100, method="inclusive")
        out = {
            "p50": statistics.median(latencies), "p99": q[98],
            "rps": len(latencies) / seconds, "slowdown": 1 - busy_rate / max(idle_rate, 1e-9),
            "cpu_per_read": cpu_per_read, "quiet_cpu_per_read": quiet_cpu,
            "not_modified": unchanged / max(1, len(latencies)), "errors": errors,
        }  # fmt: skip
        print(
            f"  {clients} gzip readers of a {size / MIB:.1f} MB reply: {out['rps']:.0f} req/s, "
            f"p50 {out['p50'] * 1000:.0f} ms, p99 {out['p99'] * 1000:.0f} ms"
            + (f", {out['not_modified'] * 100:.0f} % answered 304" if revalidate else "")
            + f", {errors} errors; training {idle_rate:.0f} -> {busy_rate:.0f} points/s "
            f"({out['slowdown'] * 100:+.0f} % slower); server CPU {cpu_per_read * 1000:.1f} ms "
            f"per read (ingest included), {quiet_cpu * 1000:.1f} ms per read alone "
            f"({len(quiet) / (seconds / 2):.0f} req/s); load average {os.getloadavg()[0]:.1f}",
            flush=True,
        )
        time.sleep(3)
        return out
    finally:
        server.stop()


def bench_group(code: Path, tmp: Path, members: int, seconds: float) -> dict[str, float]:
    server = Server(
        code, tmp / "data", ILPO_STUDIO_GROUP="app_fake_pipeline:fake_group",
        FAKE_STEP_SLEEP="30",
    )  # fmt: skip
    try:
        http = server.http
        base_cpu = server.cpu_s()
        time.sleep(3)
        idle = (server.cpu_s() - base_cpu) / 3
        sweep = {"env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"],
                 "seeds": members, "remaps": 1, "run": {"remap": {"steps": 100}}}  # fmt: skip
        sweep_id = http.post("/api/sweeps", json=sweep).json()["id"]
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # every member started
            runs = http.get(f"/api/sweeps/{sweep_id}/runs").json()
            if all(r["status"] == "running" for r in runs):
                break
            time.sleep(1)
        worker = None
        while worker is None and time.monotonic() < deadline:
            worker = next(
                (int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()
                 and _parent(p) == server.proc.pid and b"app.worker" in _cmdline(p)), None,
            )  # fmt: skip
            time.sleep(0.5)
        threads, stable = -1, 0
        while stable < 5 and time.monotonic() < deadline:  # the worker has set up its sinks
            now = len(list(Path(f"/proc/{worker}/task").iterdir())) if worker else -1
            stable = stable + 1 if now == threads else 0
            threads = now
            time.sleep(1)
        c0, t0 = server.cpu_s(), time.monotonic()
        h0 = time.perf_counter()
        health = []
        while time.monotonic() - t0 < seconds:
            h0 = time.perf_counter()
            http.get("/api/health")
            health.append(time.perf_counter() - h0)
            time.sleep(0.5)
        cpu = (server.cpu_s() - c0) / (time.monotonic() - t0)
        t1 = time.perf_counter()
        http.post(f"/api/sweeps/{sweep_id}/cancel")
        cancel = time.perf_counter() - t1
        if worker:  # the fake group sleeps 30 s a step: not worth waiting for its stop
            with contextlib.suppress(OSError):
                os.kill(worker, signal.SIGKILL)
        print(
            f"  {members}-member group: server CPU {cpu * 100:.0f} % (idle {idle * 100:.0f} %), "
            f"worker threads {threads}, /api/health max {max(health) * 1000:.0f} ms, "
            f"cancel answered in {cancel:.1f} s",
            flush=True,
        )
        return {"cpu": cpu, "threads": threads, "health": max(health)}
    finally:
        server.stop()


def _parent(proc: Path) -> int:
    try:
        return int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


def _cmdline(proc: Path) -> bytes:
    try:
        return (proc / "cmdline").read_bytes()
    except OSError:
        return b""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", default="6a8dcce", help="the baseline revision")
    parser.add_argument("--only", default="rss,readers,group")
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--members", type=int, default=300)
    parser.add_argument(
        "--revalidate",
        action="store_true",
        help="readers send the last reply's ETag back (If-None-Match), as a browser's cache does",
    )
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-memory-"))
    old = tmp / "old"
    old.mkdir()
    archive = subprocess.run(
        ["git", "archive", args.old], cwd=REPO, capture_output=True, check=True
    )
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
    trees = {"old": old, "new": REPO}
    results: dict[str, dict[str, dict[str, float]]] = {}
    try:
        for name in args.only.split(","):
            results[name] = {}
            for label, code in trees.items():
                print(f"{name} ({label}: {args.old if label == 'old' else 'this checkout'})")
                work = tmp / f"{name}-{label}"
                if name == "rss":
                    results[name][label] = bench_rss(code, work)
                elif name == "readers":
                    results[name][label] = bench_readers(
                        code, work, args.clients, args.seconds, args.revalidate
                    )
                elif name == "group":
                    results[name][label] = bench_group(code, work, args.members, args.seconds)
        if "rss" in results:
            worst = max(v for v in results["rss"]["new"].values() if v == v)
            print(f"rss: worst single request +{worst:.0f} MiB (target <= 256 MiB: "
                  f"{'met' if worst <= 256 else 'MISSED'})")  # fmt: skip
        if "readers" in results:
            new, base = results["readers"]["new"], results["readers"]["old"]
            ratio = base["p99"] / new["p99"]
            slowed, was = new["slowdown"] * 100, base["slowdown"] * 100
            print(f"readers: p99 {new['p99']:.2f} s vs {base['p99']:.2f} s (x{ratio:.1f}); "
                  f"training slowed {slowed:.0f} % vs {was:.0f} % (targets p99 <= 1 s, "
                  "<= 10 %)")  # fmt: skip
            for key, what in (("cpu_per_read", "while two runs train"),
                              ("quiet_cpu_per_read", "alone")):  # fmt: skip
                ratio = base[key] / max(new[key], 1e-9)
                print(f"readers: server CPU per read {what} {new[key] * 1000:.1f} ms vs "
                      f"{base[key] * 1000:.1f} ms (x{ratio:.1f})")  # fmt: skip
        if "group" in results:
            new, base = results["group"]["new"], results["group"]["old"]
            print(f"group: server CPU {new['cpu'] * 100:.0f} % vs {base['cpu'] * 100:.0f} %, "
                  f"worker threads {new['threads']:.0f} vs {base['threads']:.0f}")  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
