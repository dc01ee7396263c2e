"""An entry that imports numpy, whose OpenBLAS starts a thread pool at import (on a machine
with more than one core): the fork server still forks it (``tests/test_app_forkserver.py``)."""

from __future__ import annotations

import numpy  # noqa: F401
from forkserver_entries import record

__all__ = ["record"]
