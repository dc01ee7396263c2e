"""Tables and API models (SQLModel families).

Runs and dataset analyses are both *jobs*: one ``job`` table with a ``kind`` column, so one
status machine, one executor, one event log and one ingest path serve both. The public models
(``RunPublic``, ``AnalysisPublic``) are the API's view of a job; ``RunConfig`` itself is the
request schema for a run (``RunCreate``).

Metric storage is three tables: ``metric_series`` (one row per (job, key), with its running
summary), ``metric_point`` (raw points, index on (series, step): the (run, key, step) index),
and ``metric_rollup`` (min/max/last aggregates over aligned blocks of 16^level points, so a
downsampled read of a long series touches O(max_points) rows; see ``app.rollup``).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Generic, Literal, Protocol, TypeVar

from pydantic import BaseModel, ConfigDict, computed_field
from pydantic import Field as PField
from sqlalchemy import JSON, Column, Index, Text, UniqueConstraint
from sqlmodel import Field, SQLModel

from app.wire import (  # noqa: F401  (the wire models, re-exported for the server)
    FiniteJSON,
    IngestBatch,
    IngestEvent,
    IngestPoint,
    IngestProgress,
    IngestResponse,
    JobStatus,
    NotBool,
    PlainText,
    WorkerError,
    exactly_one,
)
from ilpo.config import CollapseConfig, DatasetConfig, RunConfig
from ilpo.summary import NativeReport, RunSummary

RunCreate = RunConfig  # the CLI's config is the REST request schema


class JobKind(StrEnum):
    run = "run"
    analysis = "analysis"
    group = "group"
    """A sweep's group: one worker trains several member runs (``ilpo.running.group.run_group``)."""


TERMINAL = frozenset(
    {JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled, JobStatus.crashed}
)
ACTIVE = frozenset({JobStatus.queued, JobStatus.running})


# ----------------------------------------------------------------------------- tables


class Stored(Protocol):
    """A table row with a surrogate key: ``Job``, ``Sweep``, ``MetricSeries``, ..."""

    @property
    def id(self) -> int | None: ...


def row_id(row: Stored) -> int:
    """``row``'s primary key as an ``int``. The tables declare ``id: int | None`` because a
    new row has none until the database assigns it (on flush); every row read back or
    flushed has one, and an unsaved row raises here instead of passing ``None`` on as an id."""
    if row.id is None:
        raise ValueError(f"this {type(row).__name__} has no id yet: it was never flushed")
    return row.id


class Job(SQLModel, table=True):
    __tablename__ = "job"
    __table_args__ = (
        Index("ix_job_kind_status", "kind", "status"),
        Index("ix_job_kind_env_method", "kind", "env", "method"),
    )

    id: int | None = Field(default=None, primary_key=True)
    kind: str = Field(max_length=16)
    name: str | None = Field(default=None, max_length=200)
    tags: list[str] | None = Field(default=None, sa_column=Column(JSON, nullable=True))
    """Free labels set from the dashboard (PATCH /api/runs/{id})."""
    status: str = Field(max_length=16)
    env: str | None = Field(default=None, max_length=100)
    method: str | None = Field(default=None, max_length=32)
    external: bool = False
    config: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    created_at: float
    updated_at: float
    started_at: float | None = None
    finished_at: float | None = None
    phase: str | None = Field(default=None, max_length=32)
    phase_step: int | None = None
    phase_total: int | None = None
    summary: dict[str, Any] | None = Field(default=None, sa_column=Column(JSON, nullable=True))
    final_return: float | None = None
    result_status: str | None = Field(default=None, max_length=16)
    """What the worker reported (succeeded | stopped | error); the supervisor decides status."""
    error: str | None = Field(default=None, sa_column=Column(Text, nullable=True))
    log_tail: str | None = Field(default=None, sa_column=Column(Text, nullable=True))
    cancel_requested_at: float | None = None
    attempt: int = 0
    executor: str | None = Field(default=None, max_length=16)
    worker_ref: str | None = Field(default=None, max_length=200)
    token_hash: str | None = Field(default=None, max_length=64)
    last_heartbeat: float | None = None
    ingest_seq: int = -1
    """Sequence number of the last batch stored completely."""
    ingest_partial_seq: int | None = None
    """A batch stored in several transactions: its seq while only a part is committed..."""
    ingest_partial_values: int = 0
    """...and how many of its values are: a retry of that batch resumes after them."""
    metric_points: int = 0
    sweep_id: int | None = Field(default=None, index=True)
    """The sweep this run or group belongs to (runs of a sweep are its members)."""
    group_id: int | None = Field(default=None, index=True)
    """A member run's group job: the group's worker trains it, the group's end settles it."""
    missing_points: int | None = None
    """Points of the worker's journal (metrics.jsonl) the database lacks after backfill:
    0 once checked complete, > 0 for an incomplete run, None when never checked."""


