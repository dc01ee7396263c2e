"""Client side of the ingest path: what workers and external training scripts use.

``StudioSink`` is an ``ilpo.training.sinks.MetricsSink``: ``write`` only appends to a buffer; a
background thread posts batches every ``flush_interval`` (or sooner when ``max_batch`` points
wait) and a heartbeat every ``heartbeat_interval`` when idle. Batches carry an increasing
``seq`` and are retried with the same seq until acknowledged, so a lost reply never duplicates
points. The server's reply carries ``stop``: a cancelled job learns it within one flush.

External script::

    from app.client import StudioClient
    client = StudioClient("http://127.0.0.1:8000")
    run = client.create_external_run("my-experiment", config={"lr": 1e-3})
    for step in range(1000):
        run.sink.write(step, {"train/loss": loss})
    run.finish("succeeded")

Batches are ``app.wire`` models (the server parses the same ones): a metric key the server
would refuse fails at ``write``. Only the standard library, httpx, pydantic and ``app.wire``
are imported: no torch, no server modules.
"""

from __future__ import annotations

import collections
import math
import os
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import httpx
from pydantic import ValidationError

from app.wire import (
    MAX_EVENTS,
    MAX_KEYS,
    MAX_VALUES,
    IngestBatch,
    IngestLatents,
    IngestPoint,
    WorkerError,
)


