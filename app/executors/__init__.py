"""Executors (local processes, Ray) behind one interface; see ``base``."""

from __future__ import annotations

from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.settings import Settings


def make_executor(settings: Settings) -> Executor:
    if settings.executor == "ray":
        from app.executors.ray_executor import RayExecutor

        return RayExecutor(settings.ray_address, settings.ray_num_cpus)
    from app.executors.local import LocalExecutor

    # the fork server imports the run pipeline up front (most jobs are runs); the analysis and
    # group entries on their first job
    return LocalExecutor(
        fork_server=settings.fork_server, data_dir=settings.data_dir, preload=(settings.pipeline,)
    )


__all__ = ["Executor", "WorkerExit", "WorkerSpec", "make_executor"]
