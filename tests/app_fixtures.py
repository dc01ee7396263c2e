"""Fixtures and helpers of the service tests (tests/test_app_*.py).

Imported by the test modules with ``from app_fixtures import *`` (pytest puts tests/ on
sys.path). Holds:

- ``settings`` / ``client``: a TestClient over ``create_app`` with a tmp database and data
  directory and a ``FakeExecutor`` the test drives (no processes);
- ``fake_pipeline``: a stand-in for ``ilpo.running.pipeline.run_pipeline`` for fault tests (no
  torch,
  deterministic timing); the end-to-end test runs the real pipeline;
- ``Server``: a real ``ilpo serve`` process on a free loopback port.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, NoReturn

import httpx
import pytest
from app_fake_pipeline import fake_pipeline
from fastapi.testclient import TestClient

from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.main import create_app
from app.settings import Settings

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
REQUIRE_SERVICES_ENV = "ILPO_TEST_REQUIRE_SERVICES"
"""Set to 1 by scripts/test.sh, which installs Ray and PostgreSQL: there a missing or broken
one fails its tests instead of skipping them."""


def missing_service(reason: str) -> NoReturn:
    """Skips the test for lack of an optional service, or fails it where the service is
    required (``REQUIRE_SERVICES_ENV``)."""
    if os.environ.get(REQUIRE_SERVICES_ENV) == "1":
        pytest.fail(f"{reason} ({REQUIRE_SERVICES_ENV}=1: scripts/test.sh installs it)")
    pytest.skip(reason)


TINY_RUN: dict[str, Any] = {
    "env": "CartPole-v1",
    "method": "ilpo-mp",
    "expert": "deterministic",
    "seed": 0,
    "dataset_size": 300,
    "pretrain": {"epochs": 1},
    "latent": {"epochs": 1},
    "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
}
MINIMAL_RUN = {"env": "CartPole-v1", "method": "ilpo-mp", "expert": "deterministic", "seed": 0}


def wait_for(predicate: Callable[[], Any], timeout: float = 10.0, interval: float = 0.02) -> Any:
    """Polls until ``predicate()`` is truthy; returns it, or fails the test."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(interval)


# ----------------------------------------------------------------------------- in-process


class FakeExecutor(Executor):
    """Records what the supervisor asks; the test decides when a worker ends."""

    name = "fake"

    def __init__(self, outlive: bool = False) -> None:
        self.specs: dict[int, WorkerSpec] = {}
        self.exits: dict[str, WorkerExit] = {}
        self.alive: set[str] = set()
        self.terminated: list[str] = []
        self.killed: list[str] = []
        self.adoptable: set[str] = set()
        self.workers_outlive_server = outlive

    def start(self, spec: WorkerSpec) -> str:
        ref = f"fake:{spec.job_id}"
        self.specs[spec.job_id] = spec
        self.alive.add(ref)
        return ref

    def poll(self, ref: str) -> WorkerExit | None:
        ended = self.exits.pop(ref, None)
        if ended is not None:
            self.alive.discard(ref)
        return ended

    def terminate(self, ref: str) -> None:
        self.terminated.append(ref)

    def kill(self, ref: str) -> None:
        self.killed.append(ref)
        self.exits[ref] = WorkerExit(-9, "the worker was killed by SIGKILL", crashed=True)
        self._exited()

    def adopt(self, ref: str, job_id: int) -> bool:
        if ref in self.adoptable:
            self.alive.add(ref)
            return True
        return False

    # test controls
    def running(self) -> list[int]:
        return sorted(int(r.split(":")[1]) for r in self.alive)

    def exit(self, job_id: int, code: int = 0, crashed: bool = False) -> None:
        self.exits[f"fake:{job_id}"] = WorkerExit(code, f"exited with code {code}", crashed=crashed)
        self._exited()

    def _exited(self) -> None:
        if self.on_exit is not None:  # as a real executor's waiting thread does
            self.on_exit()


