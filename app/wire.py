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
    BeforeValidator,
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


def _not_bool(value: Any) -> Any:
    # pydantic's lax mode reads true as 1; no JSON boolean is a number (as in ilpo.config)
    if isinstance(value, bool):
        raise ValueError("a boolean is not a number")
    return value


NotBool = BeforeValidator(_not_bool)
"""After a number's ``Field`` constraints (so they stay JSON Schema's minimum/maximum)."""
Int64 = Annotated[int, Field(ge=INT64_MIN, le=INT64_MAX), NotBool]
"""An integer the database can store (SQLite and Postgres BIGINT)."""
FiniteFloat = Annotated[float, Field(allow_inf_nan=False), NotBool]
"""A float that JSON can carry: NaN and +-Infinity are refused (and booleans)."""
MetricKey = Annotated[
    str,
    StringConstraints(min_length=1, max_length=MAX_KEY_LENGTH),
    AfterValidator(lambda key: _plain_text(key)),
]


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"
    crashed = "crashed"


MAX_JSON_DEPTH = 32
"""Deepest nesting of a free-form JSON value (configs, results): a deeper one is refused
before anything is stored, since every later reader (the reply's serializer, a walk like
this one) would have to recurse as deep."""
MAX_TEXT = 10_000
"""Characters kept of a worker's error message and of one shipped log line."""
MAX_TRACEBACK = 100_000
"""Characters kept of a worker's traceback (its head and its tail)."""


def _lone_surrogate(text: str) -> bool:
    # JSON's \ud800 escapes decode to lone surrogates, which UTF-8 (the database, the
    # reply) cannot encode; only then does encoding fail, so the fast path is the encode.
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def json_problem(value: Any, max_depth: int = MAX_JSON_DEPTH) -> str | None:
    """What makes a free-form JSON value unstorable, or None: a NaN or +-Infinity, a string
    or key with a lone surrogate, nesting deeper than ``max_depth``. Iterative, so a value
    nested 100,000 deep costs a loop, not a RecursionError."""
    stack: list[tuple[Any, tuple[Any, ...]]] = [(value, ())]
    while stack:
        item, path = stack.pop()
        if isinstance(item, float):
            if not math.isfinite(item):
                at = ".".join(str(p) for p in path) or "the value"
                return f"non-finite number (NaN or Infinity) at {at}: send null instead"
        elif isinstance(item, str):
            if _lone_surrogate(item):
                at = ".".join(str(p) for p in path) or "the value"
                return f"a string at {at} holds a lone UTF-16 surrogate (not valid UTF-8)"
        elif isinstance(item, dict | list | tuple):
            if len(path) >= max_depth:
                at = ".".join(str(p) for p in path[:5])
                return f"nested deeper than {max_depth} levels (at {at}...)"
            if isinstance(item, dict):
                for k, v in item.items():
                    if isinstance(k, str) and _lone_surrogate(k):
                        at = ".".join(str(p) for p in path) or "the top"
                        return f"a key at {at} holds a lone UTF-16 surrogate (not valid UTF-8)"
                    stack.append((v, (*path, k)))
            else:
                stack.extend((v, (*path, i)) for i, v in enumerate(item))
    return None


def non_finite_path(value: Any, path: tuple[Any, ...] = ()) -> tuple[Any, ...] | None:
    """Where (keys/indexes) a free-form JSON value holds NaN or +-Infinity; None if nowhere."""
    stack: list[tuple[Any, tuple[Any, ...]]] = [(value, path)]
    while stack:
        item, at = stack.pop()
        if isinstance(item, float):
            if not math.isfinite(item):
                return at
        elif isinstance(item, dict):
            stack.extend((v, (*at, k)) for k, v in reversed(item.items()))
        elif isinstance(item, list | tuple):
            stack.extend((v, (*at, i)) for i, v in reversed(list(enumerate(item))))
    return None


def _finite_json(value: Any) -> Any:
    problem = json_problem(value)
    if problem is not None:
        raise ValueError(problem)
    return value


def _plain_text(value: str) -> str:
    if _lone_surrogate(value):
        raise ValueError("the text holds a lone UTF-16 surrogate (not valid UTF-8)")
    return value


PlainText = Annotated[str, AfterValidator(_plain_text)]
"""A string the database and a UTF-8 reply can hold (no lone surrogate)."""


