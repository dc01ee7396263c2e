"""The supervisor: dispatches queued jobs to the executor and writes every final status.

One thread, one loop (woken early by submissions and cancels):

1. each running worker: finished? -> final status from its report and its exit; cancel
   requested? -> graceful stop, then kill after ``cancel_grace``; silent longer than
   ``heartbeat_timeout``? -> kill, ``crashed``;
2. external runs silent longer than the timeout -> ``crashed``;
3. free slots (``max_workers``) -> start the oldest queued jobs.

At start-up, jobs a previous server left ``running`` are adopted when their worker is still
alive (local processes keep running across a server restart), else marked ``crashed``.
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.db import Database
from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.models import Job, JobKind, JobStatus
from app.queries import jobs as job_queries
from app.settings import Settings

log = logging.getLogger("app.supervisor")

TAIL_LINES = 40
TAIL_BYTES = 16_384


def job_dir(settings: Settings, job_id: int) -> Path:
    return settings.data_dir / "jobs" / str(job_id)


def log_path(settings: Settings, job_id: int) -> Path:
    return job_dir(settings, job_id) / "worker.log"


def out_dir(settings: Settings, job_id: int) -> Path:
    return job_dir(settings, job_id) / "out"


def read_tail(path: Path, lines: int = TAIL_LINES, max_bytes: int = TAIL_BYTES) -> str | None:
    """The last lines of a log file, read from its end (never the whole file)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - max_bytes))
            data = fh.read()
    except OSError:
        return None
    text = data.decode("utf-8", errors="replace")
    return "\n".join(text.splitlines()[-lines:]) or None


