"""Collapse alerts to the outside world: a webhook POST per collapsing run.

``Settings.collapse_webhook`` names the URL. When a run's first ``collapse`` event arrives
(ILPO workers, or an external model through ``StudioSink.latents``), ``WebhookSender.notify``
queues one ``CollapseAlert``; a background thread POSTs it as JSON, retrying a 5xx reply or a
failed connection with exponential backoff (``webhook_backoff`` * 2**k, ``webhook_retries``
times). A run alerts once per server process: later collapses of the same run (after a
recovery) and retried ingest batches are deduplicated.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import TYPE_CHECKING

from pydantic import BaseModel, ConfigDict

if TYPE_CHECKING:  # imported by a sender only: most servers have no webhook (about 0.1 s)
    import httpx

log = logging.getLogger(__name__)


class CollapseAlert(BaseModel):
    """The webhook's JSON body."""

    model_config = ConfigDict(frozen=True)

    event: str = "collapse"
    run_id: int
    name: str | None = None
    env: str | None = None
    method: str | None = None
    message: str
    time: float
    url: str | None = None
    """The run's page, when the server knows its public URL."""


class WebhookSender:
    """Delivers ``CollapseAlert``s to one URL from a background thread."""

    def __init__(
        self,
        url: str,
        *,
        retries: int = 5,
        backoff: float = 1.0,
        timeout: float = 10.0,
        client: httpx.Client | None = None,
    ) -> None:
        self.url = url
        self.retries = retries
        self.backoff = backoff
        import httpx

        self._client = client or httpx.Client(timeout=timeout)
        self._queue: queue.Queue[CollapseAlert | None] = queue.Queue()
        self._alerted: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.delivered: list[int] = []
        """Run ids delivered (2xx), in order."""
        self.failed: list[int] = []
        """Run ids given up on (a 4xx reply, or every retry failed)."""
        self._thread = threading.Thread(target=self._loop, name="collapse-webhook", daemon=True)
        self._thread.start()

    def notify(self, alert: CollapseAlert) -> bool:
        """Queues ``alert`` unless its run has alerted already; True when queued."""
        with self._lock:
            if alert.run_id in self._alerted:
                return False
            self._alerted.add(alert.run_id)
        self._queue.put(alert)
        return True

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._queue.put(None)
        self._thread.join(timeout=timeout)
        self._client.close()

    def _loop(self) -> None:
        while True:
            alert = self._queue.get()
            try:
                if alert is None:
                    return
                self._deliver(alert)
            except Exception:  # the sender thread must survive anything
                log.exception("collapse webhook: run %d", alert.run_id if alert else -1)
                if alert is not None:
                    self.failed.append(alert.run_id)
            finally:
                self._queue.task_done()

    def _deliver(self, alert: CollapseAlert) -> None:
        import httpx  # imported by __init__ already

        body = alert.model_dump_json().encode()
        headers = {"Content-Type": "application/json", "User-Agent": "ilpo-studio"}
        for attempt in range(self.retries + 1):
            # before a retry: wait, but wake up for a shutdown
            if attempt and self._stop.wait(self.backoff * 2 ** (attempt - 1)):
                self.failed.append(alert.run_id)
                return
            try:
                resp = self._client.post(self.url, content=body, headers=headers)
            except httpx.HTTPError as exc:
                log.warning("collapse webhook %s: %s (attempt %d)", self.url, exc, attempt + 1)
                continue
            if resp.is_success:
                self.delivered.append(alert.run_id)
                return
            if resp.status_code < 500 and resp.status_code != 429:
                log.warning("collapse webhook %s refused: HTTP %d", self.url, resp.status_code)
                break  # a 4xx will not change by retrying
            log.warning(
                "collapse webhook %s: HTTP %d (attempt %d)", self.url, resp.status_code, attempt + 1
            )
        self.failed.append(alert.run_id)

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Blocks until the queue is empty and nothing is in flight (tests, shutdown)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._queue.unfinished_tasks == 0:
                return True
            time.sleep(0.02)
        return False