class MetricSeries(SQLModel, table=True):
    __tablename__ = "metric_series"
    __table_args__ = (UniqueConstraint("job_id", "key", name="uq_metric_series_job_key"),)

    id: int | None = Field(default=None, primary_key=True)
    job_id: int = Field(foreign_key="job.id", ondelete="CASCADE")
    key: str = Field(max_length=200)
    n: int = 0
    first_step: int | None = None
    last_step: int | None = None
    last_value: float | None = None
    vmin: float | None = None
    vmax: float | None = None


class MetricPoint(SQLModel, table=True):
    # No foreign key on the hot path: the server is the only writer and deletes explicitly.
    __tablename__ = "metric_point"
    __table_args__ = (Index("ix_metric_point_series_step", "series_id", "step"),)

    id: int | None = Field(default=None, primary_key=True)
    series_id: int
    step: int
    value: float | None = None


class MetricRollup(SQLModel, table=True):
    __tablename__ = "metric_rollup"
    __table_args__ = (Index("ix_metric_rollup_series_level_step", "series_id", "level", "step_lo"),)

    series_id: int = Field(primary_key=True)
    level: int = Field(primary_key=True)
    block: int = Field(primary_key=True)
    n: int
    step_lo: int
    step_hi: int
    last: float | None = None
    vmin: float | None = None
    vmax: float | None = None


class JobEvent(SQLModel, table=True):
    __tablename__ = "job_event"
    __table_args__ = (Index("ix_job_event_job_id", "job_id", "id"),)

    id: int | None = Field(default=None, primary_key=True)
    job_id: int = Field(foreign_key="job.id", ondelete="CASCADE")
    time: float
    kind: str = Field(max_length=32)
    message: str = Field(sa_column=Column(Text, nullable=False))


class DatasetRecord(SQLModel, table=True):
    __tablename__ = "dataset"

    id: int | None = Field(default=None, primary_key=True)
    name: str = Field(max_length=200)
    path: str = Field(max_length=500, unique=True)
    """Relative to the data directory."""
    source: str = Field(max_length=16)
    """upload | cache"""
    env_id: str | None = Field(default=None, max_length=100)
    size: int | None = None
    n_episodes: int | None = None
    has_actions: bool = False
    bytes: int = 0
    sha256: str | None = Field(default=None, max_length=64)
    created_at: float
    meta: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))


# ----------------------------------------------------------------------------- API models

T = TypeVar("T")


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class Progress(BaseModel):
    phase: str | None = None
    step: int | None = None
    total: int | None = None
    fraction: float | None = None
    """step / total of the current phase, when its total is known."""


class LiveFlags(BaseModel):
    """The collapse signal of a run from its series summaries (no point is read)."""

    unique_latents: float | None = None
    """Last value of ``latent/unique_latents`` (unique latent actions per batch, Fig. 1b)."""
    collapsed: bool | None = None
    """The collapse detector flags the policy now: the last ``latent/collapsed`` (the unique
    latents) or ``latent/alarm`` (also a quorum of window signals, docs/diagnostics.md)."""
    alarm: bool | None = None
    """Last value of ``latent/alarm`` (null: not logged, e.g. older runs)."""


LIVE_KEYS = {
    "latent/unique_latents": "unique_latents",
    "latent/collapsed": "collapsed",
    "latent/alarm": "alarm",
}
"""Series key -> ``LiveFlags`` field."""


