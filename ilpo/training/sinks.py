"""Where training metrics go: one small writer interface, several plain formats.

A sink receives ``write(step, metrics)`` with a flat dict of floats whose names are namespaced
by phase (``pretrain/...``, ``latent/...``, ``remap/...``, ``eval/...``) and ``close()`` once.
The service supplies its own sink that batches points to its database. ``make_sink`` builds
one from a kind and a path (``ilpo run --sink KIND PATH``): ``jsonl``, ``csv`` or
``tensorboard`` (event files in a directory, ``ilpo.training.tensorboard``).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Protocol, runtime_checkable


@runtime_checkable
class MetricsSink(Protocol):
    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        """Records the metrics of one step (``step`` counts within the metric's phase)."""

    def close(self) -> None:
        """Flushes and releases resources; no write follows."""


class NullSink:
    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        pass

    def close(self) -> None:
        pass


class MemorySink:
    """Keeps every point in memory: for tests and notebooks."""

    def __init__(self) -> None:
        self.points: list[tuple[int, dict[str, float]]] = []
        self.closed = False

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        self.points.append((step, dict(metrics)))

    def close(self) -> None:
        self.closed = True

    def series(self, key: str) -> list[tuple[int, float]]:
        return [(s, m[key]) for s, m in self.points if key in m]

    def metric_keys(self) -> set[str]:
        return {k for _, m in self.points for k in m}


def _finite(metrics: Mapping[str, float]) -> dict[str, float | None]:
    # JSON has no NaN: a non-finite value is written as null rather than breaking readers.
    return {k: (float(v) if math.isfinite(float(v)) else None) for k, v in metrics.items()}


class JsonlSink:
    """One JSON object per line: ``{"step": 10, "latent/loss_min": 0.1, ...}``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] = open(self.path, "a", encoding="utf-8")  # noqa: SIM115

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        self._fh.write(json.dumps({"step": int(step), **_finite(metrics)}) + "\n")

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class CsvSink:
    """Long format ``step,key,value``: keys differ between phases, so no fixed columns."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh: IO[str] = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.writer(self._fh)
        if new:
            self._writer.writerow(["step", "key", "value"])

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        for key, value in metrics.items():
            self._writer.writerow([int(step), key, repr(float(value))])

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class MultiSink:
    """Fans each write out to several sinks."""

    def __init__(self, sinks: Iterable[MetricsSink]) -> None:
        self.sinks = list(sinks)

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        for sink in self.sinks:
            sink.write(step, metrics)

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


SINK_KINDS = ("jsonl", "csv", "tensorboard")


def make_sink(kind: str, path: str | Path) -> MetricsSink:
    """A sink of ``kind`` (``SINK_KINDS``) writing to ``path`` (a directory for tensorboard)."""
    if kind == "jsonl":
        return JsonlSink(path)
    if kind == "csv":
        return CsvSink(path)
    if kind == "tensorboard":
        from ilpo.training.tensorboard import TensorBoardSink

        return TensorBoardSink(path)
    raise ValueError(f"unknown sink {kind!r}: one of {', '.join(SINK_KINDS)}")


def read_jsonl(path: str | Path) -> list[dict[str, float | int | None]]:
    """Reads a metrics.jsonl file back."""
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]
