"""Local worker processes: ``python -m app.worker SPEC`` per job, in its own session.

Workers run in their own session (process group), so a Ctrl-C in the server's terminal does
not kill them and a restarted server can adopt them; they print to the job's log file. The
reference ``pid:<pid>:<start time>`` guards adoption against pid reuse.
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

    def __init__(self, python: str | None = None) -> None:
        self.python = python or sys.executable
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._adopted: dict[str, int] = {}

    def start(self, spec: WorkerSpec) -> str:
        log_path = Path(spec.log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        spec_path = log_path.parent / "spec.json"
        spec.save(spec_path)
        env = dict(os.environ)
        # a worker needs only its job's token: never the studio's (nor a way to forge others)
        env.pop("ILPO_STUDIO_TOKEN", None)
        env["ILPO_STUDIO_INGEST_TOKEN"] = spec.token
        env["ILPO_DATA_DIR"] = spec.data_dir
        env["PYTHONUNBUFFERED"] = "1"  # the log tail of a killed worker is then current
        env["PYTHONPATH"] = os.pathsep.join(p for p in (_APP_PARENT, env.get("PYTHONPATH")) if p)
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
        ref = f"pid:{proc.pid}:{_start_time(proc.pid) or ''}"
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
            return WorkerExit(code, describe_returncode(code), crashed=code < 0)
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
        # Workers keep running: the next server on this data directory adopts them.
        self._procs.clear()
