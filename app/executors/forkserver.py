"""A pre-imported fork server for local workers: one per ``LocalExecutor``.

``python -m app.worker --fork-server DATA_DIR/jobs/ [ENTRY...]`` imports ``app.worker`` and the
given entries (the run pipeline: torch) once, then forks a child per job, so a job starts in
milliseconds instead of re-importing torch (~2.5 s of CPU). Its command line names
``app.worker`` and the data directory's ``jobs/`` on purpose: a forked child keeps its parent's
command line, and ``LocalExecutor.adopt`` and the tests' ``is_worker``/``workers_of`` recognise
workers by exactly those two strings. (The fork server itself matches them too: killing it, as
the tests' teardown does, leaves its children running.)

Protocol, JSON lines over the server's stdin/stdout, one pydantic model per message:
executor -> server ``StartRequest``; server -> executor ``Ready`` (once, after the imports),
``Started`` or ``Refused`` (the reply to each request, in order) and ``Exited`` whenever it
reaps a child. EOF on stdin: the server exits and leaves its children running (a restarted
server adopts them, as it adopts Popen workers).

Forking a process that runs threads is unsafe (a lock held by another thread stays locked in
the child): before each fork the server checks it is single-threaded (``_quiesce``: numpy's
OpenBLAS pool is stopped first, as its own at-fork handler does) and refuses otherwise; the
executor then starts that job with ``Popen``.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError


class _Message(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class StartRequest(_Message):
    """Fork a worker for one job: what ``Popen`` got before (argv aside)."""

    kind: Literal["start"] = "start"
    spec_path: str
    log_path: str
    cwd: str
    env: dict[str, str]
    """The worker's whole environment (its job token, never the studio's)."""
    entry: str = ""
    """The job's entry, imported by the server before it forks (once per entry)."""


class Ready(_Message):
    kind: Literal["ready"] = "ready"
    pid: int


class Started(_Message):
    kind: Literal["started"] = "started"
    pid: int


class Refused(_Message):
    kind: Literal["refused"] = "refused"
    reason: str


class Exited(_Message):
    kind: Literal["exit"] = "exit"
    pid: int
    returncode: int
    """As ``Popen.returncode``: negative for a signal."""


Reply = Annotated[Ready | Started | Refused | Exited, Field(discriminator="kind")]
_REPLY: TypeAdapter[Ready | Started | Refused | Exited] = TypeAdapter(Reply)


# --------------------------------------------------------------------------- server process


def _write_line(fd: int, message: _Message) -> None:
    data = message.model_dump_json().encode() + b"\n"
    while data:
        data = data[os.write(fd, data) :]


def _single_threaded() -> str | None:
    """None when this process runs one thread, else why not (then it must not fork)."""
    if threading.active_count() != 1:
        return f"{threading.active_count()} Python threads"
    with contextlib.suppress(OSError):
        tasks = len(os.listdir("/proc/self/task"))
        if tasks != 1:
            return f"{tasks} native threads"
    return None


def _quiesce() -> str | None:
    """``_single_threaded()``, after letting libraries stop their idle thread pools.

    numpy's OpenBLAS starts a pool at import, and stops it in its ``pthread_atfork`` prepare
    handler (its pool is fork-safe; it restarts on the next BLAS call, which this process never
    makes): a probe fork whose child exits at once runs that handler, then the check
    again. The probe's child does nothing that could need a lock another thread held.
    """
    why = _single_threaded()
    if why is None:
        return None
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    return _single_threaded()


def _pythonpath(env: Mapping[str, str]) -> list[str]:
    return [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]


def _preload(entry: str) -> None:
    from app.worker_runtime import resolve_entry

    try:
        resolve_entry(entry)
    except Exception as exc:  # the child raises it again and reports it as the job's error
        print(f"[fork server] cannot import {entry}: {exc}", file=sys.stderr, flush=True)


