"""An entry whose import starts a thread: a fork server that imports it must refuse to fork
(``tests/test_app_forkserver.py``)."""

from __future__ import annotations

import threading
import time

from forkserver_entries import record

threading.Thread(target=time.sleep, args=(3600,), name="import-time-thread", daemon=True).start()

__all__ = ["record"]
