"""The supervisor: dispatches queued jobs to the executor and writes every final status.

One thread, one loop (woken early by submissions and cancels):

1. each running worker: finished? -> final status from its report and its exit; cancel
   requested? -> graceful stop, then kill after ``cancel_grace``; silent longer than
   ``heartbeat_timeout``? -> kill, ``crashed``;
2. external runs silent longer than the timeout -> ``crashed``;
3. free slots -> start the oldest queued jobs: ``max_workers`` for runs and
   ``max_analysis_workers`` for analyses (their own lane: never behind a run).

At start-up, jobs a previous server left ``running`` are adopted when their worker is still
alive (local processes keep running across a server restart), else marked ``crashed``.

Liveness never depends on the database: the supervisor keeps one ``Watch`` per running job
in memory (its worker reference, when it was last heard from, why it was killed, how it
exited). Ingest requests and heartbeats update ``heard`` before they wait for any lock, so
a slow or locked database delays writes but never gets a healthy worker killed. A watch
changes its bookkeeping only after the database write it stands for succeeded: a failed
status write is retried on the next tick with the same facts.

When a run ends, the worker's journal (``out/metrics.jsonl``) is compared with the stored
series and what the database lacks is backfilled (``app.journal``); what it still lacks is
counted in ``missing_points`` (the run is ``incomplete``).
"""

from __future__ import annotations

import hmac
import logging
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.db import Database
from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.journal import backfill
from app.models import TERMINAL, Job, JobKind, JobStatus, row_id
from app.queries import jobs as job_queries
from app.queries import sweeps as sweep_queries
from app.queries.metric_writes import MetricWriter
from app.settings import Settings
from ilpo.summary import RunSummary, summary_on_disk

LANE_OF = {
    JobKind.run.value: "training",
    JobKind.group.value: "training",
    JobKind.analysis.value: "analysis",
}
"""Each job kind's lane of worker slots: analyses never wait behind training."""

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


@dataclass
class Watch:
    """What the supervisor knows of one running job, in memory."""

    token_hash: str | None
    ref: str | None = None
    ref_saved: bool = True
    heard: float | None = None
    """Last ingest request or heartbeat (wall clock), recorded without the database."""
    terminated_at: float | None = None
    killed: str | None = None
    """Why the supervisor killed the worker (the crash message), once it did."""
    exit: WorkerExit | None = None
    """How the worker ended, kept until its final status is written."""
    in_flight: int = 0
    """Requests of this worker being served now (it is waiting for the server)."""