def serve(jobs_dir: str, entries: list[str], run: Callable[[list[str]], int]) -> int:
    """The fork server's main loop; returns when its stdin closes (children keep running).

    ``run`` is ``app.worker.main``, which calls this (``python -m app.worker --fork-server``):
    each child calls it as a fresh ``python -m app.worker SPEC`` would. ``jobs_dir`` is here
    for the command line, which names the data directory's workers by it."""
    del jobs_dir
    # The protocol keeps its own copies of the pipes; fds 0/1 become /dev/null and stderr, so
    # a stray print (an import's warning) cannot corrupt the protocol.
    proto_in, proto_out = os.dup(0), os.dup(1)
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)
    os.dup2(2, 1)
    for entry in entries:
        _preload(entry)
    _quiesce()  # now, not on the first job (the first start waits for Ready)
    # sys.path as a fresh ``python -m app.worker`` in the job's cwd computes it: its cwd, then
    # PYTHONPATH, then the interpreter's own (this process's, less its cwd and PYTHONPATH)
    own = {sys.path[0], *_pythonpath(os.environ)} if sys.path else set()
    base_path = [p for p in sys.path if p not in own]
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # a Python handler: the wakeup fd gets it
    signal.set_wakeup_fd(wake_w)
    server_fds = (proto_in, proto_out, wake_r, wake_w)
    try:
        _write_line(proto_out, Ready(pid=os.getpid()))
        buffer = b""
        while True:
            # a SIGCHLD wakes the select; the timeout is a safety net for a lost wake-up
            readable, _, _ = select.select([proto_in, wake_r], [], [], 1.0)
            if wake_r in readable:
                with contextlib.suppress(BlockingIOError):
                    while os.read(wake_r, 4096):
                        pass
            _reap(proto_out)
            if proto_in not in readable:
                continue
            data = os.read(proto_in, 65536)
            if not data:
                return 0  # the executor closed or died: the children run on
            buffer += data
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                if line.strip():
                    _handle(line, proto_out, devnull, base_path, server_fds, run)
    except BrokenPipeError:
        return 0  # the executor is gone
    finally:
        signal.set_wakeup_fd(-1)


def _reap(proto_out: int) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        _write_line(proto_out, Exited(pid=pid, returncode=os.waitstatus_to_exitcode(status)))


def _handle(
    line: bytes,
    proto_out: int,
    devnull: int,
    base_path: list[str],
    server_fds: tuple[int, ...],
    run: Callable[[list[str]], int],
) -> None:
    try:
        request = StartRequest.model_validate_json(line)
    except ValidationError as exc:
        _write_line(proto_out, Refused(reason=f"not a start request: {exc}"))
        return
    if request.entry:
        _preload(request.entry)  # once per entry: later jobs of its kind fork at once
    why = _quiesce()  # checked after the import: an import may start a thread
    if why is not None:
        _write_line(proto_out, Refused(reason=f"the fork server runs {why}"))
        return
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(request, devnull, base_path, server_fds, run)  # never returns
    _write_line(proto_out, Started(pid=pid))


