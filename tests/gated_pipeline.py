"""``ilpo.running.pipeline.run_pipeline``, started only once the test opens a gate.

A browser test that must see a *live* event (the collapse notification) has to have the run
page subscribed before the run can produce it. The worker imports the real pipeline, then
waits for the file named by ``ILPO_TEST_GATE`` before running it unchanged, so the order of
"page subscribed" and "run collapses" is set by the test, not by the machine's load. Used
through ``ILPO_STUDIO_PIPELINE=gated_pipeline:gated_pipeline``; a sweep's group of the method
named by ``ILPO_TEST_GATED_METHOD`` waits the same way through
``ILPO_STUDIO_GROUP=gated_pipeline:gated_group`` (the other methods' groups run at once).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from ilpo.running.pipeline import run_pipeline

# A gate never opened (a test that failed before it) must not leave a worker behind forever.
GATE_TIMEOUT_S = 300.0


def _wait_for_the_gate() -> None:
    gate = Path(os.environ["ILPO_TEST_GATE"])
    deadline = time.monotonic() + GATE_TIMEOUT_S
    while not gate.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the test never opened {gate}")
        time.sleep(0.05)


def gated_pipeline(
    config: Any,
    out_dir: Path,
    sink: Any = None,
    callback: Any = None,
    data_root: Path | None = None,
) -> Any:
    _wait_for_the_gate()
    return run_pipeline(config, out_dir, sink=sink, callback=callback, data_root=data_root)


def gated_group(config: Any, seeds: Any, out_dirs: Any, **kwargs: Any) -> Any:
    from ilpo.running.group import run_group

    method = getattr(config.method, "value", config.method)
    if method == os.environ.get("ILPO_TEST_GATED_METHOD"):
        _wait_for_the_gate()
    return run_group(config, seeds, out_dirs, **kwargs)
