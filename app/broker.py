"""In-process publish/subscribe for the SSE streams.

Ingest commits, then publishes; each SSE client has a bounded asyncio queue. ``publish`` is
safe from any thread (ingest handlers run in the thread pool, the supervisor in its own
thread). A client too slow to keep up gets one ``resync`` message instead of unbounded memory:
it then re-reads ``/metrics?after=...``. The service runs one server process, so in-process
fan-out reaches every client; the database stays the source of truth.

Topics: a job's id (its own stream: everything about it) and ``ALL`` (the all-jobs stream:
every ``status``, automatically; ``progress``, ``event`` as the service publishes them there,
progress through a ``Throttle``). A subscription may also *follow* jobs: it then receives
their ``metrics`` messages too (the Compare page's curves over the one all-jobs stream).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

ALL = 0  # topic of the all-jobs stream


@dataclass(eq=False)  # identity equality and hashing: subscriptions live in sets
class Subscription:
    topic: int
    queue: asyncio.Queue[dict[str, Any] | None]
    loop: asyncio.AbstractEventLoop
    overflowed: bool = False
    closed: bool = field(default=False)
    follows: frozenset[int] = frozenset()
    """Jobs whose ``metrics`` messages this subscription receives besides its topic's."""


class Broker:
    def __init__(self, queue_size: int = 2000) -> None:
        self.queue_size = queue_size
        self._subs: dict[int, set[Subscription]] = {}
        self._followers: dict[int, set[Subscription]] = {}
        self._lock = threading.Lock()

    def subscribe(self, topic: int, follow: Iterable[int] = ()) -> Subscription:
        sub = Subscription(
            topic,
            asyncio.Queue(self.queue_size),
            asyncio.get_running_loop(),
            follows=frozenset(follow) - {topic},
        )
        with self._lock:
            self._subs.setdefault(topic, set()).add(sub)
            for job_id in sub.follows:
                self._followers.setdefault(job_id, set()).add(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        sub.closed = True
        with self._lock:
            _discard(self._subs, sub.topic, sub)
            for job_id in sub.follows:
                _discard(self._followers, job_id, sub)

    def subscribers(self, topic: int) -> int:
        with self._lock:
            return len(self._subs.get(topic, ()))

    def publish(self, topic: int, message: dict[str, Any]) -> None:
        event = message.get("event")
        with self._lock:
            subs = list(self._subs.get(topic, ()))
            if topic != ALL and event == "status":
                subs += list(self._subs.get(ALL, ()))
            elif topic != ALL and event == "metrics":
                subs += list(self._followers.get(topic, ()))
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


def _discard(table: dict[int, set[Subscription]], topic: int, sub: Subscription) -> None:
    subs = table.get(topic)
    if subs is not None:
        subs.discard(sub)
        if not subs:
            del table[topic]


class Throttle:
    """At most one message per key (a job) every ``interval`` seconds on one topic.

    The first message of a key goes out at once; one that comes sooner waits, replacing the
    one waiting before it, and goes out when the key's interval has passed (so the latest
    state always arrives, late by less than ``interval``). ``force`` sends at once (a phase
    change), dropping what waited. One daemon thread sends the waiting messages; it starts
    with the first message that has to wait. Messages are published under the throttle's
    lock, so a key's messages never overtake each other.
    """

    def __init__(
        self,
        broker: Broker,
        topic: int,
        interval: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.broker = broker
        self.topic = topic
        self.interval = interval
        self.clock = clock
        self._last: dict[int, float] = {}
        self._waiting: dict[int, tuple[float, dict[str, Any]]] = {}
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    def offer(self, key: int, message: dict[str, Any], force: bool = False) -> bool:
        """Publishes now (True) or keeps the message waiting (False)."""
        with self._cond:
            if self._closed:
                return False
            t = self.clock()
            last = self._last.get(key)
            if force or last is None or t - last >= self.interval:
                self._waiting.pop(key, None)
                self._last[key] = t
                self.broker.publish(self.topic, message)
                return True
            self._waiting[key] = (last + self.interval, message)
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="broker-throttle", daemon=True
                )
                self._thread.start()
            self._cond.notify()
            return False

    def forget(self, key: int) -> None:
        """Drops a key's waiting message and its history (its job has ended)."""
        with self._cond:
            self._waiting.pop(key, None)
            self._last.pop(key, None)

    def waiting(self) -> int:
        with self._cond:
            return len(self._waiting)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._waiting.clear()
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                if not self._waiting:
                    self._cond.wait()
                    continue
                t = self.clock()
                due = min(d for d, _ in self._waiting.values())
                if due > t:
                    self._cond.wait(due - t)
                    continue
                for key, (d, message) in list(self._waiting.items()):
                    if d <= t:
                        del self._waiting[key]
                        self._last[key] = t
                        self.broker.publish(self.topic, message)
