"""State-only data: datasets (recording from an expert, the file format, loading and the cache:
``datasets``), pixel datasets (``pixels``), frame previews for inspection (``frames``) and
Minari import and export (``minari``).

``ilpo.data`` was one module before the subpackages; its names still resolve here for one
release (``from ilpo.data import Transitions``), lazily so that importing ``ilpo.data.pixels``
does not load anything more.
"""

from __future__ import annotations

import importlib
from typing import Any


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return getattr(importlib.import_module("ilpo.data.datasets"), name)
    except AttributeError:
        raise AttributeError(f"module 'ilpo.data' has no attribute {name!r}") from None
