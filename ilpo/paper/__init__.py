"""The paper: its published numbers (``tables``), the claim registry and verdicts (``claims``),
the checks they rest on (``checks``), Tables 1 and 2 under other settings (``variants``), the
report of REPRODUCTION.md (``report``) and its figures (``figures``).

``ilpo.paper`` was the tables' module before the subpackages; its names still resolve here for
one release (``from ilpo.paper import PAPER_TABLE1``).
"""

from __future__ import annotations

import importlib
from typing import Any


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return getattr(importlib.import_module("ilpo.paper.tables"), name)
    except AttributeError:
        raise AttributeError(f"module 'ilpo.paper' has no attribute {name!r}") from None