def _child(
    request: StartRequest,
    devnull: int,
    base_path: list[str],
    server_fds: tuple[int, ...],
    run: Callable[[list[str]], int],
) -> None:
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        for fd in server_fds:
            os.close(fd)
        os.setsid()  # leads its own process group: the supervisor signals it with killpg
        log = os.open(request.log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        os.dup2(devnull, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(devnull)
        os.chdir(request.cwd)
        os.environ.clear()
        os.environ.update(request.env)
        sys.path[:] = [request.cwd, *_pythonpath(request.env), *base_path]
        importlib.invalidate_caches()
        sys.argv = [sys.argv[0], request.spec_path]  # argv[0]: app/worker.py, as with -m
        if "numpy" in sys.modules:  # a fresh process seeds numpy's global RNG from the OS
            sys.modules["numpy"].random.seed()
        code = run([request.spec_path])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        with contextlib.suppress(Exception):
            traceback.print_exc()
        code = 1
    finally:
        # what the interpreter does on exit: join non-daemon threads, atexit, flush stdio
        with contextlib.suppress(BaseException):
            shutdown = getattr(threading, "_shutdown", None)
            if shutdown is not None:
                shutdown()
        with contextlib.suppress(BaseException):
            import atexit

            atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(BaseException):
                stream.flush()
        os._exit(code)


# --------------------------------------------------------------------------- executor side


class ForkServer:
    """The executor's handle on its fork server process: requests, replies, children's exits.

    ``start`` is called from the supervisor thread only; a reader thread takes the replies
    and the exits. Once the process is gone (``dead``), the exits of children it had not
    reaped yet are unknown: their refs go the adopted workers' way (alive or not).
    """

    READY_TIMEOUT = 120.0
    """How long the first start waits for the imports (a loaded 2-core machine: 15 s+)."""
    REPLY_TIMEOUT = 120.0
    """A reply may follow an entry's first import (torch for a sweep's group)."""

    def __init__(
        self,
        python: str,
        jobs_dir: str,
        entries: tuple[str, ...],
        env: Mapping[str, str],
        on_exit: Callable[[], None],
    ) -> None:
        Path(jobs_dir).mkdir(parents=True, exist_ok=True)
        self.jobs_dir = jobs_dir
        self._on_exit = on_exit
        self._replies: queue.Queue[Ready | Started | Refused | Exited | None] = queue.Queue()
        self._exits: dict[int, int] = {}
        self._lock = threading.Lock()  # guards _exits and dead
        self._request_lock = threading.Lock()  # one request in flight
        self.ready = threading.Event()
        self.dead = False
        self.proc = subprocess.Popen(
            [python, "-m", "app.worker", "--fork-server", jobs_dir, *entries],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            cwd=jobs_dir,
            env=dict(env),
            # its own session: a Ctrl-C in the server's terminal does not reach it (it exits
            # when the server's end of its stdin closes)
            start_new_session=True,
        )
        self._reader = threading.Thread(
            target=self._read, name=f"fork-server-{self.proc.pid}", daemon=True
        )
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        try:
            for line in self.proc.stdout:
                try:
                    message = _REPLY.validate_json(line)
                except ValidationError:
                    continue
                if isinstance(message, Ready):
                    self.ready.set()
                elif isinstance(message, Exited):
                    with self._lock:
                        self._exits[message.pid] = message.returncode
                    self._on_exit()
                else:
                    self._replies.put(message)
        finally:
            with self._lock:
                self.dead = True
            self._replies.put(None)
            self.ready.set()
            with contextlib.suppress(Exception):
                self.proc.wait(5)
            self._on_exit()  # refs of its children now settle by the adopted path

    def start(self, request: StartRequest) -> int | None:
        """The forked child's pid; None when the server refused, died or hung (the caller
        then starts the job with Popen)."""
        with self._request_lock:
            if not self.ready.wait(self.READY_TIMEOUT) or self.dead:
                self._abandon()
                return None
            assert self.proc.stdin is not None
            try:
                self.proc.stdin.write(request.model_dump_json().encode() + b"\n")
                self.proc.stdin.flush()
                reply = self._replies.get(timeout=self.REPLY_TIMEOUT)
            except (OSError, queue.Empty):
                self._abandon()
                return None
            if isinstance(reply, Started):
                return reply.pid
            if isinstance(reply, Refused):
                print(f"[fork server] refused: {reply.reason}", file=sys.stderr, flush=True)
            return None

    def _abandon(self) -> None:
        # A hung server: killed, so that no late fork starts the job a second time (its
        # children run on in their own sessions).
        with contextlib.suppress(ProcessLookupError):
            self.proc.kill()

    def exit_of(self, pid: int) -> tuple[bool, int | None]:
        """(True, code) once the server reaped ``pid``; (False, None) while it may still;
        (True, None) when it died first (the exit status is lost)."""
        with self._lock:
            if pid in self._exits:
                return True, self._exits.pop(pid)
            return (True, None) if self.dead else (False, None)

    def close(self) -> None:
        """Closes the server's stdin: it exits, its children run on."""
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5)


__all__ = ["Exited", "ForkServer", "Ready", "Refused", "StartRequest", "Started", "serve"]
