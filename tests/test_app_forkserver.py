"""The local executor's fork server (app/executors/forkserver.py): jobs forked from a process
that imported their entry once behave as ``python -m app.worker`` ones did, and every way it
can fail still starts the job."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import REPO, TESTS, is_worker, make_settings, wait_for, workers_of

from app.executors import make_executor
from app.executors.base import WorkerExit, WorkerSpec
from app.executors.local import LocalExecutor, describe_returncode

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the fork server is Linux's")

ENTRY = "forkserver_entries:record"


def job_spec(data_dir: Path, job_id: int, seed: int, entry: str = ENTRY) -> WorkerSpec:
    job = data_dir / "jobs" / str(job_id)
    return WorkerSpec.model_validate({
        "job_id": job_id, "kind": "run", "config": {"seed": seed}, "out_dir": str(job / "out"),
        "data_dir": str(data_dir), "log_path": str(job / "worker.log"),
        "server_url": "http://127.0.0.1:1", "token": f"job-token-{job_id}", "entry": entry,
        "report_timeout": 0.2, "heartbeat_interval": 0.1,
    })  # fmt: skip


def proc_of(spec: WorkerSpec) -> dict[str, Any]:
    """What the job's worker process recorded about itself (forkserver_entries.record)."""
    path = Path(spec.out_dir) / "proc.json"
    data: dict[str, Any] = wait_for(lambda: path.exists() and json.loads(path.read_text()))
    return data


def exit_of(executor: LocalExecutor, ref: str, timeout: float = 10.0) -> WorkerExit:
    result: WorkerExit = wait_for(lambda: executor.poll(ref), timeout=timeout)
    return result


@pytest.fixture
def worker_env(monkeypatch: pytest.MonkeyPatch) -> None:
    # the server's environment: its own token, and the tests' entries on PYTHONPATH
    monkeypatch.setenv("ILPO_STUDIO_TOKEN", "studio-secret")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), str(TESTS)]))


@pytest.fixture
def executor(tmp_path: Path, worker_env: None) -> Iterator[LocalExecutor]:
    executor = LocalExecutor(data_dir=tmp_path / "data", preload=(ENTRY,))
    exits = threading.Event()
    executor.on_exit = exits.set
    executor.warm_up()
    yield executor
    executor.close()


def fork_server_pid(executor: LocalExecutor) -> int:
    server = executor._fork_server
    assert server is not None
    return server.proc.pid


def test_a_forked_jobs_exit_reaches_poll_as_a_popen_childs_would(
    executor: LocalExecutor, tmp_path: Path
) -> None:
    data = tmp_path / "data"
    specs = [job_spec(data, 1, seed=0), job_spec(data, 2, seed=1), job_spec(data, 3, seed=2)]
    refs = [executor.start(spec) for spec in specs]
    assert proc_of(specs[0])["ppid"] == fork_server_pid(executor)  # forked, not Popen'd
    proc_of(specs[2])  # running its sleep
    executor.kill(refs[2])
    exits = [exit_of(executor, ref) for ref in refs]
    assert exits == [
        WorkerExit(0, describe_returncode(0), crashed=False),
        WorkerExit(1, describe_returncode(1), crashed=False),
        WorkerExit(-signal.SIGKILL, describe_returncode(-signal.SIGKILL), crashed=True),
    ]
    assert "RuntimeError: the job failed on purpose" in Path(specs[1].log_path).read_text()


def test_a_forked_worker_is_a_worker_of_its_own(executor: LocalExecutor, tmp_path: Path) -> None:
    data = tmp_path / "data"
    spec = job_spec(data, 7, seed=2)
    ref = executor.start(spec)
    proc = proc_of(spec)
    pid = proc["pid"]
    assert ref.startswith(f"pid:{pid}:") and proc["ppid"] == fork_server_pid(executor)
    # it leads its own session and process group (the supervisor's killpg)
    assert proc["pgid"] == proc["sid"] == pid
    # the environment Popen gave: the job's token, never the studio's
    env = proc["env"]
    assert env["ILPO_STUDIO_INGEST_TOKEN"] == "job-token-7"
    assert "ILPO_STUDIO_TOKEN" not in env
    assert env["ILPO_DATA_DIR"] == str(data) and env["PYTHONUNBUFFERED"] == "1"
    # a fresh ``python -m app.worker``'s cwd and sys.path: the job's folder, then PYTHONPATH
    job_dir = str(Path(spec.log_path).parent)
    assert proc["cwd"] == job_dir and proc["sys_path"][0] == job_dir
    assert str(TESTS) in proc["sys_path"][1:4]
    assert str(data / "jobs") not in proc["sys_path"]  # the fork server's own cwd is not
    wait_for(lambda: "hello from job seed 2" in Path(spec.log_path).read_text())
    assert f"[worker] job 7 (run) pid {pid}" in Path(spec.log_path).read_text()
    # the tests' fixtures and a restarted server's adoption recognise it
    assert is_worker(pid) and pid in workers_of(data)
    assert LocalExecutor(fork_server=False).adopt(ref, 7)
    executor.kill(ref)
    assert exit_of(executor, ref).returncode == -signal.SIGKILL
    assert not is_worker(pid)


