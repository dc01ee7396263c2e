"""Ray: the same worker code on a local Ray instance or on a cluster that outlives the server.

Without ``RAY_ADDRESS`` (or ``--ray-address``) the server starts a local Ray instance and runs
each job as a Ray task; the instance, and so its tasks, end with the server.

With the address of a running cluster each job runs in a **detached, named actor** (namespace
``ilpo-studio``, name ``ilpo-job-<studio>-<job>-<nonce>``, stored as the job's worker reference):
it keeps training when the server stops. Its ``StudioSink`` then buffers points and retries;
the restarted server adopts the actor by name (``ray.get_actor``), the sink delivers what it
held (same ``seq``: nothing twice), and a job that ended meanwhile delivers its result then.
The actor stays alive after its job until the server has read its exit code, then is killed.
Cluster nodes need the project installed and must reach the server's ``public_url``.

Workers report over the ingest endpoint exactly like local ones and ship their printed lines,
since the server cannot read a remote worker's stdout. Graceful stop goes through the ingest
reply (``stop: true``); ``kill`` is ``ray.cancel(force=True)`` or ``ray.kill``.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import secrets
import signal
import threading
from pathlib import Path
from typing import Any

from app.executors.base import Executor, WorkerExit, WorkerSpec

log = logging.getLogger("app.executors.ray")

_APP_PARENT = str(Path(__file__).resolve().parents[2])


NAMESPACE = "ilpo-studio"
ACTOR_PREFIX = "ray:actor:"
DETACHED_REPORT_TIMEOUT = 7 * 24 * 3600.0
"""A detached worker keeps its last points and result for a server that comes back (7 days)."""


def _ray_entry(spec: dict[str, Any]) -> int:
    from app.worker import run_job

    # a local Ray instance inherits the server's environment: the job gets its own token only
    os.environ.pop("ILPO_STUDIO_TOKEN", None)

    return run_job(WorkerSpec.from_dict(spec), install_signals=False)


class JobActor:
    """One job in a detached actor: trains on a thread, answers ``exit_code`` meanwhile."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self._code: int | None = None
        self._thread = threading.Thread(target=self._run, args=(spec,), daemon=True)
        self._thread.start()

    def _run(self, spec: dict[str, Any]) -> None:
        code = 1
        try:
            code = _ray_entry(spec)
        finally:
            self._code = code

    def exit_code(self) -> int | None:
        """None while the job runs."""
        return self._code


