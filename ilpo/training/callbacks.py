"""Progress callbacks: how a caller watches a run and stops it.

As in stable-baselines3, ``on_step`` returning False stops training: the loop raises
``TrainingStopped`` and the pipeline ends the run cleanly (``summary["status"] == "stopped"``).
"""

from __future__ import annotations

from collections.abc import Iterable


class TrainingStopped(Exception):
    """Raised inside a training loop when a callback asked to stop."""


class Callback:
    """No-op base: override what you need."""

    def on_phase_start(self, phase: str, total: int) -> None:
        """A phase (``dataset``, ``clustering``, ``pretrain``, ``latent``, ``remap``, ``eval``)
        starts; ``total`` is its number of steps (0 when unknown)."""

    def on_step(self, phase: str, step: int, total: int) -> bool:
        """Called after each step; return False to stop the run."""
        return True

    def on_phase_end(self, phase: str) -> None:
        """The phase finished."""

    def on_event(self, kind: str, message: str) -> None:
        """Something a person should see (``collapse``, ``recovered``, ``info``, ``warning``)."""


class CallbackList(Callback):
    def __init__(self, callbacks: Iterable[Callback]) -> None:
        self.callbacks = list(callbacks)

    def on_phase_start(self, phase: str, total: int) -> None:
        for cb in self.callbacks:
            cb.on_phase_start(phase, total)

    def on_step(self, phase: str, step: int, total: int) -> bool:
        # Every callback sees every step, even after one asked to stop.
        results = [cb.on_step(phase, step, total) for cb in self.callbacks]
        return all(results)

    def on_phase_end(self, phase: str) -> None:
        for cb in self.callbacks:
            cb.on_phase_end(phase)

    def on_event(self, kind: str, message: str) -> None:
        for cb in self.callbacks:
            cb.on_event(kind, message)


def stop_message(phase: str, step: int) -> str:
    """Why a run ended early: the ``stopped`` text of its summary."""
    return f"stopped by callback during {phase} at step {step}"


def check_step(callback: Callback, phase: str, step: int, total: int) -> None:
    """Calls ``on_step`` and raises ``TrainingStopped`` when it returns False."""
    if callback.on_step(phase, step, total) is False:
        raise TrainingStopped(stop_message(phase, step))
