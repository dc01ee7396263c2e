"""Local worker processes: one per job, in its own session.

A worker is a child forked by the executor's fork server (``app.executors.forkserver``: torch
and the pipeline imported once), or else ``python -m app.worker SPEC`` (the setting
``fork_server`` off, another interpreter, not Linux, or the fork server could not start,
refused or died). Either way workers run in their own session (process group), so a Ctrl-C in
the server's terminal does not kill them and a restarted server can adopt them; they print to
the job's log file. The reference ``pid:<pid>:<start time>`` guards adoption against pid reuse.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.executors.forkserver import ForkServer, StartRequest

_APP_PARENT = str(Path(__file__).resolve().parents[2])  # the directory holding the app package


def _start_time(pid: int) -> str | None:
    """Process start time in clock ticks since boot (Linux); None elsewhere or if gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[-1].split()
    return fields[19] if len(fields) > 19 else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (exited, not yet reaped by its old parent) is not alive
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
        return state != "Z"
    except (OSError, IndexError):
        return True


def _worker_exit(code: int) -> WorkerExit:
    """A worker's exit from its return code (negative: the signal that killed it)."""
    return WorkerExit(code, describe_returncode(code), crashed=code < 0)


def _ref(pid: int) -> str:
    """A worker's reference: its pid and start time (adoption checks both: pids get reused)."""
    return f"pid:{pid}:{_start_time(pid) or ''}"


def _parse(ref: str) -> tuple[int, str | None]:
    parts = ref.split(":")
    if len(parts) < 2 or parts[0] != "pid":
        raise ValueError(f"not a local worker reference: {ref!r}")
    return int(parts[1]), (parts[2] if len(parts) > 2 and parts[2] else None)


def describe_returncode(code: int) -> str:
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (killed: out of memory, or kill -9)" if -code == signal.SIGKILL else ""
        return f"the worker was killed by {name}{hint}"
    return f"the worker exited with code {code}"


