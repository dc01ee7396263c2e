"""Ray: the same worker code as a Ray task, on a local Ray instance or a cluster.

``RAY_ADDRESS`` (or ``--ray-address``) points at a cluster, whose nodes must have the project
installed and reach the server's ``public_url``; without one, the server starts a local Ray
instance. Workers report over the ingest endpoint exactly like local ones and ship their printed
lines the same way, since the server cannot read a remote worker's stdout. Graceful stop goes
through the ingest reply (``stop: true``); ``kill`` is ``ray.cancel(force=True)``. Ray tasks end
with their driver, so a restarted server cannot adopt them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any

from app.executors.base import Executor, WorkerExit, WorkerSpec

log = logging.getLogger("app.executors.ray")

_APP_PARENT = str(Path(__file__).resolve().parents[2])


def _ray_entry(spec: dict[str, Any]) -> int:
    from app.worker import run_job

    # a local Ray instance inherits the server's environment: the job gets its own token only
    os.environ.pop("ILPO_STUDIO_TOKEN", None)

    return run_job(WorkerSpec.from_dict(spec), install_signals=False)


class RayExecutor(Executor):
    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus = num_cpus
        self._refs: dict[str, Any] = {}
        self._remote: Any = None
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
                    ray.init(address=self.address, **kwargs)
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

    def start(self, spec: WorkerSpec) -> str:
        self.warm_up()
        ref = self._remote.remote(spec.to_dict())
        key = f"ray:{ref.task_id().hex()}"
        self._refs[key] = ref
        return key

    def poll(self, ref: str) -> WorkerExit | None:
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

        obj = self._refs.get(ref)
        if obj is not None:
            ray.cancel(obj, force=True)

    def close(self) -> None:
        if self._started_ray:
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
