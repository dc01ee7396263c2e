"""The ingest wire protocol: the one set of models every writer and reader of a batch uses.

The server's ingest route parses a request with ``IngestBatch``; ``app.client.StudioSink``
builds its batches from the same models (so a bad value fails at the caller's ``write``, not
as a 422 later), and the worker reports its end with ``WorkerError`` / ``result``.

Rules (docs/api.md, *Ingest*):

- numbers are finite: NaN and +-Infinity are refused (422); send null for a missing value
  (``StudioSink`` does that for you);
- integers (steps, seq, progress) fit a signed 64-bit integer (the database's);
- a batch holds at most ``MAX_POINTS`` points, ``MAX_VALUES`` values and ``MAX_KEYS``
  distinct metric keys; keys are 1-200 characters.

Only pydantic is imported: no server module, so scripts and workers can use it.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    model_validator,
)

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
MAX_POINTS = 100_000
"""Points (step entries) per batch."""
MAX_VALUES = 200_000
"""Metric values per batch, over all its points."""
MAX_KEYS = 2_000
"""Distinct metric keys per batch (and per point)."""
MAX_EVENTS = 1_000
MAX_LOG_LINES = 10_000
MAX_KEY_LENGTH = 200

Int64 = Annotated[int, Field(ge=INT64_MIN, le=INT64_MAX)]
"""An integer the database can store (SQLite and Postgres BIGINT)."""
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A float that JSON can carry: NaN and +-Infinity are refused."""
MetricKey = Annotated[str, StringConstraints(min_length=1, max_length=MAX_KEY_LENGTH)]


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"
    crashed = "crashed"


def non_finite_path(value: Any, path: tuple[Any, ...] = ()) -> tuple[Any, ...] | None:
    """Where (keys/indexes) a free-form JSON value holds NaN or +-Infinity; None if nowhere."""
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if isinstance(value, dict):
        for k, v in value.items():
            found = non_finite_path(v, (*path, k))
            if found is not None:
                return found
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            found = non_finite_path(v, (*path, i))
            if found is not None:
                return found
    return None


def _finite_json(value: Any) -> Any:
    where = non_finite_path(value)
    if where is not None:
        at = ".".join(str(p) for p in where) or "the value"
        raise ValueError(f"non-finite number (NaN or Infinity) at {at}: send null instead")
    return value


FiniteJSON = Annotated[dict[str, Any], AfterValidator(_finite_json)]
"""A free-form JSON object without NaN or +-Infinity anywhere inside."""


class IngestPoint(BaseModel):
    step: Int64
    metrics: dict[MetricKey, FiniteFloat | None] = Field(max_length=MAX_KEYS)
    """Values: finite numbers or null (a missing or non-finite value)."""


class IngestEvent(BaseModel):
    kind: str = Field(max_length=32)
    message: str = Field(max_length=10_000)
    time: FiniteFloat | None = None
    """Seconds since the epoch; null: the server's time of arrival."""


class IngestLatents(BaseModel):
    """One training batch of any latent-action model: the codes it chose (or their counts).
    The server computes the collapse signals from them (``ilpo.diagnostics.monitor``)."""

    step: Int64
    n_latents: int = Field(ge=2, le=4096)
    """|Z|: the codebook size or the number of latent actions."""
    choices: list[int] | None = Field(default=None, max_length=65_536)
    """The latent (code) chosen for each sample of the batch."""
    counts: list[int] | None = Field(default=None, max_length=4096)
    """Instead of ``choices``: how many samples chose each latent."""
    winners: list[int] | None = Field(default=None, max_length=65_536)
    """Optional second assignment per sample (ILPO: the min-winner of Eq. 5)."""
    probs: list[list[FiniteFloat]] | None = Field(default=None, max_length=4096)
    """Optional per-sample distributions over the latents (the mutual-information proxy)."""

    @model_validator(mode="after")
    def _one_of(self) -> IngestLatents:
        if (self.choices is None) == (self.counts is None):
            raise ValueError("send either choices or counts")
        return self


class IngestProgress(BaseModel):
    phase: str = Field(max_length=32)
    step: Int64 | None = None
    total: Int64 | None = None


class WorkerError(BaseModel):
    message: str
    traceback: str | None = None


class IngestBatch(BaseModel):
    """One batch from a worker or an external script. Every field is optional: an empty
    batch is a heartbeat."""

    seq: Int64 | None = None
    """Increasing batch number; a batch whose seq was already accepted is ignored (retries)."""
    points: list[IngestPoint] = Field(default_factory=list, max_length=MAX_POINTS)
    events: list[IngestEvent] = Field(default_factory=list, max_length=MAX_EVENTS)
    latents: list[IngestLatents] = Field(default_factory=list, max_length=10_000)
    """Per-batch latent choices of an external latent-action model (``StudioSink.latents``)."""
    logs: list[str] = Field(default_factory=list, max_length=MAX_LOG_LINES)
    """Lines the worker printed (remote workers); appended to the job's log."""
    progress: IngestProgress | None = None
    result: FiniteJSON | None = None
    """The worker's result (run summary or analysis); sent once at the end."""
    error: WorkerError | None = None
    """The exception that ended the worker."""
    final: Literal["succeeded", "failed", "cancelled"] | None = None
    """External runs only: the caller ends its run (managed runs' final status is the
    supervisor's)."""

    @model_validator(mode="after")
    def _bounded(self) -> IngestBatch:
        values = sum(len(p.metrics) for p in self.points)
        if values > MAX_VALUES:
            raise ValueError(f"a batch may hold at most {MAX_VALUES} metric values, not {values}")
        keys = {k for p in self.points for k in p.metrics}
        if len(keys) > MAX_KEYS:
            raise ValueError(f"a batch may hold at most {MAX_KEYS} distinct keys, not {len(keys)}")
        return self


class IngestResponse(BaseModel):
    model_config = ConfigDict(frozen=True)

    accepted: int
    duplicate: bool = False
    stop: bool
    """True when the job was cancelled: the worker should stop gracefully."""
    status: JobStatus