def live_flags(last_values: dict[str, float | None]) -> LiveFlags:
    """``LiveFlags`` from the last values of the ``LIVE_KEYS`` series (missing: null)."""
    unique = last_values.get("latent/unique_latents")
    collapsed = last_values.get("latent/collapsed")
    alarm = last_values.get("latent/alarm")
    flags = [v >= 0.5 for v in (collapsed, alarm) if v is not None]
    return LiveFlags(
        unique_latents=unique,
        collapsed=any(flags) if flags else None,
        alarm=None if alarm is None else alarm >= 0.5,
    )


class JobPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    kind: JobKind
    name: str | None
    tags: list[str] = PField(default_factory=list)
    status: JobStatus
    created_at: float
    updated_at: float
    started_at: float | None
    finished_at: float | None
    progress: Progress
    error: str | None
    log_tail: str | None
    cancel_requested: bool
    attempt: int
    executor: str | None
    worker_ref: str | None
    last_heartbeat: float | None
    metric_points: int
    external: bool
    missing_points: int | None = None
    """Points the worker journaled that the database lacks (checked when the job ends)."""
    incomplete: bool = False
    """True when ``missing_points`` > 0: the stored metrics are not the whole run."""

    @classmethod
    def _common(cls, job: Job) -> dict[str, Any]:
        fraction = None
        if job.phase_total and job.phase_step is not None:
            fraction = min(1.0, max(0.0, job.phase_step / job.phase_total))
        if job.status == JobStatus.succeeded:
            fraction = 1.0
        return dict(
            id=job.id,
            kind=job.kind,
            name=job.name,
            tags=job.tags or [],
            status=job.status,
            created_at=job.created_at,
            updated_at=job.updated_at,
            started_at=job.started_at,
            finished_at=job.finished_at,
            progress=Progress(
                phase=job.phase, step=job.phase_step, total=job.phase_total, fraction=fraction
            ),
            error=job.error,
            log_tail=job.log_tail,
            cancel_requested=job.cancel_requested_at is not None,
            attempt=job.attempt,
            executor=job.executor,
            worker_ref=job.worker_ref,
            last_heartbeat=job.last_heartbeat,
            metric_points=job.metric_points,
            external=job.external,
            missing_points=job.missing_points,
            incomplete=bool(job.missing_points),
        )


class RunPublic(JobPublic):
    env: str | None
    method: str | None
    config: dict[str, Any]
    """The validated RunConfig (every default filled in); free-form for external runs."""
    summary: RunSummary | None
    """What ``ilpo run`` returns (final return, normalized score, return curve, collapse
    verdict, timings): ``ilpo.summary.RunSummary``, shared with the pipeline."""
    final_return: float | None
    live: LiveFlags = PField(default_factory=LiveFlags)
    """The last ``latent/unique_latents`` and ``latent/collapsed`` values (null: not logged)."""
    sweep_id: int | None = None
    """The sweep this run is a member of, if any."""

    @classmethod
    def of(cls, job: Job, live: LiveFlags | None = None) -> RunPublic:
        return cls(
            **cls._common(job),
            env=job.env,
            method=job.method,
            config=job.config,
            summary=None if job.summary is None else RunSummary.model_validate(job.summary),
            final_return=job.final_return,
            live=live or LiveFlags(),
            sweep_id=job.sweep_id,
        )


MAX_LOG_EVERY = 1_000_000
"""Largest ``log_every`` of an external run's config (batches per collapse window)."""


def _external_config(schema: dict[str, Any]) -> None:
    """What the server reads of an external run's free-form config, as JSON Schema: the
    collapse detector's settings (``CollapseConfig``) and ``log_every`` (``external_collapse``
    in app.service checks them when the run is created)."""
    collapse = CollapseConfig.model_json_schema()
    collapse.pop("title", None)
    schema["properties"] = {
        "collapse": {"anyOf": [collapse, {"type": "null"}]},
        "log_every": {"anyOf": [{"type": "integer", "minimum": 1, "maximum": MAX_LOG_EVERY},
                                {"type": "null"}]},
    }  # fmt: skip


class ExternalRunCreate(BaseModel):
    """A run trained by the caller's own script, which logs through the ingest endpoint."""

    model_config = ConfigDict(extra="forbid")

    name: PlainText = PField(min_length=1, max_length=200)
    env: PlainText | None = PField(default=None, max_length=100)
    method: PlainText | None = PField(default=None, max_length=32)
    config: FiniteJSON = PField(default_factory=dict, json_schema_extra=_external_config)
    """Any JSON object; ``collapse`` and ``log_every`` set the server's collapse detector for
    the run's latent batches."""