def _finite(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def json_safe(obj: Any) -> Any:
    """JSON has no NaN/inf: non-finite floats become null, recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, str | int | bool) or obj is None:
        return obj
    if hasattr(obj, "item"):  # numpy scalars
        try:
            return json_safe(obj.item())
        except (TypeError, ValueError):
            pass
    return str(obj)


class StudioSink:
    def __init__(
        self,
        url: str,
        job_id: int,
        token: str,
        *,
        flush_interval: float = 0.2,
        heartbeat_interval: float = 1.0,
        max_batch: int = 10_000,
        max_buffer: int = 2_000_000,
        timeout: float = 10.0,
        close_timeout: float = 30.0,
        client: httpx.Client | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.job_id = job_id
        self.flush_interval = flush_interval
        self.heartbeat_interval = heartbeat_interval
        self.max_batch = min(max_batch, MAX_VALUES - MAX_KEYS)
        self.max_buffer = max_buffer
        self.close_timeout = close_timeout
        self._report_by: float | None = None
        """When the end's budget runs out: set by the first ``close`` or ``finish``, so the
        pipeline's close, the final report and the shutdown share one budget."""
        self._owns_client = client is None  # a shared client is closed by its owner
        self._client = client or httpx.Client(timeout=timeout)
        self._headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
        self._points: collections.deque[tuple[int, dict[str, float | None]]] = collections.deque()
        self._n_values = 0
        self._events: list[dict[str, Any]] = []
        self._latents: list[dict[str, Any]] = []
        self._logs: list[str] = []
        self._progress: dict[str, Any] | None = None
        self._progress_sent: dict[str, Any] | None = None
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._seq = 0
        self._closing = False
        self._thread: threading.Thread | None = None
        self._last_sent = 0.0
        self._in_flight = False
        self.stop_requested = threading.Event()
        """Set when the server asked this job to stop (cancel)."""
        self.gone: str | None = None
        """Why the server refuses further data, once it does."""
        self.dropped = 0
        self.sent_points = 0

    # ---------------------------------------------------------------- MetricsSink

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        """Buffers one step's values (non-finite values become null). Raises ValueError for
        what the server would refuse: a key that is empty or over 200 characters, a step
        outside 64 bits."""
        values = {k: _finite(v) for k, v in metrics.items()}
        if not values:
            return
        items = list(values.items())
        # a step with more keys than a batch may hold travels as several points
        chunks = [dict(items[i : i + MAX_KEYS]) for i in range(0, len(items), MAX_KEYS)]
        for chunk in chunks:
            IngestPoint(step=int(step), metrics=chunk)  # the wire's rules, at the caller
        with self._cond:
            if self.gone:
                return
            for chunk in chunks:
                self._points.append((int(step), chunk))
            self._n_values += len(values)
            while self._n_values > self.max_buffer and self._points:
                _, old = self._points.popleft()  # the server is unreachable: keep the newest
                self._n_values -= len(old)
                if not self.dropped:
                    print(
                        "[studio] buffer full: the oldest points wait in the run's journal "
                        "(metrics.jsonl) for the server's backfill",
                        file=sys.stderr,
                    )
                self.dropped += len(old)
            if self._n_values >= self.max_batch:
                self._cond.notify()

    def close(self) -> None:
        """Flushes what is buffered (bounded wait). The pipeline calls this when it ends; the
        connection stays open for ``finish`` (``shutdown`` releases it). Starts the end's
        budget (``close_timeout``): ``finish`` and ``shutdown`` get what is left of it."""
        self.flush(timeout=self._budget(self.close_timeout))

    def shutdown(self, timeout: float = 30.0) -> None:
        """Flushes, stops the thread and closes the connection; nothing can be sent after."""
        self.flush(timeout=min(timeout, self._budget(timeout)))
        with self._cond:
            self._closing = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._owns_client:
            self._client.close()

    # ---------------------------------------------------------------- extras

    def event(self, kind: str, message: str) -> None:
        with self._cond:
            self._events.append(
                {"kind": str(kind)[:32], "message": str(message)[:10_000], "time": time.time()}
            )

    def latents(
        self,
        step: int,
        n_latents: int,
        *,
        choices: Any = None,
        counts: Any = None,
        winners: Any = None,
        probs: Any = None,
    ) -> None:
        """One training batch of any latent-action model, for the server's collapse monitor.

        ``choices``: the latent (code) of each sample (a list, numpy array or tensor), or
        ``counts``: samples per latent. Optional: ``winners`` (a second assignment per sample,
        e.g. ILPO's min-winners), ``probs`` (per-sample distributions, (batch, n_latents)).
        The server computes the same signals as for ILPO runs (docs/diagnostics.md): unique
        latents, normalized perplexity, idle steps and dead latents, agreement, the
        mutual-information proxy, and the collapse verdict with its alerts, one window every
        ``log_every`` batches of the run's config (default 10).
        """
        item: dict[str, Any] = {"step": int(step), "n_latents": int(n_latents)}
        for key, value in (
            ("choices", choices), ("counts", counts), ("winners", winners), ("probs", probs),
        ):  # fmt: skip
            if value is not None:
                item[key] = json_safe(value.tolist() if hasattr(value, "tolist") else value)
        IngestLatents.model_validate(item)  # the wire's rules, at the caller
        with self._cond:
            if not self.gone:
                self._latents.append(item)

    def log(self, line: str) -> None:
        with self._cond:
            if len(self._logs) < 10_000:
                self._logs.append(line)

    def progress(self, phase: str, step: int | None, total: int | None) -> None:
        with self._cond:
            self._progress = {"phase": str(phase)[:32], "step": step, "total": total}

    def start(self) -> StudioSink:
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="studio-sink", daemon=True)
            self._thread.start()
        return self

    def flush(self, timeout: float = 30.0) -> bool:
        """Blocks until everything written so far is acknowledged (True) or ``timeout``."""
        deadline = time.monotonic() + timeout
        if self._thread is None:
            self._send_all(deadline=deadline)
            with self._cond:  # a batch another thread (a group's pump) is sending
                while self._in_flight and time.monotonic() < deadline:
                    self._cond.wait(0.05)
            return not self._has_pending()
        with self._cond:
            self._cond.notify()
            while (self._has_pending() or self._in_flight) and not self.gone:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.05))
                self._cond.notify()
        return True

    def finish(
        self,
        *,
        result: dict[str, Any] | None = None,
        error: WorkerError | dict[str, Any] | None = None,
        final: str | None = None,
        timeout: float = 60.0,
    ) -> bool:
        """Sends the points still buffered, then the result/error/final status, with retries;
        all of it within ``timeout`` (counted from ``close`` when the pipeline closed first)."""
        timeout = self._budget(timeout)
        start = time.monotonic()
        self.flush(timeout=timeout)
        timeout = max(0.0, timeout - (time.monotonic() - start))
        body: dict[str, Any] = {}
        if result is not None:
            body["result"] = json_safe(result)
        if error is not None:
            if not isinstance(error, WorkerError):
                error = WorkerError.model_validate(json_safe(error))
            body["error"] = error.model_dump()
        if final is not None:
            body["final"] = final
        with self._cond:
            body.update(self._take_locked())
        return self._post_with_retry(body, deadline=time.monotonic() + timeout)

    # ---------------------------------------------------------------- internals

    def _budget(self, timeout: float) -> float:
        """Seconds left of the end's budget (started now with ``timeout`` if not yet)."""
        now = time.monotonic()
        if self._report_by is None:
            self._report_by = now + timeout
        return max(0.0, min(timeout, self._report_by - now))

    def _has_pending(self) -> bool:
        return bool(self._points or self._events or self._logs or self._latents) or (
            self._progress is not None and self._progress != self._progress_sent
        )

    def _take_locked(self) -> dict[str, Any]:
        points: list[dict[str, Any]] = []
        n = 0
        keys: set[str] = set()
        while self._points and n < self.max_batch:
            step, values = self._points[0]
            if len(keys | values.keys()) > MAX_KEYS:  # the wire's bound on distinct keys
                break
            self._points.popleft()
            keys.update(values)
            n += len(values)
            points.append({"step": step, "metrics": values})
        self._n_values -= n
        body: dict[str, Any] = {"points": points}
        if self._events:
            body["events"] = self._events[:MAX_EVENTS]
            self._events = self._events[MAX_EVENTS:]
        if self._latents:
            body["latents"] = self._latents[:10_000]
            self._latents = self._latents[10_000:]
        if self._logs:
            body["logs"], self._logs = self._logs, []
        if self._progress is not None and self._progress != self._progress_sent:
            body["progress"] = self._progress
            self._progress_sent = self._progress
        return body

    def _loop(self) -> None:
        while True:
            with self._cond:
                if self._closing:
                    return
                now = time.monotonic()
                due_flush = now - self._last_sent >= self.flush_interval
                due_beat = now - self._last_sent >= self.heartbeat_interval
                full = self._n_values >= self.max_batch
                if self.gone or not ((due_flush and self._has_pending()) or due_beat or full):
                    wait = self.flush_interval - (now - self._last_sent)
                    self._cond.wait(max(0.01, min(wait, self.flush_interval)))
                    continue
                body = self._take_locked()
                self._in_flight = True
            try:
                self._post_with_retry(body, deadline=None)
            finally:
                with self._cond:
                    self._in_flight = False
                    self._cond.notify_all()

    def pump(self, heartbeat: bool = False, beat_timeout: float = 5.0) -> bool:
        """What the thread of ``start`` does once, on the caller's thread (a group worker's
        one thread for all its members): sends what is due (retrying while the server is
        away), or an empty batch when ``heartbeat``; True when something was sent."""
        with self._cond:
            if self._closing or self.gone:
                return False
            now = time.monotonic()
            due = self._has_pending() and now - self._last_sent >= self.flush_interval
            full = self._n_values >= self.max_batch
            if not (due or full or heartbeat):
                return False
            body = self._take_locked()
            self._in_flight = True
        try:
            empty = not any(v for k, v in body.items() if k != "points") and not body["points"]
            self._post_with_retry(body, deadline=time.monotonic() + beat_timeout if empty else None)
        finally:
            with self._cond:
                self._in_flight = False
                self._cond.notify_all()
        return True

    @property
    def started(self) -> bool:
        return self._thread is not None

    def _send_all(self, deadline: float) -> None:
        while self._has_pending() and not self.gone and time.monotonic() < deadline:
            with self._cond:
                body = self._take_locked()
            self._post_with_retry(body, deadline=deadline)

    def _post_with_retry(self, body: dict[str, Any], deadline: float | None) -> bool:
        # One request at a time, seq assigned under the lock: the server drops a batch whose
        # seq is not above the last accepted one, so posts must arrive in order.
        wait = -1 if deadline is None else max(0.0, deadline - time.monotonic())
        if not self._send_lock.acquire(timeout=wait):
            return False
        try:
            return self._post_locked(body, deadline)
        finally:
            self._send_lock.release()

    def _post_locked(self, body: dict[str, Any], deadline: float | None) -> bool:
        if self.gone:
            return False
        self._seq += 1
        body["seq"] = self._seq
        try:
            data = IngestBatch.model_validate(body).model_dump_json(exclude_defaults=True)
        except ValidationError as exc:  # a client bug: say so, drop the batch, keep going
            print(f"[studio] batch {self._seq} not sent (invalid): {exc}", file=sys.stderr)
            return False
        delay = 0.1
        warned = False
        while True:
            error: httpx.HTTPError | None
            try:
                resp = self._client.post(
                    f"{self.url}/api/ingest/{self.job_id}", content=data, headers=self._headers
                )
            except httpx.HTTPError as exc:
                resp, error = None, exc
            else:
                error = None
            if resp is not None and resp.status_code == 200:
                reply = resp.json()
                if reply.get("stop"):
                    self.stop_requested.set()
                self._last_sent = time.monotonic()
                self.sent_points += int(reply.get("accepted", 0))
                return True
            if resp is not None and resp.status_code in (401, 403, 404, 409, 410, 413, 422):
                with self._cond:
                    self.gone = f"{resp.status_code}: {resp.text[:300]}"
                    self._points.clear()
                    self._n_values = 0
                self.stop_requested.set()
                print(f"[studio] the server refuses this job's data: {self.gone}", file=sys.stderr)
                return False
            if not warned:
                why = f"HTTP {resp.status_code}" if resp is not None else error  # one is set
                print(f"[studio] ingest failed ({why}); retrying", file=sys.stderr)
                warned = True
            if deadline is not None and time.monotonic() + delay > deadline:
                return False
            if deadline is None and self._closing:
                return False
            time.sleep(delay)
            delay = min(delay * 2, 2.0)


