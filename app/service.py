"""The studio's service layer: what the routes call. Owns the database, broker, writer and
supervisor; keeps HTTP out of the logic and SQL out of the routes."""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import secrets
import shutil
import time
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from sqlalchemy.exc import IntegrityError

from app import sse
from app.alerts import CollapseAlert, WebhookSender
from app.broker import ALL, Broker, Throttle
from app.compression import Encoded, round_series
from app.db import Database
from app.errors import dumps
from app.executors import Executor, make_executor
from app.models import (
    MAX_LOG_EVERY,
    TERMINAL,
    AnalysisCreate,
    AnalysisPublic,
    DatasetRecord,
    ExternalRunCreate,
    IngestBatch,
    IngestEvent,
    IngestPoint,
    IngestResponse,
    Job,
    JobKind,
    JobPublic,
    JobStatus,
    MetricsResponse,
    RunPublic,
    row_id,
)
from app.queries import datasets as dataset_queries
from app.queries import jobs as job_queries
from app.queries import metric_reads, metric_writes
from app.security import OutsideDataDir, confine
from app.settings import Settings
from app.supervisor import Supervisor, job_dir
from app.wire import json_problem
from ilpo.config import CollapseConfig, RunConfig

if TYPE_CHECKING:
    from ilpo.diagnostics.monitor import LatentMonitor

log = logging.getLogger("app.service")

ALL_PROGRESS_INTERVAL = 0.5
"""Seconds between two ``progress`` messages of one job on the all-jobs stream (~2/s)."""
ALL_EVENT_KINDS = frozenset({"collapse", "recovered", "info", "warning", "phase"})
"""Event kinds the all-jobs stream forwards (every kind goes to the job's own stream)."""


class Conflict(Exception):
    """The request does not fit the job's state (409)."""


class Invalid(ValueError):
    """A request field that pydantic could not judge (422), e.g. a dataset path."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


View = TypeVar("View", bound=JobPublic)
"""A kind's API view: ``RunPublic`` or ``AnalysisPublic``."""


def public(job: Job) -> JobPublic:
    """The API view of a job without its live flags (see ``Studio.view``)."""
    return RunPublic.of(job) if job.kind == JobKind.run.value else AnalysisPublic.of(job)


LIST_CONFIG_BYTES = 16 * 1024
"""Largest config a listing shows in full (a managed run's is about 2 KiB)."""


def shown_config(job: Job, brief: bool) -> dict[str, Any]:
    """What a view shows of a job's config: a stored one no reader could serialise (too
    deep, not UTF-8: rows written before those were refused) is replaced by why, so one
    bad row never fails the listings; ``brief``: an oversized one is replaced by its size."""
    config = job.config if isinstance(job.config, dict) else {}
    problem = json_problem(config)
    if problem is not None:
        return {"unreadable": f"this config cannot be shown: {problem}"}
    if brief:
        size = len(dumps(config))
        if size > LIST_CONFIG_BYTES:
            return {"omitted": f"a config of {size} bytes: GET /api/runs/{job.id} shows it"}
    return config


def digest(result: dict[str, Any], limit: int = 2000) -> dict[str, Any]:
    """The small fields of a large result (scalars and short values), for the jobs table."""
    out: dict[str, Any] = {}
    for key, value in result.items():
        if (
            isinstance(value, str | int | float | bool)
            or value is None
            or len(json.dumps(value, default=str)) <= limit
        ):
            out[key] = value
    return out


