"""Executors (local processes, Ray) behind one interface; see ``base``."""

from __future__ import annotations

from app.executors.base import Executor, WorkerExit, WorkerSpec
from app.settings import Settings


def make_executor(settings: Settings) -> Executor:
    if settings.executor == "ray":
        from app.executors.ray_executor import RayExecutor

        return RayExecutor(settings.ray_address, settings.ray_num_cpus)
    from app.executors.local import LocalExecutor

    return LocalExecutor()


__all__ = ["Executor", "WorkerExit", "WorkerSpec", "make_executor"]
