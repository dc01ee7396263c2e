"""The worker side of a sweep's group job: one process trains every member of the group.

Each member is an ordinary run of the service: it gets its own ``StudioSink`` (its own
ingest endpoint; the group's token is valid for its members; one thread and one connection
pool for all of them, ``MemberPump``) and its own callback, so its
metrics, progress, events and summary land on that run. A cancel of one member stops only it
(``run_group``: a member's callback returning False stops that member); a cancel of the
group (or SIGTERM) stops them all. The group job's own sink carries the heartbeat and how
many members have finished; the supervisor settles every member when the group ends.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path
from typing import Any

import httpx
from pydantic import BaseModel

from app.client import StudioSink
from app.executors.base import GroupJob, WorkerSpec
from app.worker_runtime import StudioCallback, resolve_entry
from ilpo.summary import summary_on_disk


class MemberCallback(StudioCallback):
    """A member's progress and events go to its own run; it stops on its own cancel, on the
    group's cancel and on SIGTERM."""

    def __init__(self, sink: StudioSink, stop: threading.Event, group: StudioSink) -> None:
        super().__init__(sink, stop)
        self.group = group

    def on_step(self, phase: str, step: int, total: int) -> bool:
        keep = super().on_step(phase, step, total)
        return keep and not self.group.stop_requested.is_set()


class MemberPump:
    """One thread and one connection pool for every member sink of a group.

    The group job's own sink carries the heartbeat the supervisor watches; members are not
    watched (their group is), so a member's sink sends its data when due and, round robin,
    one member's empty batch per heartbeat interval (how an idle member still hears its own
    cancel). A 300-member group thus costs the server one sink's heartbeats, not 300
    threads with a heartbeat each."""

    def __init__(self, sinks: list[StudioSink], flush_interval: float, beat: float) -> None:
        self.sinks = sinks
        self.flush_interval = flush_interval
        self.beat = beat
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="member-pump", daemon=True)

    def start(self) -> MemberPump:
        self._thread.start()
        return self

    def _loop(self) -> None:
        turn = 0
        last_beat = time.monotonic()
        while not self._stop.is_set():
            for member in self.sinks:
                member.pump()
            if self.sinks and time.monotonic() - last_beat >= self.beat:
                self.sinks[turn % len(self.sinks)].pump(heartbeat=True)
                turn += 1
                last_beat = time.monotonic()
            self._stop.wait(self.flush_interval)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)


def run_group_job(spec: WorkerSpec, sink: StudioSink, callback: StudioCallback) -> dict[str, Any]:
    job = spec.job
    assert isinstance(job, GroupJob)
    config, members = job.run, job.members
    run_group = resolve_entry(spec.entry)
    # One pool for all members: as many connections as requests in flight (one), not one
    # kept open per member.
    shared = httpx.Client(timeout=10.0, limits=httpx.Limits(max_keepalive_connections=2))
    member_sinks = [
        StudioSink(
            spec.server_url, m.job_id, spec.token, client=shared,
            flush_interval=spec.flush_interval, heartbeat_interval=spec.heartbeat_interval,
        )
        for m in members
    ]  # fmt: skip
    pump = MemberPump(member_sinks, spec.flush_interval, spec.heartbeat_interval).start()
    callbacks = [MemberCallback(s, callback.stop, sink) for s in member_sinks]
    out_dirs = [Path(m.out_dir) for m in members]
    n = len(members)
    callback.on_phase_start("group", n)
    print(f"[worker] group {job.group}: {n} members", flush=True)
    statuses: dict[str, str] = {}
    try:
        summaries = run_group(
            config, [m.seed for m in members], out_dirs,
            sinks=member_sinks, callbacks=callbacks, data_root=Path(spec.data_dir),
        )  # fmt: skip
        for i, (member, msink, summary) in enumerate(
            zip(members, member_sinks, summaries, strict=True)
        ):
            result = summary.model_dump(mode="json") if isinstance(summary, BaseModel) else summary
            statuses[str(member.job_id)] = str(result.get("status"))
            msink.finish(result=result)
            callback.on_step("group", i + 1, n)
    except BaseException as exc:
        # Members that finished keep their result; the others report the group's error.
        message = f"{type(exc).__name__}: {exc}"
        for member, msink, directory in zip(members, member_sinks, out_dirs, strict=True):
            key = str(member.job_id)
            if key in statuses:
                continue
            done = summary_on_disk(directory)
            if done is not None:
                statuses[key] = str(done.status)
                msink.finish(result=done.model_dump(mode="json"))
            else:
                statuses[key] = "error"
                msink.finish(error={"message": message})
        raise
    finally:
        pump.stop()
        for msink in member_sinks:
            with contextlib.suppress(Exception):
                msink.shutdown()
        shared.close()
        callback.on_phase_end("group")
    # The members carry their own outcomes; the group itself stopped only when asked to.
    stopped = callback.stop.is_set() or sink.stop_requested.is_set()
    return {"status": "stopped" if stopped else "succeeded", "members": statuses}