class RayExecutor(Executor):
    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus = num_cpus
        self.detached = self.address is not None
        self.workers_outlive_server = self.detached
        self._refs: dict[str, Any] = {}
        self._actors: dict[str, Any] = {}
        self._pending: dict[str, Any] = {}
        """Actor reference -> the outstanding ``exit_code`` call of the last poll."""
        self._remote: Any = None
        self._actor_cls: Any = None
        self._started_ray = False
        self._lock = threading.Lock()

    def warm_up(self) -> None:
        with self._lock:
            if self._remote is not None:
                return
            # Ray's C++ failure-signal handler would turn the server's SIGTERM into an abort
            # before the graceful shutdown (and ray.shutdown) runs. Read when ray is imported.
            os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
            import ray

            if not ray.is_initialized():
                kwargs: dict[str, Any] = dict(
                    include_dashboard=False, log_to_driver=False, configure_logging=False
                )
                if self.address:
                    ray.init(address=self.address, namespace=NAMESPACE, **kwargs)
                else:
                    pythonpath = os.pathsep.join(
                        p for p in (_APP_PARENT, os.environ.get("PYTHONPATH")) if p
                    )
                    # Ray's processes copy this environment: the studio token stays out of it
                    token = os.environ.pop("ILPO_STUDIO_TOKEN", None)
                    try:
                        ray.init(
                            num_cpus=self.num_cpus,
                            runtime_env={"env_vars": {"PYTHONPATH": pythonpath}},
                            **kwargs,
                        )
                    finally:
                        if token is not None:
                            os.environ["ILPO_STUDIO_TOKEN"] = token
                self._started_ray = True
            self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_entry)
            # max_concurrency: ``exit_code`` is answered while the job's thread trains
            remote = ray.remote(num_cpus=1, max_restarts=0, max_concurrency=4)
            self._actor_cls = remote(JobActor)

    def start(self, spec: WorkerSpec) -> str:
        self.warm_up()
        if self.detached:
            return self._start_actor(spec)
        ref = self._remote.remote(spec.to_dict())
        key = f"ray:{ref.task_id().hex()}"
        self._refs[key] = ref
        return key

    def _start_actor(self, spec: WorkerSpec) -> str:
        studio = hashlib.sha256(spec.data_dir.encode()).hexdigest()[:8]
        name = f"ilpo-job-{studio}-{spec.job_id}-{secrets.token_hex(3)}"
        spec = spec.model_copy(update={"report_timeout": DETACHED_REPORT_TIMEOUT})
        actor = self._actor_cls.options(name=name, namespace=NAMESPACE, lifetime="detached").remote(
            spec.to_dict()
        )
        ref = ACTOR_PREFIX + name
        self._actors[ref] = actor
        return ref

    def adopt(self, ref: str, job_id: int) -> bool:
        """A detached actor of a previous server: found by name on the cluster."""
        if not (self.detached and ref.startswith(ACTOR_PREFIX)):
            return False
        self.warm_up()
        import ray

        try:
            self._actors[ref] = ray.get_actor(ref.removeprefix(ACTOR_PREFIX), namespace=NAMESPACE)
        except ValueError:  # no such actor: it died (node lost) or was killed
            return False
        return True

    def _poll_actor(self, ref: str) -> WorkerExit | None:
        import ray
        from ray import exceptions as rex

        actor = self._actors.get(ref)
        if actor is None:
            return WorkerExit(None, "the Ray actor is unknown to this server", crashed=True)
        pending = self._pending.get(ref)
        if pending is None:
            pending = self._pending[ref] = actor.exit_code.remote()
        ready, _ = ray.wait([pending], timeout=0)
        if not ready:
            return None
        del self._pending[ref]
        try:
            code = ray.get(pending)
        except rex.RayError as exc:  # the actor died: its node was lost, OOM, ray.kill
            self._actors.pop(ref, None)
            return WorkerExit(
                None, f"the Ray actor died: {type(exc).__name__}: {exc}", crashed=True
            )
        if code is None:
            return None
        self._actors.pop(ref, None)
        with contextlib.suppress(Exception):
            ray.kill(actor)  # its job is over and reported: free its CPU
        return WorkerExit(int(code), f"the Ray actor's job returned {code}", crashed=False)

    def poll(self, ref: str) -> WorkerExit | None:
        if ref.startswith(ACTOR_PREFIX):
            return self._poll_actor(ref)
        import ray
        from ray import exceptions as rex

        obj = self._refs.get(ref)
        if obj is None:
            return WorkerExit(None, "the Ray task is unknown to this server", crashed=True)
        ready, _ = ray.wait([obj], timeout=0)
        if not ready:
            return None
        del self._refs[ref]
        try:
            code = int(ray.get(obj))
        except rex.TaskCancelledError:
            return WorkerExit(None, "the Ray task was cancelled (forced)", crashed=True)
        except rex.RayTaskError as exc:
            return WorkerExit(1, f"the Ray task raised: {exc}")
        except rex.RayError as exc:  # worker crashed, out of memory, node died
            return WorkerExit(
                None, f"the Ray worker died: {type(exc).__name__}: {exc}", crashed=True
            )
        return WorkerExit(code, f"the Ray task returned {code}", crashed=False)

    def terminate(self, ref: str) -> None:
        # Nothing to do: the stop request reaches the worker in its next ingest reply.
        return None

    def kill(self, ref: str) -> None:
        import ray

        if ref.startswith(ACTOR_PREFIX):
            actor = self._actors.get(ref)
            if actor is not None:
                ray.kill(actor)  # the next poll sees it dead: crashed, or cancelled
            return
        obj = self._refs.get(ref)
        if obj is not None:
            ray.cancel(obj, force=True)

    def close(self) -> None:
        if self._started_ray and self.detached:
            import ray

            ray.shutdown()  # disconnects this driver; the detached actors keep running
            self._started_ray = False
            log.info("ray: disconnected from %s (its job actors keep running)", self.address)
        elif self._started_ray:
            import ray

            spawned = _descendants(os.getpid())
            raylets = {pid for pid, _ in spawned if _comm(pid) == "raylet"}
            # What the raylet started (per-node agents, idle workers) can outlive ray.shutdown
            # (orphaned, waiting on the dead GCS): end it first.
            for pid, started in spawned:
                if _ppid(pid) in raylets and _start_time(pid) == started:
                    with contextlib.suppress(ProcessLookupError, PermissionError):
                        os.kill(pid, signal.SIGKILL)
            ray.shutdown()
            self._started_ray = False
            leftovers = [(p, t) for p, t in spawned if _start_time(p) == t]
            for pid, _ in leftovers:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
            log.info("ray: shut down (%d leftover processes ended)", len(leftovers))
        self._remote = None
        self._actor_cls = None


def _start_time(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[19]
    except (OSError, IndexError):
        return None


def _comm(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None


def _ppid(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _descendants(root: int) -> list[tuple[int, str]]:
    """(pid, start time) of every process below ``root`` (Linux /proc; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[-1].split()
            children.setdefault(int(fields[1]), []).append(int(entry.name))
        except (OSError, IndexError, ValueError):
            continue
    out: list[tuple[int, str]] = []
    stack = list(children.get(root, []))
    while stack:
        pid = stack.pop()
        started = _start_time(pid)
        if started is not None:
            out.append((pid, started))
        stack.extend(children.get(pid, []))
    return out
