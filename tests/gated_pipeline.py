"""``ilpo.running.pipeline.run_pipeline``, started only once the test opens a gate.

A browser test that must see a *live* event (the collapse notification) has to have the run
page subscribed before the run can produce it. The worker imports the real pipeline, then
waits for the file named by ``ILPO_TEST_GATE`` before running it unchanged, so the order of
"page subscribed" and "run collapses" is set by the test, not by the machine's load. Used
through ``ILPO_STUDIO_PIPELINE=gated_pipeline:gated_pipeline``; a sweep's group of the method
named by ``ILPO_TEST_GATED_METHOD`` waits the same way through
``ILPO_STUDIO_GROUP=gated_pipeline:gated_group`` (the other methods' groups run at once).

A test that must see a run *while* it trains holds it instead: with ``ILPO_TEST_HOLD_PHASE``
(e.g. ``remap``) and ``ILPO_TEST_HOLD`` (a file) set, the run stops at the start of that phase
(or at its step ``ILPO_TEST_HOLD_STEP``), the points before sent and its heartbeats going on,
until the test creates the file: how long the page takes to draw them is then the test's
business, not the machine's. A sweep's gated group holds every member the same way.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from ilpo.running.pipeline import run_pipeline
from ilpo.training.callbacks import Callback, CallbackList

# A gate never opened (a test that failed before it) must not leave a worker behind forever.
GATE_TIMEOUT_S = 300.0


def _wait_for_the_gate(variable: str = "ILPO_TEST_GATE") -> None:
    if variable not in os.environ:
        return  # no gate set: the run starts at once
    gate = Path(os.environ[variable])
    deadline = time.monotonic() + GATE_TIMEOUT_S
    while not gate.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the test never opened {gate}")
        time.sleep(0.05)


class _Hold(Callback):
    """Waits for ``ILPO_TEST_HOLD`` when ``phase`` starts (``step`` 0, before the phase's own
    callbacks) or after its step ``step``."""

    def __init__(self, phase: str, step: int) -> None:
        self.phase, self.step = phase, step

    def on_phase_start(self, phase: str, total: int) -> None:
        if phase == self.phase and self.step == 0:
            _wait_for_the_gate("ILPO_TEST_HOLD")

    def on_step(self, phase: str, step: int, total: int) -> bool:
        if phase == self.phase and step == self.step > 0:
            _wait_for_the_gate("ILPO_TEST_HOLD")
        return True


def hold_env(gate: Path, phase: str, step: int = 0) -> dict[str, str]:
    """A server's environment that holds its runs at ``phase`` (its step ``step``; 0: the
    phase's start) until the test creates ``gate``."""
    return {
        "ILPO_TEST_HOLD_PHASE": phase,
        "ILPO_TEST_HOLD_STEP": str(step),
        "ILPO_TEST_HOLD": str(gate),
    }


def _held(callback: Any) -> Any:
    """``callback`` behind the hold of ``ILPO_TEST_HOLD_PHASE``, when one is set."""
    phase = os.environ.get("ILPO_TEST_HOLD_PHASE")
    if not phase:
        return callback
    hold = _Hold(phase, int(os.environ.get("ILPO_TEST_HOLD_STEP", "0")))
    return CallbackList([hold, *([callback] if callback else [])])


def gated_pipeline(
    config: Any,
    out_dir: Path,
    sink: Any = None,
    callback: Any = None,
    data_root: Path | None = None,
) -> Any:
    _wait_for_the_gate()
    return run_pipeline(config, out_dir, sink=sink, callback=_held(callback), data_root=data_root)


def gated_group(config: Any, seeds: Any, out_dirs: Any, **kwargs: Any) -> Any:
    from ilpo.running.group import run_group

    method = getattr(config.method, "value", config.method)
    if method == os.environ.get("ILPO_TEST_GATED_METHOD"):
        _wait_for_the_gate()
    callbacks = kwargs.pop("callbacks", None) or [None] * len(seeds)
    return run_group(config, seeds, out_dirs, callbacks=[_held(c) for c in callbacks], **kwargs)