class Supervisor:
    def __init__(
        self,
        settings: Settings,
        db: Database,
        executor: Executor,
        publish_status: Callable[[Job], None],
    ) -> None:
        self.settings = settings
        self.db = db
        self.executor = executor
        self.publish_status = publish_status
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._terminated: dict[int, float] = {}
        self._killed: dict[int, str] = {}
        self._warm = False

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        self.reconcile_startup()
        self._thread = threading.Thread(target=self._loop, name="supervisor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=60)
        else:
            self._close_executor()

    def _close_executor(self) -> None:
        # Runs on the supervisor thread, the one that initialised the executor (Ray wants
        # ray.init and ray.shutdown on the same thread).
        try:
            if not self.executor.workers_outlive_server:
                # These workers die with the server (Ray tasks end with their driver).
                for job in job_queries.jobs_with_status(self.db, JobStatus.running, external=False):
                    self._final(job, JobStatus.crashed, "the server shut down while the job ran")
        finally:
            self.executor.close()

    def wake(self) -> None:
        self._wake.set()

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    self.tick()
                except Exception:  # keep supervising: one bad tick must not stop the service
                    log.exception("supervisor tick failed")
                self._wake.wait(self.settings.supervisor_interval)
                self._wake.clear()
        finally:
            self._close_executor()

    # ---------------------------------------------------------------- start-up

    def reconcile_startup(self) -> None:
        for job in job_queries.jobs_with_status(self.db, JobStatus.running, external=False):
            ref = job.worker_ref
            if ref and job.executor == self.executor.name and self.executor.adopt(ref, job.id):  # type: ignore[arg-type]
                job_queries.touch_heartbeat(self.db, job.id, time.time())  # type: ignore[arg-type]
                adopted = "worker adopted after a server restart"
                job_queries.add_event(self.db, job.id, "info", adopted)  # type: ignore[arg-type]
                log.info("job %s: adopted its running worker %s", job.id, ref)
                continue
            summary = self._summary_on_disk(job)
            if summary is not None and summary.get("status") == "succeeded":
                self._final(job, JobStatus.succeeded, None, summary=summary)
            else:
                self._final(job, JobStatus.crashed, "the server restarted and the worker was gone")

    def _summary_on_disk(self, job: Job) -> dict[str, Any] | None:
        if job.kind != JobKind.run.value:
            return None
        try:
            return json.loads((out_dir(self.settings, job.id) / "summary.json").read_text())  # type: ignore[arg-type]
        except (OSError, ValueError):
            return None

    # ---------------------------------------------------------------- one tick

    def tick(self) -> None:
        now = time.time()
        running = job_queries.jobs_with_status(self.db, JobStatus.running, external=False)
        busy = 0
        for job in running:
            if not self._watch(job, now):
                busy += 1
        for job in job_queries.jobs_with_status(self.db, JobStatus.running, external=True):
            if job.last_heartbeat and now - job.last_heartbeat > self.settings.heartbeat_timeout:
                self._final(job, JobStatus.crashed, f"no data or heartbeat for {self._timeout_s} s")
        free = self.settings.max_workers - busy
        if free > 0:
            for job in job_queries.next_queued(self.db, free):
                self._dispatch(job)

    @property
    def _timeout_s(self) -> str:
        return f"{self.settings.heartbeat_timeout:g}"

    def _watch(self, job: Job, now: float) -> bool:
        """Checks one running job; True once it has ended."""
        job_id: int = job.id  # type: ignore[assignment]
        ref = job.worker_ref
        if ref is None:
            if job.started_at and now - job.started_at > 30:  # claimed but never started
                self._final(job, JobStatus.crashed, "the worker never started")
                return True
            return False
        ended = self.executor.poll(ref)
        if ended is not None:
            self._ended(job, ended)
            return True
        if job.cancel_requested_at is not None:
            if job_id not in self._terminated:
                self._terminated[job_id] = now
                self.executor.terminate(ref)
            elif (
                now - job.cancel_requested_at > self.settings.cancel_grace
                and job_id not in self._killed
            ):
                self._killed[job_id] = "cancelled"
                job_queries.add_event(
                    self.db, job_id, "warning", "no graceful stop in time: killed"
                )
                self.executor.kill(ref)
        elif job_id not in self._killed:
            if job.last_heartbeat is not None:
                if now - job.last_heartbeat > self.settings.heartbeat_timeout:
                    self._killed[job_id] = (
                        f"no heartbeat for {self._timeout_s} s: the worker was killed"
                    )
                    self.executor.kill(ref)
            elif job.started_at and now - job.started_at > self.settings.start_timeout:
                # Never heard from (a Ray task may wait for resources: hence a separate limit).
                limit = self.settings.start_timeout
                self._killed[job_id] = f"the worker did not report within {limit:g} s of its start"
                self.executor.kill(ref)
        return False

    def _dispatch(self, job: Job) -> None:
        token = secrets.token_urlsafe(32)
        token_hash = job_queries.hash_token(token)
        claimed = job_queries.claim_job(self.db, job.id, token_hash, self.executor.name)  # type: ignore[arg-type]
        if claimed is None:
            return
        self.publish_status(claimed)
        job_id: int = claimed.id  # type: ignore[assignment]
        is_run = claimed.kind == JobKind.run.value
        spec = WorkerSpec(
            job_id=job_id,
            kind=claimed.kind,
            config=claimed.config,
            out_dir=str(out_dir(self.settings, job_id)),
            data_dir=str(self.settings.data_dir),
            log_path=str(log_path(self.settings, job_id)),
            server_url=self.settings.worker_url,
            token=token,
            entry=self.settings.pipeline if is_run else self.settings.analysis,
            heartbeat_interval=self.settings.heartbeat_interval,
            flush_interval=self.settings.flush_interval,
            ship_logs=self.executor.name != "local",
        )
        try:
            if not self._warm:
                self.executor.warm_up()
                self._warm = True
            Path(spec.log_path).parent.mkdir(parents=True, exist_ok=True)
            ref = self.executor.start(spec)
        except Exception as exc:
            log.exception("job %s: the executor could not start it", job_id)
            self._final(claimed, JobStatus.failed, f"could not start a worker: {exc}")
            return
        job_queries.set_worker_ref(self.db, job_id, ref)
        log.info("job %s: started %s", job_id, ref)

    # ---------------------------------------------------------------- endings

    def _ended(self, job: Job, ended: WorkerExit) -> None:
        fresh = job_queries.get_job(self.db, job.id) or job  # type: ignore[arg-type]
        job_id: int = fresh.id  # type: ignore[assignment]
        killed = self._killed.pop(job_id, None)
        self._terminated.pop(job_id, None)
        reported = fresh.result_status
        summary = None
        if reported is None and ended.returncode in (0, None):
            summary = self._summary_on_disk(fresh)  # finished, but the report was lost
            if summary is not None:
                reported = "stopped" if summary.get("status") == "stopped" else "succeeded"
        if reported == "succeeded":
            status, error = JobStatus.succeeded, None
        elif fresh.cancel_requested_at is not None:
            status, error = JobStatus.cancelled, None
        elif killed is not None:
            status, error = JobStatus.crashed, killed
        elif reported == "error":
            status, error = JobStatus.failed, None  # the worker's own message is on the job
        elif reported == "stopped":
            status, error = JobStatus.cancelled, "stopped by a signal (not by a cancel request)"
        elif ended.crashed or ended.returncode not in (0, None):
            status, error = JobStatus.crashed, ended.description
        else:
            status, error = JobStatus.failed, f"{ended.description} without reporting a result"
        self._final(fresh, status, error, summary=summary)

    def _final(
        self,
        job: Job,
        status: JobStatus,
        error: str | None,
        summary: dict[str, Any] | None = None,
    ) -> None:
        tail = None
        if status != JobStatus.succeeded:
            tail = read_tail(log_path(self.settings, job.id))  # type: ignore[arg-type]
        done = job_queries.finish_job(
            self.db,
            job.id,
            status,
            error=error,
            log_tail=tail,
            summary=summary,  # type: ignore[arg-type]
        )
        if done is not None:
            log.info("job %s: %s%s", job.id, status.value, f" ({error})" if error else "")
            self.publish_status(done)
