"""The executor interface: the only place that starts training.

An executor starts a worker for a ``WorkerSpec`` and returns an opaque reference (stored on
the job), then answers polls, graceful stops and kills for that reference. The supervisor
owns the job's status; an executor only reports how a worker ended.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ilpo.config import DatasetConfig, RunConfig


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class GroupMember(_Frozen):
    """One member run of a sweep's group: its own job (ingest endpoint) and output folder."""

    job_id: int
    seed: int
    out_dir: str


class RunJob(_Frozen):
    """A training run: its validated run config."""

    kind: Literal["run"] = "run"
    config: RunConfig


class AnalysisJob(_Frozen):
    """A dataset analysis: a stored dataset (id and path) or a recording to make first, and
    the options of the library's AnalysisConfig (validated by the worker)."""

    kind: Literal["analysis"] = "analysis"
    options: dict[str, Any] = Field(default_factory=dict)
    dataset_id: int | None = None
    dataset_path: str | None = None
    recording: DatasetConfig | None = None


class GroupJob(_Frozen):
    """A sweep's group: the run config its members share and the members, each with its seed."""

    kind: Literal["group"] = "group"
    group: str
    run: RunConfig
    members: list[GroupMember]


JobPayload = Annotated[RunJob | AnalysisJob | GroupJob, Field(discriminator="kind")]


class WorkerSpec(_Frozen):
    """Everything a worker needs; JSON-serialisable (it travels to Ray workers)."""

    job_id: int
    job: JobPayload
    """What to run, typed by its ``kind``: run, analysis or group."""
    out_dir: str
    data_dir: str
    log_path: str
    server_url: str
    token: str
    entry: str
    """'module:function' the worker calls (an operator setting, never from a request)."""
    heartbeat_interval: float = 1.0
    flush_interval: float = 0.2
    ship_logs: bool = False
    """Send printed lines over ingest (remote workers, whose stdout the server cannot read)."""
    report_timeout: float = 120.0
    """How long the worker keeps retrying its last points and its result while the server is
    unreachable. Detached Ray workers wait out a server restart (days)."""
    nice: int = 0
    """Added to the worker's niceness before it imports torch (``Settings.worker_nice``)."""

    @model_validator(mode="before")
    @classmethod
    def _from_job_row(cls, data: Any) -> Any:
        # ``kind`` + ``config`` as a job row stores them: a run's config is its RunConfig, an
        # analysis' and a group's config holds their payload's fields
        if isinstance(data, dict) and "job" not in data and "kind" in data:
            data = dict(data)
            kind, config = data.pop("kind"), data.pop("config", {})
            data["job"] = {"kind": kind, "config": config} if kind == "run" else {
                "kind": kind, **config
            }  # fmt: skip
        return data

    @property
    def kind(self) -> str:
        return self.job.kind

    @property
    def config(self) -> dict[str, Any]:
        """The payload as the job row stores it (the inverse of ``kind`` + ``config``)."""
        if isinstance(self.job, RunJob):
            return self.job.config.model_dump(mode="json")
        return self.job.model_dump(mode="json", exclude={"kind"})

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def save(self, path: Path) -> None:
        # The token is not written to disk: local workers get it from their environment.
        data = self.to_dict()
        data["token"] = ""
        path.write_text(json.dumps(data, indent=2))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WorkerSpec:
        return cls.model_validate(data)


@dataclass(frozen=True)
class WorkerExit:
    """How a worker ended, as far as its executor can tell."""

    returncode: int | None
    """0: clean exit; None when unknown (adopted process, lost Ray task)."""
    description: str
    crashed: bool = False
    """True when the worker died without a chance to report (signal, OOM, lost node)."""


class Executor(ABC):
    name: str = "abstract"
    workers_outlive_server: bool = False
    """True when a worker keeps running across a server restart and can be adopted."""
    on_exit: Callable[[], None] | None = None
    """Set by the supervisor (its wake-up): an executor that learns of an exit as it happens
    calls it, from any thread, so the job's end is seen at once rather than at the next tick."""

    @abstractmethod
    def start(self, spec: WorkerSpec) -> str:
        """Starts a worker; returns its reference. Raises on failure to start."""

    @abstractmethod
    def poll(self, ref: str) -> WorkerExit | None:
        """None while the worker runs."""

    @abstractmethod
    def terminate(self, ref: str) -> None:
        """Graceful stop (the worker's callback then stops the pipeline)."""

    @abstractmethod
    def kill(self, ref: str) -> None:
        """Forced stop."""

    def adopt(self, ref: str, job_id: int) -> bool:
        """After a server restart: is the worker of ``ref`` still alive and ours to watch?"""
        return False

    def warm_up(self) -> None:  # noqa: B027  (optional hook: a no-op by default)
        """Optional slow initialisation, called from the supervisor thread."""

    def close(self) -> None:  # noqa: B027
        """Server shutdown. Workers that can outlive the server are left running."""