def test_the_setting_off_starts_workers_with_popen(tmp_path: Path, worker_env: None) -> None:
    settings = make_settings(tmp_path, fork_server=False)
    executor = make_executor(settings)
    assert isinstance(executor, LocalExecutor) and not executor.use_fork_server
    executor.warm_up()
    spec = job_spec(settings.data_dir, 1, seed=0)
    ref = executor.start(spec)
    assert proc_of(spec)["ppid"] == os.getpid()  # this process's child: Popen
    assert exit_of(executor, ref) == WorkerExit(0, describe_returncode(0))
    executor.close()


def test_the_environment_variable_turns_the_fork_server_off() -> None:
    from app.settings import Settings

    assert Settings.from_env(env={"ILPO_STUDIO_FORK_SERVER": "0"}).fork_server is False
    assert Settings.from_env(env={}).fork_server is True


def test_a_fork_server_that_runs_a_thread_refuses_and_the_job_starts_with_popen(
    executor: LocalExecutor, tmp_path: Path
) -> None:
    # the entry's import starts a thread in the fork server: forking it now is unsafe
    spec = job_spec(tmp_path / "data", 1, seed=0, entry="forkserver_threaded_entry:record")
    ref = executor.start(spec)
    assert proc_of(spec)["ppid"] == os.getpid()
    assert exit_of(executor, ref) == WorkerExit(0, describe_returncode(0))


def test_a_killed_fork_server_leaves_its_job_running_and_the_next_job_starts(
    executor: LocalExecutor, tmp_path: Path
) -> None:
    data = tmp_path / "data"
    running = job_spec(data, 1, seed=2)
    ref = executor.start(running)
    pid = proc_of(running)["pid"]
    server = executor._fork_server
    assert server is not None
    os.kill(server.proc.pid, signal.SIGKILL)
    wait_for(lambda: server.dead)
    # the job trains on, watched as an adopted worker is: its exit status is lost
    assert is_worker(pid) and executor.poll(ref) is None
    executor.kill(ref)
    assert exit_of(executor, ref) == WorkerExit(
        None, "the adopted worker exited (exit status unknown)"
    )
    # the next job starts at once (Popen) while a new fork server imports for later ones
    after = job_spec(data, 2, seed=0)
    assert exit_of(executor, executor.start(after)) == WorkerExit(0, describe_returncode(0))
    assert proc_of(after)["ppid"] == os.getpid()
    assert executor._fork_server is not server


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS runs no pool on one core")
def test_an_entry_that_imports_numpy_is_still_forked(
    tmp_path: Path, worker_env: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    # numpy's OpenBLAS runs an idle thread pool from its import on (the suite's
    # OMP_NUM_THREADS=1 hides it; a server has none): the fork server stops it as OpenBLAS's
    # at-fork handler does, then forks. Before, it refused: every real training used Popen.
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    executor = LocalExecutor(data_dir=tmp_path / "data", preload=("forkserver_numpy_entry:record",))
    try:
        spec = job_spec(tmp_path / "data", 1, seed=0, entry="forkserver_numpy_entry:record")
        ref = executor.start(spec)
        assert proc_of(spec)["ppid"] == fork_server_pid(executor)
        assert exit_of(executor, ref) == WorkerExit(0, describe_returncode(0))
    finally:
        executor.close()


def test_closing_the_executor_ends_the_fork_server_and_not_its_workers(
    executor: LocalExecutor, tmp_path: Path
) -> None:
    spec = job_spec(tmp_path / "data", 1, seed=2)
    ref = executor.start(spec)
    pid = proc_of(spec)["pid"]
    server = executor._fork_server
    assert server is not None
    executor.close()  # the server's shutdown: the fork server's stdin closes
    assert server.proc.returncode == 0
    # the worker trains on, and the next server adopts it
    assert is_worker(pid)
    again = LocalExecutor(data_dir=tmp_path / "data")
    assert again.adopt(ref, 1) and again.poll(ref) is None
    again.kill(ref)
    assert exit_of(again, ref) == WorkerExit(
        None, "the adopted worker exited (exit status unknown)"
    )
