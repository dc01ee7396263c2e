"""Old import paths of the modules that moved into subpackages, kept working for one release.

``import ilpo.models`` (or ``from ilpo.pipeline import run_pipeline``, or a
``"ilpo.group:run_group"``
setting) resolves to the moved module itself, the same object, so that attributes set on it are
seen by every importer. Each use warns once with the new path. ``ilpo.data`` and ``ilpo.paper``
are packages now and resolve their old names themselves.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

MOVED: dict[str, str] = {
    "ilpo.models": "ilpo.networks.vector",
    "ilpo.pixels": "ilpo.networks.pixel",
    "ilpo.envs": "ilpo.environments.registry",
    "ilpo.pong": "ilpo.environments.pong",
    "ilpo.vecenv": "ilpo.environments.vector",
    "ilpo.pixel_data": "ilpo.data.pixels",
    "ilpo.frames": "ilpo.data.frames",
    "ilpo.minari_io": "ilpo.data.minari",
    "ilpo.train": "ilpo.training.single",
    "ilpo.ensemble": "ilpo.training.ensemble",
    "ilpo.sinks": "ilpo.training.sinks",
    "ilpo.callbacks": "ilpo.training.callbacks",
    "ilpo.memory": "ilpo.training.memory",
    "ilpo.remap": "ilpo.remapping.single",
    "ilpo.remap_batched": "ilpo.remapping.batched",
    "ilpo.evaluate": "ilpo.remapping.evaluate",
    "ilpo.pipeline": "ilpo.running.pipeline",
    "ilpo.group": "ilpo.running.group",
    "ilpo.sweep": "ilpo.sweeps.runner",
    "ilpo.claims": "ilpo.paper.claims",
    "ilpo.figures": "ilpo.paper.figures",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return None

    def exec_module(self, module: ModuleType) -> None:
        new = MOVED[module.__name__]
        warnings.warn(
            f"{module.__name__} moved to {new}; the old path goes away in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        # The import system returns whatever sys.modules holds once this returns: the real module.
        sys.modules[module.__name__] = importlib.import_module(new)


def install() -> None:
    if not any(isinstance(finder, _Alias) for finder in sys.meta_path):
        sys.meta_path.append(_Alias())
