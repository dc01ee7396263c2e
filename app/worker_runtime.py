"""What every kind of worker shares: the entry point it calls (an operator setting) and the
callback that reports a training's progress and events to its sink and stops it when asked.

``app.worker`` runs one job of any kind; ``app.group_worker`` runs a sweep's group. Both build
on this module, so neither imports the other's internals.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from typing import Any

from app.client import StudioSink
from ilpo.training.callbacks import Callback  # plain Python: no torch comes with it


def resolve_entry(entry: str) -> Callable[..., Any]:
    """'package.module:function' -> the function (from the operator's settings only)."""
    module_name, _, attr = entry.partition(":")
    if not module_name or not attr:
        raise ValueError(f"entry point must look like 'module:function', got {entry!r}")
    fn = getattr(importlib.import_module(module_name), attr)
    if not callable(fn):
        raise TypeError(f"{entry} is not callable")
    return fn


class StudioCallback(Callback):
    """Progress and events to the sink; stops when the server or a signal asks."""

    def __init__(self, sink: StudioSink, stop: threading.Event) -> None:
        self.sink = sink
        self.stop = stop

    def on_phase_start(self, phase: str, total: int) -> None:
        self.sink.progress(phase, 0, total or None)
        self.sink.event("phase", f"{phase} started")

    def on_step(self, phase: str, step: int, total: int) -> bool:
        self.sink.progress(phase, step, total or None)
        return not (self.stop.is_set() or self.sink.stop_requested.is_set())

    def on_phase_end(self, phase: str) -> None:
        self.sink.event("phase", f"{phase} finished")

    def on_event(self, kind: str, message: str) -> None:
        self.sink.event(kind, message)