def make_settings(tmp_path: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = dict(
        data_dir=tmp_path / "data",
        database_url=f"sqlite:///{tmp_path / 'studio.db'}",
        supervisor_interval=0.25,  # the default: exits, submissions and cancels wake it
        heartbeat_timeout=30.0,
        cancel_grace=0.5,
        max_workers=2,
        token=None,
        static_dir=tmp_path / "no-static",
        # TestClient's requests say Host: testserver
        allowed_hosts=("localhost", "127.0.0.1", "::1", "testserver"),
    )
    values.update(overrides)
    return Settings.from_env(env={}, **values)


@pytest.fixture
def executor() -> FakeExecutor:
    return FakeExecutor()


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


@pytest.fixture
def client(settings: Settings, executor: FakeExecutor) -> Iterator[TestClient]:
    with TestClient(create_app(settings, executor)) as c:
        yield c


def run_status(client: TestClient, job_id: int, path: str = "runs") -> str:
    return client.get(f"/api/{path}/{job_id}").json()["status"]


def wait_status(
    client: TestClient, job_id: int, status: str, timeout: float = 10.0, path: str = "runs"
) -> dict[str, Any]:
    def check() -> dict[str, Any] | None:
        body = client.get(f"/api/{path}/{job_id}").json()
        return body if body["status"] == status else None

    return wait_for(check, timeout)


def ingest(
    client: TestClient | httpx.Client, job_id: int, token: str, body: Mapping[str, Any]
) -> httpx.Response:
    return client.post(
        f"/api/ingest/{job_id}", json=dict(body), headers={"Authorization": f"Bearer {token}"}
    )


def started(executor: FakeExecutor, job_id: int, timeout: float = 5.0) -> WorkerSpec:
    return wait_for(lambda: executor.specs.get(job_id), timeout)


# ----------------------------------------------------------------------------- real server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``python -m app.cli serve`` on 127.0.0.1, its output in ``log``."""

    def __init__(
        self,
        data_dir: Path,
        port: int | None = None,
        *,
        executor: str = "local",
        max_workers: int = 2,
        env: Mapping[str, str] | None = None,
        fake: bool = False,
    ) -> None:
        self.data_dir = data_dir
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = data_dir.parent / f"server-{self.port}-{time.monotonic_ns()}.log"
        self.args = [
            sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
            "--data-dir", str(data_dir), "--executor", executor,
            "--max-workers", str(max_workers), "--log-level", "warning",
        ]  # fmt: skip
        self.env = dict(os.environ)
        self.env.pop("ILPO_STUDIO_TOKEN", None)
        self.env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(TESTS)])
        # the product default: a loaded CI machine can delay a heartbeat by seconds
        self.env.setdefault("ILPO_STUDIO_HEARTBEAT_TIMEOUT", "30")
        self.env.setdefault("ILPO_STUDIO_CANCEL_GRACE", "2")
        if fake:
            self.env["ILPO_STUDIO_PIPELINE"] = "app_fake_pipeline:fake_pipeline"
        self.env.update(env or {})
        self.proc: subprocess.Popen[bytes] | None = None
        self.http = httpx.Client(base_url=self.url, timeout=10.0)
        self.startup_s: float | None = None
        self.seen_pids: set[int] = set()

    def start(self, timeout: float = 90.0) -> Server:
        # a generous deadline: it only guards a hang (an exit fails at once); a loaded
        # 2-core machine has taken over 15 s to import the app
        t0 = time.monotonic()
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(
                self.args, env=self.env, stdout=log, stderr=subprocess.STDOUT, cwd=REPO
            )
        deadline = t0 + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"server exited with {self.proc.returncode}:\n{self.log.read_text()}")
            try:
                if self.http.get("/api/health").status_code == 200:
                    self.startup_s = time.monotonic() - t0
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.02)
        pytest.fail(f"server not healthy in {timeout} s:\n{self.log.read_text()}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 15.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)

    def submit(self, config: Mapping[str, Any]) -> dict[str, Any]:
        resp = self.http.post("/api/runs", json=dict(config))
        assert resp.status_code == 201, resp.text
        return resp.json()

    def run(self, run_id: int) -> dict[str, Any]:
        body = self.http.get(f"/api/runs/{run_id}").json()
        self._remember(body)
        return body

    def _remember(self, run: Mapping[str, Any]) -> None:
        ref = run.get("worker_ref") or ""
        if ref.startswith("pid:"):
            self.seen_pids.add(int(ref.split(":")[1]))

    def wait(self, run_id: int, statuses: tuple[str, ...], timeout: float = 60.0) -> dict[str, Any]:
        def check() -> dict[str, Any] | None:
            body = self.run(run_id)
            return body if body["status"] in statuses else None

        return wait_for(check, timeout, interval=0.05)

    def worker_pids(self) -> list[int]:
        """Pids of every worker of this server the test has seen, and of every live worker
        whose spec lies in its data directory: a sweep's group worker too, which no run
        listing shows (one started as a test ended outlived it, retrying its report)."""
        return sorted(self.seen_pids | set(workers_of(self.data_dir)))


def is_worker(pid: int) -> bool:
    try:
        return b"app.worker" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def workers_of(data_dir: Path) -> list[int]:
    """Live local workers whose spec file lies under ``data_dir`` (their command line names
    it: ``python -m app.worker DATA_DIR/jobs/ID/spec.json``, or a forked worker's, which is its
    fork server's ``python -m app.worker --fork-server DATA_DIR/jobs/ ...``; the fork server
    is listed too: killing it leaves its workers running, they are listed on their own)."""
    needles = {f"{d}{os.sep}jobs{os.sep}".encode() for d in (data_dir, data_dir.resolve())}
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if b"app.worker" in cmdline and any(n in cmdline for n in needles):
            found.append(int(entry.name))
    return found


def kill_pids(pids: list[int]) -> None:
    """SIGKILLs the given worker processes (only if they still are workers: pids get reused)."""
    for pid in pids:
        if is_worker(pid):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)