# ----------------------------------------------------------------------------- REST client


@dataclass
class ExternalRun:
    id: int
    sink: StudioSink
    run: dict[str, Any]

    def finish(self, status: str = "succeeded", summary: dict[str, Any] | None = None) -> bool:
        ok = self.sink.finish(result=summary, final=status)
        self.sink.shutdown()
        return ok


class StudioClient:
    """A small client of the REST API (scripts, notebooks, tests)."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        token: str | None = None,
        timeout: float = 30.0,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        token = token if token is not None else os.environ.get("ILPO_STUDIO_TOKEN")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def _ok(self, resp: httpx.Response) -> Any:
        resp.raise_for_status()
        return resp.json() if resp.content else None

    def submit(self, config: Mapping[str, Any]) -> dict[str, Any]:
        return self._ok(self.http.post("/api/runs", json=dict(config)))

    def run(self, run_id: int) -> dict[str, Any]:
        return self._ok(self.http.get(f"/api/runs/{run_id}"))

    def cancel(self, run_id: int) -> dict[str, Any]:
        return self._ok(self.http.post(f"/api/runs/{run_id}/cancel"))

    def metrics(self, run_id: int, **params: Any) -> dict[str, Any]:
        return self._ok(self.http.get(f"/api/runs/{run_id}/metrics", params=params))

    def wait(self, run_id: int, timeout: float = 600.0, poll: float = 0.5) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            run = self.run(run_id)
            if run["status"] not in ("queued", "running"):
                return run
            if time.monotonic() > deadline:
                raise TimeoutError(f"run {run_id} still {run['status']} after {timeout} s")
            time.sleep(poll)

    def create_external_run(
        self,
        name: str,
        config: Mapping[str, Any] | None = None,
        env: str | None = None,
        method: str | None = None,
        **sink_options: Any,
    ) -> ExternalRun:
        body = {"name": name, "config": dict(config or {}), "env": env, "method": method}
        created = self._ok(self.http.post("/api/runs/external", json=body))
        run = created["run"]
        sink = StudioSink(self.base_url, run["id"], created["ingest_token"], **sink_options)
        return ExternalRun(id=run["id"], sink=sink.start(), run=run)
