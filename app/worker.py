"""The worker: runs one job (a training run or a dataset analysis) and reports over ingest.

Local executor: ``python -m app.worker SPEC.json`` with the ingest token in
``ILPO_STUDIO_INGEST_TOKEN``, or ``main([SPEC.json])`` in a child of the executor's fork server
with the same environment (``app.executors.forkserver``). Ray executor: ``run_job(spec)``
inside a Ray task. Either way the worker

- streams metrics, progress, events (and, remotely, its printed lines) through ``StudioSink``;
- stops gracefully when the server's reply says ``stop`` or on SIGTERM: the callback returns
  False, the pipeline ends with status "stopped";
- reports its result or its exception, then exits. It never writes its job's final status:
  the supervisor does, from the report and the exit.

This module imports no torch itself: the pipeline does, in the worker process only.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from app.client import StudioSink, json_safe
from app.executors.base import AnalysisJob, RunJob, WorkerSpec
from app.group_worker import run_group_job
from app.wire import WorkerError
from app.worker_runtime import StudioCallback, resolve_entry
from ilpo.summary import RunSummary


class _Tee(io.TextIOBase):
    """Copies printed lines to the sink (remote workers) while still printing them."""

    def __init__(self, stream: Any, sink: StudioSink) -> None:
        self.stream = stream
        self.sink = sink
        self._partial = ""

    def write(self, text: str) -> int:
        self.stream.write(text)
        self._partial += text
        *lines, self._partial = self._partial.split("\n")
        for line in lines:
            self.sink.log(line)
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def _run(spec: WorkerSpec, sink: StudioSink, callback: StudioCallback) -> Any:
    assert isinstance(spec.job, RunJob)
    pipeline = resolve_entry(spec.entry)
    return pipeline(
        spec.job.config, Path(spec.out_dir), sink=sink, callback=callback,
        data_root=Path(spec.data_dir),
    )  # fmt: skip


def _analysis(spec: WorkerSpec, sink: StudioSink, callback: StudioCallback) -> dict[str, Any]:
    job = spec.job
    assert isinstance(job, AnalysisJob)
    analyze = resolve_entry(spec.entry)
    dataset_path = job.dataset_path
    if job.recording is not None:
        from ilpo.data.datasets import get_dataset

        callback.on_phase_start("dataset", 0)
        _, path, recorded = get_dataset(job.recording, Path(spec.data_dir))
        if recorded:
            callback.on_event("info", f"recorded {path.name}")
        callback.on_phase_end("dataset")
        dataset_path = str(path)
    if not dataset_path:
        raise ValueError("the analysis has neither a dataset nor a recording")
    options = job.options
    from app.library import config_model_of

    config_cls = config_model_of(analyze)
    config = config_cls.model_validate(options) if config_cls is not None else options
    callback.on_phase_start("analysis", 0)
    result = analyze(Path(dataset_path), Path(spec.out_dir), config)
    callback.on_phase_end("analysis")
    return result


def lower_priority(increment: int) -> None:
    """The calling thread's niceness raised by ``increment``, before torch starts its threads
    (they inherit it): training yields the CPU to the server the dashboard talks to.

    A worker leads its own session, and Linux's autogroup scheduler shares the CPU between
    sessions before niceness counts: a niceness alone yields only to the worker's own session
    (nothing), so a browser on the same machine still got a third of the CPU beside two
    trainings. A session leader lowers its autogroup's priority as well (``/proc/self/autogroup``
    takes a niceness; raising it needs no privilege)."""
    if increment <= 0 or not hasattr(os, "nice"):
        return
    with contextlib.suppress(OSError):
        nice = os.nice(increment)
        if os.getsid(0) == os.getpid():  # never the caller's session (a test, a notebook)
            Path("/proc/self/autogroup").write_text(f"{nice}\n")


def run_job(spec: WorkerSpec, install_signals: bool = True) -> int:
    """Runs the job of ``spec``; returns the exit code (0 success or clean stop, 1 error)."""
    lower_priority(spec.nice)
    # Heavy imports (torch) come before the heartbeat thread starts: loading libtorch can hold
    # the GIL for seconds on a busy machine, which would look like a dead worker. A failing
    # import is reported below, once the sink runs.
    with contextlib.suppress(Exception):
        resolve_entry(spec.entry)
    sink = StudioSink(
        spec.server_url,
        spec.job_id,
        spec.token,
        flush_interval=spec.flush_interval,
        heartbeat_interval=spec.heartbeat_interval,
        close_timeout=spec.report_timeout,
    ).start()
    stop = threading.Event()
    if install_signals and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    saved = sys.stdout, sys.stderr
    if spec.ship_logs:
        sys.stdout, sys.stderr = _Tee(sys.stdout, sink), _Tee(sys.stderr, sink)
    callback = StudioCallback(sink, stop)
    print(f"[worker] job {spec.job_id} ({spec.kind}) pid {os.getpid()}", flush=True)
    try:
        Path(spec.out_dir).mkdir(parents=True, exist_ok=True)
        # a sweep's group: its members report on their own runs
        runners: dict[str, Callable[[WorkerSpec, StudioSink, StudioCallback], Any]] = {
            "run": _run,
            "analysis": _analysis,
            "group": run_group_job,
        }
        runner = runners[spec.kind]
        result = runner(spec, sink, callback)
        # A run returns its RunSummary; an analysis returns its result (no status of its own).
        status = result.status if isinstance(result, RunSummary) else "done"
        print(f"[worker] finished: {status}", flush=True)
        if isinstance(result, BaseModel):  # the pipeline's RunSummary
            result = result.model_dump(mode="json")
        report = result if isinstance(result, dict) else {"result": result}
        if not sink.finish(result=report, timeout=spec.report_timeout):
            _unreported(spec, sink)
        return 0
    except BaseException as exc:  # report everything, KeyboardInterrupt from Ray cancel too
        tb = traceback.format_exc()
        print(tb, file=sys.stderr, flush=True)
        error = WorkerError(message=f"{type(exc).__name__}: {exc}", traceback=tb)
        if not sink.finish(error=error, timeout=spec.report_timeout):
            _unreported(spec, sink)
        return 1
    finally:
        sys.stdout, sys.stderr = saved
        sink.shutdown(timeout=min(5.0, spec.report_timeout))


def _unreported(spec: WorkerSpec, sink: StudioSink) -> None:
    # Not silent: the log says what the server will find, and where.
    print(
        f"[worker] could not report to {spec.server_url} within {spec.report_timeout:g} s; "
        f"{sink.sent_points} points were acknowledged. {spec.out_dir}/metrics.jsonl (the "
        "journal) and summary.json hold the whole run: the server backfills them when it "
        "sees this job again",
        file=sys.stderr,
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--fork-server"] and len(argv) >= 2:
        # the local executor's fork server (app.executors.forkserver): JOBS_DIR [ENTRY...]
        from app.executors.forkserver import serve

        return serve(argv[1], argv[2:], run=main)
    if len(argv) != 1:
        print(
            "usage: python -m app.worker SPEC.json | --fork-server JOBS_DIR [ENTRY...]",
            file=sys.stderr,
        )
        return 2
    data = json.loads(Path(argv[0]).read_text())
    data["token"] = os.environ.get("ILPO_STUDIO_INGEST_TOKEN", "")
    return run_job(WorkerSpec.from_dict(data))


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["StudioCallback", "json_safe", "main", "resolve_entry", "run_job"]