@contextlib.contextmanager
def serving(data_dir: Path, **kwargs: Any) -> Iterator[Server]:
    """A started ``Server`` for a module fixture (several tests, one process start); stops it
    and kills its workers at the end, as ``servers`` does."""
    server = Server(data_dir, **kwargs).start()
    try:
        yield server
    finally:
        pids = server.worker_pids()
        server.stop(signal.SIGTERM, timeout=30)
        server.http.close()
        kill_pids(pids + workers_of(server.data_dir))  # and any it started while stopping


@pytest.fixture
def servers(tmp_path: Path) -> Iterator[Callable[..., Server]]:
    """Factory of real servers; stops them and kills their workers at the end."""
    made: list[Server] = []
    workers: set[int] = set()

    def make(**kwargs: Any) -> Server:
        kwargs.setdefault("data_dir", tmp_path / "data")
        server = Server(**kwargs)
        made.append(server)
        return server

    make.workers = workers  # type: ignore[attr-defined]
    yield make
    for server in made:
        workers.update(server.worker_pids())
    for server in made:
        server.stop(signal.SIGTERM, timeout=30)  # graceful: a Ray instance shuts down with it
        server.http.close()
        workers.update(workers_of(server.data_dir))  # any it started while stopping
    kill_pids(sorted(workers))


__all__ = [
    "MINIMAL_RUN",
    "TINY_RUN",
    "FakeExecutor",
    "Server",
    "client",
    "executor",
    "fake_pipeline",
    "free_port",
    "ingest",
    "is_worker",
    "kill_pids",
    "make_settings",
    "run_status",
    "servers",
    "serving",
    "settings",
    "started",
    "wait_for",
    "wait_status",
    "workers_of",
]


def read_sse(text: str) -> list[tuple[str, Any]]:
    """(event, data) of each SSE message in ``text`` (comments and keepalives skipped)."""
    out = []
    for block in text.split("\n\n"):
        lines = [ln for ln in block.splitlines() if not ln.startswith(":")]
        name = next((ln[7:] for ln in lines if ln.startswith("event: ")), None)
        data = next((ln[6:] for ln in lines if ln.startswith("data: ")), None)
        if name:
            out.append((name, json.loads(data) if data else None))
    return out


def check_buckets(
    got: Mapping[str, Any],
    points: list[tuple[int, float]],
    max_points: int,
    after: int = -(2**62),
) -> None:
    """A downsampled read of ``points`` (the series' points inside the read's range, in
    arrival order) partitions (after, last step] into consecutive buckets (prev step, step],
    each reporting exactly the last value, min and max of its own points."""
    ordered = sorted(points, key=lambda p: p[0])  # stable: equal steps keep arrival order
    steps = [s for s, _ in ordered]
    assert got["downsampled"] is True
    assert got["count"] == len(points)
    assert len(got["steps"]) <= max_points
    prev = after
    for step, value, vmin, vmax in zip(
        got["steps"], got["values"], got["min"], got["max"], strict=True
    ):
        bucket = [
            v
            for _, v in ordered[bisect.bisect_right(steps, prev) : bisect.bisect_right(steps, step)]
        ]
        assert bucket, (prev, step)
        assert (value, vmin, vmax) == (bucket[-1], min(bucket), max(bucket))
        prev = step
    assert prev == steps[-1]
