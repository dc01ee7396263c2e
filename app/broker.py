"""In-process publish/subscribe for the SSE streams.

Ingest commits, then publishes; each SSE client has a bounded asyncio queue. ``publish`` is
safe from any thread (ingest handlers run in the thread pool, the supervisor in its own
thread). A client too slow to keep up gets one ``resync`` message instead of unbounded memory:
it then re-reads ``/metrics?after=...``. The service runs one server process, so in-process
fan-out reaches every client; the database stays the source of truth.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from dataclasses import dataclass, field
from typing import Any

ALL = 0  # topic of the all-jobs stream (status changes only)


@dataclass(eq=False)  # identity equality and hashing: subscriptions live in sets
class Subscription:
    topic: int
    queue: asyncio.Queue[dict[str, Any] | None]
    loop: asyncio.AbstractEventLoop
    overflowed: bool = False
    closed: bool = field(default=False)


class Broker:
    def __init__(self, queue_size: int = 2000) -> None:
        self.queue_size = queue_size
        self._subs: dict[int, set[Subscription]] = {}
        self._lock = threading.Lock()

    def subscribe(self, topic: int) -> Subscription:
        sub = Subscription(topic, asyncio.Queue(self.queue_size), asyncio.get_running_loop())
        with self._lock:
            self._subs.setdefault(topic, set()).add(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        sub.closed = True
        with self._lock:
            subs = self._subs.get(sub.topic)
            if subs is not None:
                subs.discard(sub)
                if not subs:
                    del self._subs[sub.topic]

    def subscribers(self, topic: int) -> int:
        with self._lock:
            return len(self._subs.get(topic, ()))

    def publish(self, topic: int, message: dict[str, Any]) -> None:
        with self._lock:
            subs = list(self._subs.get(topic, ()))
            if topic != ALL and message.get("event") == "status":
                subs += list(self._subs.get(ALL, ()))
        for sub in subs:
            try:
                sub.loop.call_soon_threadsafe(self._put, sub, message)
            except RuntimeError:  # its loop is closed: the client is gone
                self.unsubscribe(sub)

    @staticmethod
    def _put(sub: Subscription, message: dict[str, Any] | None) -> None:
        if sub.closed:
            return
        try:
            sub.queue.put_nowait(message)
        except asyncio.QueueFull:
            sub.overflowed = True

    def close(self) -> None:
        """Ends every stream (server shutdown)."""
        with self._lock:
            subs = [s for group in self._subs.values() for s in group]
        for sub in subs:
            with contextlib.suppress(RuntimeError):  # that client's loop is already closed
                sub.loop.call_soon_threadsafe(Broker._force_end, sub)

    @staticmethod
    def _force_end(sub: Subscription) -> None:
        while True:
            try:
                sub.queue.put_nowait(None)
                return
            except asyncio.QueueFull:
                sub.queue.get_nowait()
