"""A stand-in for ``ilpo.running.pipeline.run_pipeline`` in the service's fault tests.

Standard library only, so a worker running it starts in a fraction of a second (the real
pipeline imports torch). Used through ``ILPO_STUDIO_PIPELINE=app_fake_pipeline:fake_pipeline``.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

from ilpo.training.sinks import JsonlSink, MultiSink


def fake_pipeline(
    config: Any,
    out_dir: Path,
    sink: Any = None,
    callback: Any = None,
    data_root: Path | None = None,
) -> dict[str, Any]:
    """Behaves like run_pipeline for the service: phases, metrics, events, stop, summary.

    ``config.remap.steps`` steps of ``FAKE_STEP_SLEEP`` seconds (default 0.01); like the real
    pipeline it journals every point to ``out_dir/metrics.jsonl``. seed 13 raises;
    seed 7 ignores stop requests and SIGTERM (to test the forced kill). Writes
    ``FAKE_MARKS/<pid>.json`` with start/end times when ``FAKE_MARKS`` is set.

    Orderings a test sets by event, not by timing: with ``FAKE_PEERS=n`` (and ``FAKE_MARKS``)
    a worker starts its steps only once n workers have started (it proves n run at once);
    with ``FAKE_HOLD=<dir>`` it holds after its last step until ``<dir>/release-<seed>``
    exists (the run stays active as long as the test needs); with ``FAKE_UNTIL=<dir>`` it
    trains at least ``config.remap.steps`` steps and goes on stepping until
    ``<dir>/release-<seed>`` exists (it trains through whatever the test does meanwhile; the
    summary's ``steps`` and the journal say how many).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sink = MultiSink([JsonlSink(out_dir / "metrics.jsonl"), *([sink] if sink else [])])
    marks = os.environ.get("FAKE_MARKS")
    start = time.time()
    if config.seed == 7:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if marks and os.environ.get("FAKE_PEERS"):
        Path(marks).mkdir(parents=True, exist_ok=True)
        (Path(marks) / f"{os.getpid()}.start").touch()
        peers = int(os.environ["FAKE_PEERS"])
        _wait_until(lambda: len(list(Path(marks).glob("*.start"))) >= peers)
    delay = float(os.environ.get("FAKE_STEP_SLEEP", "0.01"))
    steps = config.remap.steps
    status = "succeeded"
    callback.on_phase_start("latent", steps)
    print(f"fake pipeline: {steps} steps", flush=True)
    until = os.environ.get("FAKE_UNTIL")
    release = Path(until) / f"release-{config.seed}" if until else None
    step = 0
    while step < steps or (release is not None and not release.exists()):
        step += 1
        time.sleep(delay)
        sink.write(step, {"latent/loss_min": 1.0 / step, "latent/unique_latents": 2.0})
        if config.seed == 13 and step == steps // 2:
            raise ValueError("the fake pipeline failed on purpose")
        if not callback.on_step("latent", step, steps) and config.seed != 7:
            status = "stopped"
            break
    if os.environ.get("FAKE_HOLD"):
        _wait_until((Path(os.environ["FAKE_HOLD"]) / f"release-{config.seed}").exists)
    callback.on_phase_end("latent")
    summary = {"status": status, "final_return": 42.0, "latents": 2, "steps": step}
    if status == "succeeded":
        sink.write(step, {"eval/return": 42.0})
    sink.close()
    (out_dir / "summary.json").write_text(json.dumps(summary))
    if marks:
        Path(marks).mkdir(parents=True, exist_ok=True)
        (Path(marks) / f"{os.getpid()}.json").write_text(json.dumps([start, time.time()]))
    return summary


def _wait_until(ready: Any, timeout: float = 120.0) -> None:
    """Polls ``ready()``; gives up after ``timeout`` (the test's own assertion then fails)."""
    deadline = time.monotonic() + timeout
    while not ready() and time.monotonic() < deadline:
        time.sleep(0.01)


def fake_group(
    config: Any,
    seeds: Any,
    out_dirs: Any,
    *,
    sinks: Any = None,
    callbacks: Any = None,
    data_root: Path | None = None,
) -> list[dict[str, Any]]:
    """Stands in for ``ilpo.running.group.run_group``: every member steps together through
    ``config.remap.steps`` steps of ``FAKE_STEP_SLEEP`` seconds, one point each per step; with
    ``FAKE_HOLD=<dir>`` the group holds after its last step until ``<dir>/release-group``
    exists (its members stay active, their sinks open, as long as the test needs)."""
    delay = float(os.environ.get("FAKE_STEP_SLEEP", "0.01"))
    steps = config.remap.steps
    for callback in callbacks:
        callback.on_phase_start("latent", steps)
    active = list(range(len(seeds)))
    until = os.environ.get("FAKE_UNTIL")
    release = Path(until) / f"release-{config.seed}" if until else None
    step = 0
    while step < steps or (release is not None and not release.exists()):
        step += 1
        time.sleep(delay)
        for i in list(active):
            sinks[i].write(step, {"latent/unique_latents": 2.0})
            if not callbacks[i].on_step("latent", step, steps):
                active.remove(i)
    if os.environ.get("FAKE_HOLD"):
        _wait_until((Path(os.environ["FAKE_HOLD"]) / "release-group").exists)
    summaries = []
    for i, directory in enumerate(out_dirs):
        summary = {"status": "succeeded" if i in active else "stopped", "final_return": 42.0,
                   "latents": 2, "steps": steps}  # fmt: skip
        Path(directory).mkdir(parents=True, exist_ok=True)
        (Path(directory) / "summary.json").write_text(json.dumps(summary))
        summaries.append(summary)
    return summaries