class Supervisor:
    def __init__(
        self,
        settings: Settings,
        db: Database,
        executor: Executor,
        publish_status: Callable[[Job], None],
        writer: MetricWriter | None = None,
    ) -> None:
        self.settings = settings
        self.db = db
        self.executor = executor
        executor.on_exit = self.wake
        self.publish_status = publish_status
        self.writer = writer or MetricWriter(db, settings.max_series_per_job)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._watches: dict[int, Watch] = {}
        self._count_lock = threading.Lock()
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

    # ---------------------------------------------------------------- liveness

    def _verified(self, job_id: int, token: str | None) -> Watch | None:
        watch = self._watches.get(job_id)
        if watch is None or not token or not watch.token_hash:
            return None
        if not hmac.compare_digest(watch.token_hash, job_queries.hash_token(token)):
            return None
        return watch

    def heard(self, job_id: int, token: str | None) -> None:
        """A worker's request arrived (memory only: no lock, no database)."""
        watch = self._verified(job_id, token)
        if watch is not None:
            watch.heard = time.time()

    @contextmanager
    def serving(self, job_id: int, token: str | None) -> Iterator[None]:
        """While a worker's request is being served, the worker is waiting for us, not
        silent: a batch queued behind a slow or locked database never looks like a death."""
        watch = self._verified(job_id, token)
        if watch is None:
            yield
            return
        with self._count_lock:
            watch.heard = time.time()
            watch.in_flight += 1
        try:
            yield
        finally:
            with self._count_lock:
                watch.in_flight -= 1
                watch.heard = time.time()

    def last_heard(self, job_id: int) -> float | None:
        """When the job's worker was last known alive (now while a request of it is served)."""
        watch = self._watches.get(job_id)
        if watch is None:
            return None
        return time.time() if watch.in_flight > 0 else watch.heard

    def _watch_of(self, job: Job) -> Watch:
        watch = self._watches.get(row_id(job))
        if watch is None:
            watch = Watch(token_hash=job.token_hash, ref=job.worker_ref, heard=job.last_heartbeat)
            self._watches[row_id(job)] = watch
        return watch

    def _silent_for(self, job: Job, watch: Watch, now: float) -> float | None:
        """Seconds since the job was last heard from (memory or database); None: never."""
        if watch.in_flight > 0:
            return 0.0
        last = max(watch.heard or 0.0, job.last_heartbeat or 0.0)
        return now - last if last else None

    # ---------------------------------------------------------------- start-up

    def reconcile_startup(self) -> None:
        # a sweep's members are adopted or settled with their group
        running = job_queries.jobs_with_status(
            self.db, JobStatus.running, external=False, members=False
        )
        for job in running:
            ref = job.worker_ref
            if ref and job.executor == self.executor.name and self.executor.adopt(ref, row_id(job)):
                watch = self._watch_of(job)
                watch.heard = time.time()  # a restart is no silence of the worker's
                self._note(row_id(job), "info", "worker adopted after a server restart")
                log.info("job %s: adopted its running worker %s", job.id, ref)
                continue
            summary = self._summary_on_disk(job)
            if summary is not None and summary.status == "succeeded":
                self._final(job, JobStatus.succeeded, None, summary=summary)
            else:
                self._final(job, JobStatus.crashed, "the server restarted and the worker was gone")

    def _summary_on_disk(self, job: Job) -> RunSummary | None:
        if job.kind != JobKind.run.value:
            return None
        return summary_on_disk(out_dir(self.settings, row_id(job)))

    def _note(self, job_id: int, kind: str, message: str) -> None:
        """An event that only informs: a failed write must not stop the decision it reports."""
        try:
            job_queries.add_event(self.db, job_id, kind, message)
        except Exception:
            log.warning("job %s: could not record the event %r", job_id, message, exc_info=True)

    # ---------------------------------------------------------------- one tick

    def tick(self) -> None:
        now = time.time()
        # a sweep's members are left out: their group's worker runs them (300 members' rows,
        # configs parsed, were most of an idle server's CPU)
        running = job_queries.jobs_with_status(
            self.db, JobStatus.running, external=False, members=False
        )
        busy = {"training": 0, "analysis": 0}
        for job in running:
            try:
                ended = self._watch(job, now)
            except Exception:  # e.g. a failed status write: retried next tick, same facts
                log.exception("job %s: supervision failed this tick", job.id)
                ended = False
            if not ended:
                busy[LANE_OF[job.kind]] += 1
        external = job_queries.jobs_with_status(self.db, JobStatus.running, external=True)
        running_ids = {j.id for j in running} | {j.id for j in external}
        for job_id in [i for i in self._watches if i not in running_ids]:
            del self._watches[job_id]  # ended elsewhere (an external run's own final status)
        for job in external:
            watch = self._watch_of(job)
            silent = self._silent_for(job, watch, now)
            if silent is not None and silent > self.settings.heartbeat_timeout:
                self._final(job, JobStatus.crashed, f"no data or heartbeat for {self._timeout_s} s")
        # Analyses have their own lane: a short analysis never waits behind training runs.
        # Runs and sweep groups share the training slots.
        lanes = {
            "training": self.settings.max_workers,
            "analysis": self.settings.max_analysis_workers,
        }
        for lane, slots in lanes.items():
            free = slots - busy[lane]
            if free > 0:
                kinds = [kind for kind, of in LANE_OF.items() if of == lane]
                for job in job_queries.next_queued_of(self.db, kinds, free):
                    self._dispatch(job)

    @property
    def _timeout_s(self) -> str:
        return f"{self.settings.heartbeat_timeout:g}"

    def _watch(self, job: Job, now: float) -> bool:
        """Checks one running job; True once it has ended."""
        job_id = row_id(job)
        watch = self._watch_of(job)
        ref = watch.ref = watch.ref or job.worker_ref
        if ref is None:
            if job.started_at and now - job.started_at > 30:  # claimed but never started
                self._final(job, JobStatus.crashed, "the worker never started")
                return True
            return False
        if not watch.ref_saved:  # the write failed at dispatch: the worker runs regardless
            job_queries.set_worker_ref(self.db, job_id, ref)
            watch.ref_saved = True
        if watch.exit is None:
            watch.exit = self.executor.poll(ref)
        if watch.exit is not None:
            self._ended(job, watch)
            return True
        if job.cancel_requested_at is not None:
            if watch.terminated_at is None:
                self.executor.terminate(ref)
                watch.terminated_at = now
            elif now - job.cancel_requested_at > self.settings.cancel_grace and not watch.killed:
                self.executor.kill(ref)
                watch.killed = "cancelled"
                self._note(job_id, "warning", "no graceful stop in time: killed")
        elif not watch.killed:
            silent = self._silent_for(job, watch, now)
            if silent is not None:
                if silent > self.settings.heartbeat_timeout:
                    self.executor.kill(ref)
                    watch.killed = f"no heartbeat for {self._timeout_s} s: the worker was killed"
            elif job.started_at and now - job.started_at > self.settings.start_timeout:
                # Never heard from (a Ray task may wait for resources: hence a separate limit).
                limit = self.settings.start_timeout
                self.executor.kill(ref)
                watch.killed = f"the worker did not report within {limit:g} s of its start"
        return False

    def _dispatch(self, job: Job) -> None:
        token = secrets.token_urlsafe(32)
        token_hash = job_queries.hash_token(token)
        claimed = job_queries.claim_job(self.db, row_id(job), token_hash, self.executor.name)
        if claimed is None:
            return
        self.publish_status(claimed)
        job_id = row_id(claimed)
        watch = self._watches[job_id] = Watch(token_hash=token_hash)
        is_run = claimed.kind == JobKind.run.value
        config, entry = claimed.config, self.settings.pipeline if is_run else self.settings.analysis
        if claimed.kind == JobKind.group.value:
            config, entry = self._start_group(claimed, token), self.settings.group
            if not config["members"]:
                self._final(claimed, JobStatus.cancelled, None)
                return
        try:
            # kind + config as the job row stores them: the spec types them (app.executors.base)
            spec = WorkerSpec.model_validate(
                {
                    "job_id": job_id,
                    "kind": claimed.kind,
                    "config": config,
                    "out_dir": str(out_dir(self.settings, job_id)),
                    "data_dir": str(self.settings.data_dir),
                    "log_path": str(log_path(self.settings, job_id)),
                    "server_url": self.settings.worker_url,
                    "token": token,
                    "entry": entry,
                    "heartbeat_interval": self.settings.heartbeat_interval,
                    "flush_interval": self.settings.flush_interval,
                    "ship_logs": self.executor.name != "local",
                    "report_timeout": self.settings.report_timeout,
                    "nice": self.settings.worker_nice,
                }
            )
        except ValidationError as exc:  # the typed payload refuses what a worker could not run
            log.warning("job %s: its stored config is not a %s job: %s", job_id, claimed.kind, exc)
            self._final(claimed, JobStatus.failed, f"not a valid {claimed.kind} job: {exc}")
            return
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
        watch.ref, watch.ref_saved = ref, False
        log.info("job %s: started %s", job_id, ref)
        job_queries.set_worker_ref(self.db, job_id, ref)
        watch.ref_saved = True

    def _start_group(self, group: Job, token: str) -> dict[str, Any]:
        """A sweep's group: its queued members start now, reporting with the group's token."""
        members = sweep_queries.start_members(
            self.db, group, job_queries.hash_token(token), self.executor.name
        )
        for member in members:
            member["out_dir"] = str(out_dir(self.settings, member["job_id"]))
            fresh = job_queries.get_job(self.db, member["job_id"])
            if fresh is not None:
                self.publish_status(fresh)
        return {**group.config, "members": members}

    # ---------------------------------------------------------------- endings

    def _ended(self, job: Job, watch: Watch) -> None:
        ended = watch.exit
        assert ended is not None
        fresh = job_queries.get_job(self.db, row_id(job)) or job
        reported = fresh.result_status
        summary = None
        if reported is None and ended.returncode in (0, None):
            summary = self._summary_on_disk(fresh)  # finished, but the report was lost
            if summary is not None:
                reported = "stopped" if summary.status == "stopped" else "succeeded"
        if reported == "succeeded":
            status, error = JobStatus.succeeded, None
        elif fresh.cancel_requested_at is not None:
            status, error = JobStatus.cancelled, None
        elif watch.killed is not None:
            status, error = JobStatus.crashed, watch.killed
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
        summary: RunSummary | None = None,
    ) -> None:
        """Writes the final status; only then does the supervisor forget the job."""
        job_id = row_id(job)
        tail = None
        if status != JobStatus.succeeded:
            tail = read_tail(log_path(self.settings, job_id))
        missing = self._backfill(job) if job.kind == JobKind.run.value else None
        done = job_queries.finish_job(
            self.db,
            job_id,
            status,
            error=error,
            log_tail=tail,
            summary=None if summary is None else summary.model_dump(mode="json"),
            missing_points=missing,
        )
        self._watches.pop(job_id, None)
        if done is not None:
            log.info("job %s: %s%s", job_id, status.value, f" ({error})" if error else "")
            self.publish_status(done)
        if job.kind == JobKind.group.value:  # the group's end settles every member
            for member in self._settle_members(done or job, status, error):
                self.publish_status(member)

    def _settle_members(self, group: Job, status: JobStatus, error: str | None) -> list[Job]:
        """The group ended: every member not final yet gets its own final status, from its
        report (or its summary on disk), its cancel request, else the group's ending. Each is
        first backfilled from its own journal, as a single run is (``missing_points``)."""
        done = []
        cancelled_group = group.cancel_requested_at is not None
        for member in sweep_queries.members_of(self.db, row_id(group)):
            if member.status in TERMINAL:
                continue
            summary = None
            reported = member.result_status
            if reported is None:
                on_disk = self._summary_on_disk(member)
                if on_disk is not None:
                    summary = on_disk.model_dump(mode="json")
                    reported = on_disk.status
            member_error = None
            if reported == "succeeded":
                final = JobStatus.succeeded
            elif member.cancel_requested_at is not None or cancelled_group or reported == "stopped":
                final = JobStatus.cancelled
            elif reported == "error":
                final = JobStatus.failed
            elif status in (JobStatus.crashed, JobStatus.failed, JobStatus.cancelled):
                final, member_error = (
                    status,
                    f"its group (job {group.id}) {status.value}" + (f": {error}" if error else ""),
                )
            else:
                final = JobStatus.failed
                member_error = f"its group (job {group.id}) ended without a result for this run"
            missing = self._backfill(member)
            ended = job_queries.finish_job(
                self.db, row_id(member), final, error=member_error,
                summary=summary if final == JobStatus.succeeded else None,
                missing_points=missing,
            )  # fmt: skip
            if ended is not None:
                done.append(ended)
        return done

    def _backfill(self, job: Job) -> int | None:
        """Stores what the worker's journal has and the database lacks; the points still
        missing after that (None: no journal to compare with)."""
        job_id = row_id(job)
        result = backfill(self.db, self.writer, job_id, out_dir(self.settings, job_id))
        if result is None:
            return None
        if result.restored > 0:
            self._note(job_id, "info", f"backfilled {result.restored} points from the journal")
        if result.missing:
            self._note(
                job_id,
                "warning",
                f"incomplete: {result.missing} of {result.journaled} journaled points are not "
                "in the database",
            )
        return result.missing