class Studio:
    def __init__(self, settings: Settings, executor: Executor | None = None) -> None:
        self.settings = settings
        self.db = Database(settings.resolved_database_url, settings.db_busy_timeout)
        self.broker = Broker()
        self.all_progress = Throttle(self.broker, ALL, ALL_PROGRESS_INTERVAL)
        self.writer = metric_writes.MetricWriter(self.db, settings.max_series_per_job)
        self.reads = metric_reads.ReadCache(settings.read_cache_mb * 1024 * 1024)
        self.writer.on_change = self.reads.touch  # ingest and backfill: cached reads stale
        self.executor = executor or make_executor(settings)
        self.supervisor = Supervisor(
            settings, self.db, self.executor, self.publish_status, self.writer
        )
        self.started_at = time.time()
        self.alerts: WebhookSender | None = None
        if settings.collapse_webhook:
            self.alerts = WebhookSender(
                settings.collapse_webhook,
                retries=settings.webhook_retries,
                backoff=settings.webhook_backoff,
            )
        self.monitors: dict[int, tuple[LatentMonitor, int]] = {}
        """External runs' latent monitors (``IngestBatch.latents``) and their last seq."""

    # ---------------------------------------------------------------- lifecycle

    def startup(self) -> None:
        self.settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.db.migrate()
        self.supervisor.start()

    def shutdown(self) -> None:
        if self.alerts is not None:
            self.alerts.close()
        self.supervisor.stop()
        self.all_progress.close()
        self.broker.close()
        self.db.close()

    # ---------------------------------------------------------------- status fan-out

    def publish_status(self, job: Job) -> None:
        if job.status in TERMINAL:  # no throttled progress may follow the final status
            self.all_progress.forget(row_id(job))
        message = sse.SseStatus(data=self.view(job)).published()
        self.broker.publish(row_id(job), message)

    # ---------------------------------------------------------------- API views

    def view(self, job: Job) -> JobPublic:
        """The API view of a job; a run's with its live flags (one small query)."""
        return self.views([job])[0]

    def view_as(self, kind: type[View], job: Job) -> View:
        """``view`` of a job the route knows the kind of (``RunPublic`` for a run's)."""
        return self.views_as(kind, [job])[0]

    def views_as(self, kind: type[View], jobs: list[Job], brief: bool = False) -> list[View]:
        """``views`` of jobs of one kind; a job of another kind is a bug of the caller's."""
        out: list[View] = []
        for view in self.views(jobs, brief):
            if not isinstance(view, kind):
                raise TypeError(f"job {view.id} is a {view.kind}, not a {kind.__name__}")
            out.append(view)
        return out

    def views(self, jobs: list[Job], brief: bool = False) -> list[JobPublic]:
        """API views of many jobs; the runs' live flags in one query for all of them. Paths
        inside the data directory are shown relative to it (``uploads/x.npz``). ``brief``
        (the listings): a config over ``LIST_CONFIG_BYTES`` is named, not served, so a page
        of runs stays small whatever one external run stored."""
        for j in jobs:  # heartbeats are held in memory: show the newest one
            heard = self.supervisor.last_heard(row_id(j))
            if heard is not None and (j.last_heartbeat or 0) < heard:
                j.last_heartbeat = heard
        run_ids = [row_id(j) for j in jobs if j.kind == JobKind.run.value]
        live = metric_reads.live_of(self.db, run_ids) if run_ids else {}
        out: list[JobPublic] = []
        for j in jobs:
            view = (
                RunPublic.of(j, live.get(row_id(j))) if j.kind == JobKind.run.value else public(j)
            )
            update = {
                field: self.relative(getattr(view, field))
                for field in ("summary", "error", "log_tail")
            }
            update["config"] = self.relative(shown_config(j, brief))
            out.append(view.model_copy(update=update))
        return out

    def relative(self, obj: Any) -> Any:
        """``obj`` with the data directory's absolute path cut from every string in it: the
        API never shows where the data directory is (paths are relative to it)."""
        if isinstance(obj, str):
            for prefix in self._data_prefixes:
                if prefix in obj:
                    obj = obj.replace(prefix, "")
            return obj
        if isinstance(obj, dict):
            return {k: self.relative(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [self.relative(v) for v in obj]
        return obj

    @functools.cached_property
    def _data_prefixes(self) -> tuple[str, ...]:
        given = os.path.abspath(self.settings.data_dir)
        resolved = str(self.settings.data_dir.resolve())
        return tuple(dict.fromkeys((resolved + os.sep, given + os.sep)))

    # ---------------------------------------------------------------- runs

    def resolve_dataset(self, user_path: str) -> Path:
        try:
            path = confine(self.settings.data_dir, user_path)
        except OutsideDataDir as exc:
            raise Invalid("dataset", str(exc)) from None
        if not path.is_file():
            raise Invalid("dataset", f"{user_path} is not a file in the data directory")
        return path

    def submit_run(self, config: RunConfig, name: str | None = None) -> Job:
        if config.dataset is not None:
            path = self.resolve_dataset(config.dataset)
            self._check_dataset_fits(path, config.env)
            config = config.model_copy(update={"dataset": str(path)})
        job = job_queries.create_job(
            self.db,
            JobKind.run,
            config.model_dump(mode="json"),
            name=name,
            env=config.env,
            method=config.method,
        )
        self.publish_status(job)
        self.supervisor.wake()
        return job

    def _check_dataset_fits(self, path: Path, env_id: str) -> None:
        from app.library import UploadRejected, validate_dataset_file

        rel = str(path.relative_to(self.settings.data_dir.resolve()))
        record = dataset_queries.dataset_by_path(self.db, rel)
        if record is not None and record.meta.get("obs_shape") is not None:
            from ilpo.environments.registry import env_info

            if tuple(record.meta["obs_shape"]) != env_info(env_id).obs_shape:
                raise Invalid(
                    "dataset",
                    f"observations of shape {tuple(record.meta['obs_shape'])} do not fit {env_id}",
                )
            return
        try:
            validate_dataset_file(path, env_id, self.settings.upload_limit * 16)
        except UploadRejected as exc:
            raise Invalid("dataset", str(exc)) from None

    def create_external_run(self, body: ExternalRunCreate) -> tuple[Job, str]:
        # What the server itself reads of the free-form config is checked now, not when the
        # first latents batch arrives (then every later batch would fail on it).
        external_collapse(body.config)
        token = secrets.token_urlsafe(32)
        job = job_queries.create_job(
            self.db,
            JobKind.run,
            body.config,
            name=body.name,
            env=body.env,
            method=body.method,
            external=True,
            token_hash=job_queries.hash_token(token),
        )
        self.publish_status(job)
        return job, token

    # ---------------------------------------------------------------- analyses

    def submit_analysis(self, body: AnalysisCreate) -> Job:
        if (body.dataset_id is None) == (body.recording is None):
            raise Invalid("dataset_id", "give exactly one of dataset_id and recording")
        config: dict[str, Any] = {"options": body.config}
        env = None
        if body.dataset_id is not None:
            record = dataset_queries.get_dataset(self.db, body.dataset_id)
            if record is None:
                raise Invalid("dataset_id", f"dataset {body.dataset_id} not found")
            path = self.resolve_dataset(record.path)
            config.update(dataset_id=record.id, dataset_path=str(path))
            env = record.env_id
        else:
            assert body.recording is not None
            config["recording"] = body.recording.model_dump(mode="json")
            env = body.recording.env
        self._validate_analysis_options(body.config)
        job = job_queries.create_job(self.db, JobKind.analysis, config, name=body.name, env=env)
        self.publish_status(job)
        self.supervisor.wake()
        return job

    def _validate_analysis_options(self, options: dict[str, Any]) -> None:
        """Validates with the library's AnalysisConfig when it imports without torch."""
        from app.library import analysis_config_model

        model = analysis_config_model(self.settings.analysis)
        if model is None:
            return
        from pydantic import ValidationError

        try:
            model.model_validate(options)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"])
            raise Invalid(f"config.{loc}" if loc else "config", first["msg"]) from None

    def analysis_result_path(self, job: Job) -> Path:
        return job_dir(self.settings, row_id(job)) / "result.json"

    # ---------------------------------------------------------------- job actions

    def cancel(self, job: Job) -> Job:
        if job.status in TERMINAL:
            raise Conflict(f"job {job.id} is already {job.status}")
        if job.external:
            done = job_queries.finish_job(self.db, row_id(job), JobStatus.cancelled)
            assert done is not None
            self.publish_status(done)
            return done
        updated = job_queries.request_cancel(self.db, row_id(job))
        assert updated is not None
        if updated.status == JobStatus.cancelled.value:
            self.publish_status(updated)
        self.supervisor.wake()
        return updated

    def delete(self, job: Job) -> None:
        if job.status not in TERMINAL:
            raise Conflict(f"job {job.id} is {job.status}: cancel it first")
        job_queries.delete_job(self.db, row_id(job))
        self.writer.forget(row_id(job))
        self.reads.forget_job(row_id(job))
        self.all_progress.forget(row_id(job))
        shutil.rmtree(job_dir(self.settings, row_id(job)), ignore_errors=True)

    # ---------------------------------------------------------------- metric reads

    def cached_metrics(self, query: metric_reads.MetricsQuery) -> Encoded | None:
        """The reply of ``read_metrics`` checked moments ago: no thread, no query (hot path)."""
        return self.reads.fresh(query)

    def read_metrics(self, query: metric_reads.MetricsQuery) -> Encoded:
        """The encoded ``MetricsResponse`` of a downsampled read (gzipped, with its ETag): one
        small query for the series' versions, then the cached reply when none of them
        changed. ``query.digits`` rounds the values for display."""
        checked_at = time.monotonic()  # before the versions: a later write makes it stale
        selected = metric_reads.select_series(self.db, query.job_id, query.keys)
        version = tuple(map(metric_reads.series_version, selected))

        def read() -> bytes:
            series = {
                s.key: metric_reads.read_series(
                    self.db,
                    row_id(s),
                    after=query.after,
                    before=query.before,
                    max_points=query.max_points,
                )
                for s in selected
            }
            if query.digits is not None:
                series = {k: round_series(data, query.digits) for k, data in series.items()}
            reply = MetricsResponse(job_id=query.job_id, max_points=query.max_points, series=series)
            return reply.model_dump_json().encode()

        return self.reads.get(query, version, checked_at, read)

    # ---------------------------------------------------------------- ingest

    def heard(self, job_id: int, token: str | None) -> None:
        """A worker's request arrived: alive, whatever the database is doing (memory only)."""
        self.supervisor.heard(job_id, token)

    def serving(self, job_id: int, token: str | None) -> AbstractContextManager[None]:
        """Around a worker's request: it counts as alive until the reply (memory only)."""
        return self.supervisor.serving(job_id, token)

    def ingest(self, job: Job, batch: IngestBatch) -> IngestResponse:
        """Stores a batch of ``job``, whose token the route has checked (``authorised_job``).
        Files (the analysis result, shipped log lines) are written only after the batch is
        committed, so a refused batch leaves nothing behind."""
        job_id = row_id(job)
        if batch.result is not None or batch.error is not None or batch.events:
            batch = batch.model_copy(
                update={
                    "result": self.relative(batch.result),
                    "error": batch.error
                    and batch.error.model_copy(update=self.relative(batch.error.model_dump())),
                    "events": [
                        e.model_copy(update={"message": self.relative(e.message)})
                        for e in batch.events
                    ],
                }
            )
        if batch.latents:
            batch = self._monitor_latents(job, batch)
        entry = self.monitors.get(job_id)
        if entry is not None and batch.result is not None and "collapse" not in batch.result:
            # an external model's summary gets the verdict the server computed for it
            verdict = entry[0].detector.verdict().model_dump(mode="json")
            batch = batch.model_copy(update={"result": {**batch.result, "collapse": verdict}})
        full_result = None
        if batch.result is not None and job.kind == JobKind.analysis.value:
            # The full analysis (figure data) is a file; the job row keeps its headline.
            full_result = batch.result
            batch = batch.model_copy(update={"result": digest(batch.result)})
        if _is_heartbeat(batch):  # nothing to store: answered from a read, no write lock
            outcome = self.writer.peek(job_id, batch.seq)
        else:
            outcome = self.writer.ingest(job_id, batch)
        if not outcome.duplicate:
            if full_result is not None:
                path = self.analysis_result_path(job)
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp")
                tmp.write_text(dumps(full_result))
                tmp.replace(path)
            if batch.logs:
                self._append_logs(job_id, batch.logs)
        job = outcome.job
        if outcome.series:
            metrics = sse.MetricsData(job_id=job_id, series=outcome.series)
            self.broker.publish(job_id, sse.SseMetrics(data=metrics).published())
        for ev in outcome.events:
            message = sse.SseEvent(data=sse.EventData(job_id=job_id, **ev)).published()
            self.broker.publish(job_id, message)
            if ev["kind"] in ALL_EVENT_KINDS:
                self.broker.publish(ALL, message)
            if ev["kind"] == "collapse" and self.alerts is not None:
                self.alerts.notify(self._collapse_alert(job, ev))
        if outcome.progress_changed:
            fraction = None
            if job.phase_total and job.phase_step is not None:
                fraction = min(1.0, job.phase_step / job.phase_total)
            data = sse.ProgressData(
                job_id=job_id,
                phase=job.phase,
                step=job.phase_step,
                total=job.phase_total,
                fraction=fraction,
            )
            self.broker.publish(job_id, sse.SseProgress(data=data).published())
            # The all-jobs stream: ~2 per second per job (phase changes at once), with the
            # live flags the writer holds in memory (the runs table's collapse column).
            if outcome.live is not None:
                data = sse.LiveProgressData(**data.model_dump(), live=outcome.live)
            self.all_progress.offer(
                job_id, sse.SseProgress(data=data).published(), force=outcome.phase_changed
            )
        if batch.final is not None and job.external:
            done = job_queries.finish_job(self.db, job_id, JobStatus(batch.final))
            if done is not None:
                self.publish_status(done)
                job = done
        stop = job.cancel_requested_at is not None or job.status in TERMINAL
        return IngestResponse(
            accepted=outcome.accepted,
            duplicate=outcome.duplicate,
            stop=stop,
            status=JobStatus(job.status),
        )

    def _collapse_alert(self, job: Job, ev: dict[str, Any]) -> CollapseAlert:
        base = (self.settings.public_url or "").rstrip("/")
        return CollapseAlert(
            run_id=row_id(job),
            name=job.name,
            env=job.env,
            method=job.method,
            message=str(ev.get("message", "")),
            time=float(ev.get("time") or time.time()),
            url=f"{base}/#/runs/{job.id}" if base else None,
        )

    def _monitor_latents(self, job: Job, batch: IngestBatch) -> IngestBatch:
        """The collapse signals of an external model's latent batches, computed here with
        ``ilpo.diagnostics`` and stored as the batch's own points and events. torch loads
        here, with the first latent batch: a server that never gets one stays without it."""
        from ilpo.diagnostics.monitor import LatentMonitor

        job_id = row_id(job)
        seq = batch.seq if batch.seq is not None else -1
        entry = self.monitors.get(job_id)
        if entry is not None and batch.seq is not None and seq <= entry[1]:
            return batch.model_copy(update={"latents": []})  # a retried batch: counted once
        points, events = list(batch.points), list(batch.events)
        monitor = entry[0] if entry is not None else None
        for item in batch.latents:
            if monitor is None or monitor.n_latents != item.n_latents:
                config, log_every = external_collapse(job.config or {})
                monitor = LatentMonitor(item.n_latents, config, log_every)
            try:
                window, happened = monitor.add(
                    item.step, choices=item.choices, counts=item.counts, winners=item.winners,
                    probs=item.probs,
                )  # fmt: skip
            except ValueError as exc:
                raise Invalid("latents", str(exc)) from exc
            if window is not None:
                points.append(IngestPoint(step=item.step, metrics=dict(window)))
            events.extend(IngestEvent(kind=k, message=m, time=time.time()) for k, m in happened)
        assert monitor is not None
        self.monitors[job_id] = (monitor, seq)
        return batch.model_copy(update={"points": points, "events": events, "latents": []})

    def _append_logs(self, job_id: int, lines: list[str]) -> None:
        path = job_dir(self.settings, job_id) / "worker.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as fh:
            fh.write("".join(line + "\n" for line in lines))

    # ---------------------------------------------------------------- datasets

    def register_upload(
        self, path: Path, name: str, sha256: str, size: int, meta: Any
    ) -> tuple[DatasetRecord, bool]:
        """Records an upload that will be moved to ``path`` (inside the data directory) once
        this returns. Returns (record, created); a concurrent upload of the same bytes wins."""
        rel = str(path.resolve().relative_to(self.settings.data_dir.resolve()))
        record = DatasetRecord(
            name=name,
            path=rel,
            source="upload",
            env_id=meta.env_id,
            size=meta.size,
            n_episodes=meta.n_episodes,
            has_actions=meta.has_actions,
            bytes=size,
            sha256=sha256,
            created_at=time.time(),
            meta=_meta_dict(meta),
        )
        try:
            return dataset_queries.add_dataset(self.db, record), True
        except IntegrityError:
            existing = dataset_queries.dataset_by_sha256(self.db, sha256)
            if existing is None:
                raise
            return existing, False

    def sync_cached_datasets(self) -> None:
        """Registers datasets the workers recorded into the cache since the last listing."""
        from app.library import cached_datasets

        root = self.settings.data_dir.resolve()
        known = {r.path for r in dataset_queries.list_datasets(self.db)}
        for meta in cached_datasets(self.settings.data_dir):
            path = Path(meta.pop("path")).resolve()
            try:
                rel = str(path.relative_to(root))
            except ValueError:
                continue
            if rel in known or "error" in meta:
                continue
            size = int(meta.pop("bytes", 0))
            record = DatasetRecord(
                name=path.name,
                path=rel,
                source="cache",
                env_id=meta.get("env_id"),
                size=meta.get("size"),
                n_episodes=meta.get("n_episodes"),
                has_actions=bool(meta.get("has_actions")),
                bytes=size,
                created_at=float(meta.get("created") or time.time()),
                meta={k: v for k, v in meta.items() if _jsonable(v)},
            )
            try:
                dataset_queries.add_dataset(self.db, record)
            except Exception:  # a concurrent listing registered it first
                log.debug("dataset %s already registered", rel)


def external_collapse(config: dict[str, Any]) -> tuple[CollapseConfig, int]:
    """The collapse detector's settings of an external run's config (``collapse`` and
    ``log_every``), or ``Invalid`` naming the field."""
    try:
        given = config.get("collapse")
        collapse = CollapseConfig.model_validate({} if given is None else given)
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        raise Invalid("config.collapse", str(exc)) from None
    log_every = config.get("log_every")
    if log_every is None:
        return collapse, 10
    if isinstance(log_every, bool) or not isinstance(log_every, int):
        raise Invalid("config.log_every", "log_every must be an integer (batches per window)")
    if not 1 <= log_every <= MAX_LOG_EVERY:
        raise Invalid("config.log_every", f"log_every must be between 1 and {MAX_LOG_EVERY}")
    return collapse, log_every


def _is_heartbeat(batch: IngestBatch) -> bool:
    return not (
        batch.points
        or batch.latents
        or batch.events
        or batch.progress is not None
        or batch.result is not None
        or batch.error is not None
        or batch.final is not None
    )


def _jsonable(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return False
    return True


def _meta_dict(meta: Any) -> dict[str, Any]:
    from dataclasses import asdict

    data = asdict(meta)
    data["obs_shape"] = list(meta.obs_shape)
    return {k: v for k, v in data.items() if _jsonable(v)}