class ExternalRunCreated(BaseModel):
    run: RunPublic
    ingest_url: str
    ingest_token: str
    """Shown once; send it as ``Authorization: Bearer <token>`` to the ingest endpoint."""


class AnalysisCreate(BaseModel):
    """A dataset analysis: an uploaded/cached dataset by id, or a recording to make first."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra=exactly_one("dataset_id", "recording")
    )
    """Exactly one of ``dataset_id`` and ``recording`` (``Studio.submit_analysis``)."""

    name: PlainText | None = PField(default=None, max_length=200)
    dataset_id: Annotated[int, PField(ge=1, le=2**63 - 1), NotBool] | None = None
    recording: DatasetConfig | None = None
    config: FiniteJSON = PField(default_factory=dict)
    """Options of the library's AnalysisConfig (validated by the worker when the library's
    model cannot be imported without torch)."""


class AnalysisPublic(JobPublic):
    config: dict[str, Any]
    summary: dict[str, Any] | None
    """Headline of the result (chosen k, clusterability verdict); the figures' data are at
    ``/api/analyses/{id}/result`` and ``/api/analyses/{id}/figures/{name}``."""

    @classmethod
    def of(cls, job: Job) -> AnalysisPublic:
        return cls(**cls._common(job), config=job.config, summary=job.summary)


class EventPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    time: float
    kind: str
    message: str


class LogsPublic(BaseModel):
    job_id: int
    text: str
    offset: int
    """Byte offset of ``text`` in the log file."""
    next_offset: int
    """Pass as ``offset`` to read what follows."""
    size: int
    events: list[EventPublic]


class SeriesInfo(BaseModel):
    key: str
    count: int
    first_step: int | None
    last_step: int | None
    last_value: float | None
    min: float | None
    max: float | None


class SeriesData(BaseModel):
    steps: list[int]
    values: list[float | None]
    """Raw values, or the last value of each bucket when downsampled."""
    min: list[float | None] | None = None
    """Per-bucket minimum (downsampled reads only)."""
    max: list[float | None] | None = None
    count: int
    """Points of the series in the requested range before downsampling."""
    downsampled: bool


class MetricsResponse(BaseModel):
    job_id: int
    max_points: int
    series: dict[str, SeriesData]


class DatasetPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    path: str
    """Relative to the data directory: pass it as a run's ``dataset``."""
    source: str
    env_id: str | None
    size: int | None
    n_episodes: int | None
    has_actions: bool
    bytes: int
    sha256: str | None
    created_at: float
    meta: dict[str, Any]

    @computed_field  # type: ignore[prop-decorator]  # mypy: no decorator over @property (pydantic says so)
    @property
    def origin(self) -> str:
        """Where the data came from: ``minari:<id>``, ``expert:<mode>`` or ``file``."""
        if self.meta.get("origin"):
            return str(self.meta["origin"])
        if self.meta.get("source") == "recorded":
            return f"expert:{self.meta.get('expert') or '?'}"
        return str(self.meta.get("source") or "file")


class EnvPublic(BaseModel):
    env_id: str
    n_actions: int
    obs_shape: list[int]
    pixels: bool
    expert: str | None
    expert_shipped: bool
    description: str


# ----------------------------------------------------------------------------- ingest
# The wire protocol lives in app.wire (shared with app.client and the workers).


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    executor: str
    max_workers: int
    running: int
    queued: int
    database: str
    uptime_s: float
    native: NativeReport | None = None
    """The build of ``ilpo.native``'s loops this machine's workers load (runs on one torch
    thread take it), or ``torch`` and why: nothing loaded or compiled to answer."""


# ----------------------------------------------------------------------------- sweeps


class Sweep(SQLModel, table=True):
    """A sweep: its ``SweepConfig``; its members are runs tagged with ``job.sweep_id``."""

    __tablename__ = "sweep"

    id: int | None = Field(default=None, primary_key=True)
    name: str | None = Field(default=None, max_length=200)
    env: str = Field(max_length=100)
    config: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    """The validated ``ilpo.sweeps.runner.SweepConfig``."""
    created_at: float
    updated_at: float