class LocalExecutor(Executor):
    name = "local"
    workers_outlive_server = True

    def __init__(
        self,
        python: str | None = None,
        *,
        fork_server: bool = True,
        data_dir: Path | str | None = None,
        preload: tuple[str, ...] = (),
    ) -> None:
        self.python = python or sys.executable
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._adopted: dict[str, int] = {}
        # the fork server only forks this interpreter, on Linux (/proc: its thread check)
        self.use_fork_server = (
            fork_server and self.python == sys.executable and sys.platform == "linux"
        )
        self._data_dir = str(data_dir) if data_dir is not None else None
        self._preload = preload
        self._fork_server: ForkServer | None = None
        self._fork_restarts = 0
        self._forked: dict[str, ForkServer] = {}  # a forked worker's ref -> its fork server

    MAX_FORK_RESTARTS = 3
    """Fork servers started after the first one died; then every job uses Popen."""

    def warm_up(self) -> None:
        # Starts the fork server's imports now; the first start waits for them (a Popen
        # worker would spend that time importing the same).
        if self.use_fork_server and self._data_dir is not None and self._fork_server is None:
            self._start_fork_server(self._data_dir)

    def _start_fork_server(self, data_dir: str) -> ForkServer | None:
        env = self._base_env()
        env.pop("ILPO_STUDIO_INGEST_TOKEN", None)
        try:
            self._fork_server = ForkServer(
                self.python,
                os.path.join(data_dir, "jobs") + os.sep,
                self._preload,
                env,
                on_exit=self._exited,
            )
        except OSError as exc:
            print(f"[local executor] no fork server ({exc}): Popen", file=sys.stderr)
            self.use_fork_server = False
            return None
        return self._fork_server

    def _exited(self) -> None:
        if self.on_exit is not None:
            self.on_exit()

    def _usable_fork_server(self, spec: WorkerSpec) -> ForkServer | None:
        if not self.use_fork_server:
            return None
        if self._data_dir is None:
            self._data_dir = spec.data_dir
        if spec.data_dir != self._data_dir:
            return None  # its command line names another data directory's jobs/
        server = self._fork_server
        if server is None:
            return self._start_fork_server(self._data_dir)
        if server.dead:
            # This job starts with Popen at once; a new fork server imports for later ones.
            if self._fork_restarts < self.MAX_FORK_RESTARTS:
                self._fork_restarts += 1
                self._start_fork_server(self._data_dir)
            else:
                self._fork_server = None
                self.use_fork_server = False
            return None
        return server

    def _base_env(self) -> dict[str, str]:
        env = dict(os.environ)
        # a worker needs only its job's token: never the studio's (nor a way to forge others)
        env.pop("ILPO_STUDIO_TOKEN", None)
        env["PYTHONUNBUFFERED"] = "1"  # the log tail of a killed worker is then current
        env["PYTHONPATH"] = os.pathsep.join(p for p in (_APP_PARENT, env.get("PYTHONPATH")) if p)
        return env

    def start(self, spec: WorkerSpec) -> str:
        log_path = Path(spec.log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        spec_path = log_path.parent / "spec.json"
        spec.save(spec_path)
        env = self._base_env()
        env["ILPO_STUDIO_INGEST_TOKEN"] = spec.token
        env["ILPO_DATA_DIR"] = spec.data_dir
        server = self._usable_fork_server(spec)
        if server is not None:
            request = StartRequest(
                spec_path=str(spec_path),
                log_path=str(log_path),
                cwd=str(log_path.parent),
                env=env,
                entry=spec.entry,
            )
            pid = server.start(request)
            if pid is not None:
                ref = _ref(pid)
                self._forked[ref] = server
                return ref
        with open(log_path, "ab") as log:
            proc = subprocess.Popen(
                [self.python, "-m", "app.worker", str(spec_path)],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=log_path.parent,
                env=env,
                start_new_session=True,
            )
        ref = _ref(proc.pid)
        self._procs[ref] = proc
        threading.Thread(
            target=self._wait, args=(proc,), name=f"wait-{proc.pid}", daemon=True
        ).start()
        return ref

    def _wait(self, proc: subprocess.Popen[bytes]) -> None:
        # One waiting thread per child: its exit wakes the supervisor (``poll`` then reads the
        # code), so a finished job is settled and the next one started without polling fast.
        proc.wait()
        if self.on_exit is not None:
            self.on_exit()

    def poll(self, ref: str) -> WorkerExit | None:
        proc = self._procs.get(ref)
        if proc is not None:
            code = proc.poll()
            if code is None:
                return None
            del self._procs[ref]
            return _worker_exit(code)
        forked = self._forked.get(ref)
        if forked is not None:
            known, code = forked.exit_of(_parse(ref)[0])
            if not known:
                return None  # running, or exited and about to be reported: the server reaps it
            del self._forked[ref]
            if code is not None:
                return _worker_exit(code)
            # The fork server died before it reaped this child: its exit status is lost, the
            # ref settles as an adopted worker's (alive or not, "exit status unknown").
        pid, started = _parse(ref)
        if _alive(pid) and (started is None or _start_time(pid) in (None, started)):
            return None
        self._adopted.pop(ref, None)
        return WorkerExit(None, "the adopted worker exited (exit status unknown)")

    def _signal(self, ref: str, sig: int) -> None:
        pid, _ = _parse(ref)
        try:
            os.killpg(pid, sig)  # the worker leads its own process group
        except (ProcessLookupError, PermissionError):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)

    def terminate(self, ref: str) -> None:
        self._signal(ref, signal.SIGTERM)

    def kill(self, ref: str) -> None:
        self._signal(ref, signal.SIGKILL)

    def adopt(self, ref: str, job_id: int) -> bool:
        try:
            pid, started = _parse(ref)
        except ValueError:
            return False
        if not _alive(pid):
            return False
        if started is not None and _start_time(pid) not in (None, started):
            return False  # the pid was reused by another process
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            cmdline = None
        if cmdline is not None and b"app.worker" not in cmdline:
            return False
        self._adopted[ref] = job_id
        return True

    def close(self) -> None:
        # Workers keep running: the next server on this data directory adopts them (the fork
        # server exits as its stdin closes; its children run on).
        self._procs.clear()
        self._forked.clear()
        if self._fork_server is not None:
            self._fork_server.close()
            self._fork_server = None