def _clip(limit: int) -> Any:
    """Keeps the head and the tail of a text over ``limit`` characters (what a reader needs
    of a huge message), and replaces what UTF-8 cannot encode."""

    def clip(value: str) -> str:
        if _lone_surrogate(value):
            value = value.encode("utf-8", "replace").decode("utf-8")
        if len(value) <= limit:
            return value
        cut = len(value) - limit
        half = limit // 2
        return f"{value[:half]}\n[... {cut} characters cut ...]\n{value[-half:]}"

    return AfterValidator(clip)


ClippedText = Annotated[str, _clip(MAX_TEXT)]
ClippedTraceback = Annotated[str, _clip(MAX_TRACEBACK)]


FiniteJSON = Annotated[dict[str, Any], AfterValidator(_finite_json)]
"""A free-form JSON object without NaN or +-Infinity anywhere inside."""


class IngestPoint(BaseModel):
    step: Int64
    metrics: dict[MetricKey, FiniteFloat | None] = Field(max_length=MAX_KEYS)
    """Values: finite numbers or null (a missing or non-finite value)."""


class IngestEvent(BaseModel):
    kind: PlainText = Field(max_length=32)
    message: PlainText = Field(max_length=10_000)
    time: FiniteFloat | None = None
    """Seconds since the epoch; null: the server's time of arrival."""


def exactly_one(a: str, b: str) -> Any:
    """A model's ``json_schema_extra``: exactly one of the optional fields ``a`` and ``b`` is
    given (not null), each branch with that field's own schema (its bounds included)."""

    def given(field: dict[str, Any]) -> dict[str, Any]:
        return next(s for s in field.get("anyOf", [field]) if s.get("type") != "null")

    def extra(schema: dict[str, Any]) -> None:
        fields = schema["properties"]
        schema["oneOf"] = [
            {"properties": {kept: given(fields[kept]), other: {"type": "null"}}, "required": [kept]}
            for kept, other in ((a, b), (b, a))
        ]

    return extra


class IngestLatents(BaseModel):
    """One training batch of any latent-action model: the codes it chose (or their counts).
    The server computes the collapse signals from them (``ilpo.diagnostics.monitor``)."""

    model_config = ConfigDict(json_schema_extra=exactly_one("choices", "counts"))

    step: Int64
    n_latents: Annotated[int, Field(ge=2, le=4096), NotBool]
    """|Z|: the codebook size or the number of latent actions."""
    choices: list[Annotated[int, NotBool]] | None = Field(default=None, max_length=65_536)
    """The latent (code) chosen for each sample of the batch."""
    counts: list[Annotated[int, NotBool]] | None = Field(default=None, max_length=4096)
    """Instead of ``choices``: how many samples chose each latent."""
    winners: list[Annotated[int, NotBool]] | None = Field(default=None, max_length=65_536)
    """Optional second assignment per sample (ILPO: the min-winner of Eq. 5)."""
    probs: list[list[FiniteFloat]] | None = Field(default=None, max_length=4096)
    """Optional per-sample distributions over the latents (the mutual-information proxy)."""

    @model_validator(mode="after")
    def _one_of(self) -> IngestLatents:
        if (self.choices is None) == (self.counts is None):
            raise ValueError("send either choices or counts")
        return self


class IngestProgress(BaseModel):
    phase: PlainText = Field(max_length=32)
    step: Int64 | None = None
    total: Int64 | None = None


class WorkerError(BaseModel):
    """Clipped, not refused: a worker must always be able to report how it ended."""

    message: ClippedText
    traceback: ClippedTraceback | None = None


class IngestBatch(BaseModel):
    """One batch from a worker or an external script. Every field is optional: an empty
    batch is a heartbeat."""

    seq: Int64 | None = None
    """Increasing batch number; a batch whose seq was already accepted is ignored (retries)."""
    points: list[IngestPoint] = Field(default_factory=list, max_length=MAX_POINTS)
    events: list[IngestEvent] = Field(default_factory=list, max_length=MAX_EVENTS)
    latents: list[IngestLatents] = Field(default_factory=list, max_length=10_000)
    """Per-batch latent choices of an external latent-action model (``StudioSink.latents``)."""
    logs: list[ClippedText] = Field(default_factory=list, max_length=MAX_LOG_LINES)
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
