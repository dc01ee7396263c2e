"""The Server-Sent Events the dashboard listens to, as one model per message.

Every message is ``event: <name>`` and ``data: <JSON>``; ``SseMessage`` is the union of the
messages keyed by ``event``, built by the writers (the service's publishers and the stream
routes) and documented in the OpenAPI schema (``openapi_components``), so a reader has one
definition of each. See docs/api.md, *SSE*.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter
from pydantic.json_schema import models_json_schema

from app.errors import dumps
from app.models import AnalysisPublic, JobPublic, RunPublic, SeriesInfo


class _Message(BaseModel):
    model_config = ConfigDict(frozen=True)

    event: str
    data: Any

    def frame(self) -> str:
        """The message as SSE text; non-finite numbers are written as null (JSON has neither)."""
        data = self.model_dump(mode="json")["data"]
        return f"event: {self.event}\ndata: {dumps(data, separators=(',', ':'))}\n\n"

    def published(self) -> dict[str, Any]:
        """What the broker carries to subscribers: ``{"event", "data"}`` as JSON values."""
        return self.model_dump(mode="json")


JobView = RunPublic | AnalysisPublic | JobPublic
"""A job as the API shows it: a run's view, an analysis' view, or a group job's."""


class HelloData(BaseModel):
    job: JobView
    series: list[SeriesInfo]


class SseHello(_Message):
    """First message of a job's stream: the job and the summaries of its series."""

    event: Literal["hello"] = "hello"
    data: HelloData


class SseStatus(_Message):
    """A job's status changed (its whole view)."""

    event: Literal["status"] = "status"
    data: JobView


class MetricsData(BaseModel):
    job_id: int
    series: dict[str, dict[str, list[Any]]]
    """Per metric key, the new points: ``{"steps": [...], "values": [...]}``."""


class SseMetrics(_Message):
    """New metric points of a job."""

    event: Literal["metrics"] = "metrics"
    data: MetricsData


class ProgressData(BaseModel):
    job_id: int
    phase: str | None
    step: int | None
    total: int | None
    fraction: float | None


class LiveProgressData(ProgressData):
    """On the all-jobs stream: with the live flags (the runs table's collapse column)."""

    live: dict[str, float | bool | None]


class SseProgress(_Message):
    """A job's phase and step (throttled to about 2 per second per job on the all-jobs stream)."""

    event: Literal["progress"] = "progress"
    data: LiveProgressData | ProgressData


class EventData(BaseModel):
    job_id: int
    time: float
    kind: str
    message: str


class SseEvent(_Message):
    """One of a job's events (phase started, collapse, recovered, info, warning...)."""

    event: Literal["event"] = "event"
    data: EventData


class EndData(BaseModel):
    job_id: int
    status: str | None
    reason: str | None = None
    """``shutdown`` when the server stopped (status then null)."""


class SseEnd(_Message):
    """The job's stream ends: its terminal status (then the server closes the stream)."""

    event: Literal["end"] = "end"
    data: EndData


class ResyncData(BaseModel):
    job_id: int | None = None


class SseResync(_Message):
    """The subscriber fell behind and missed messages: re-read what it shows."""

    event: Literal["resync"] = "resync"
    data: ResyncData


MESSAGES: tuple[type[_Message], ...] = (
    SseHello, SseStatus, SseMetrics, SseProgress, SseEvent, SseEnd, SseResync,
)  # fmt: skip
SseMessage = Annotated[
    SseHello | SseStatus | SseMetrics | SseProgress | SseEvent | SseEnd | SseResync,
    Field(discriminator="event"),
]
message_adapter: TypeAdapter[Any] = TypeAdapter(SseMessage)


def openapi_components() -> dict[str, Any]:
    """Every message's JSON schema (and what they reference) for ``components.schemas``,
    with ``SseMessage`` as their ``oneOf``."""
    _, schema = models_json_schema(
        [(m, "serialization") for m in MESSAGES], ref_template="#/components/schemas/{model}"
    )
    components = dict(schema.get("$defs", {}))
    components["SseMessage"] = {
        "oneOf": [{"$ref": f"#/components/schemas/{m.__name__}"} for m in MESSAGES],
        "discriminator": {
            "propertyName": "event",
            "mapping": {
                m.model_fields["event"].default: f"#/components/schemas/{m.__name__}"
                for m in MESSAGES
            },
        },
        "description": "One Server-Sent Event: its `event` name and its `data` (JSON).",
    }
    return components
