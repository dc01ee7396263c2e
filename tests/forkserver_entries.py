"""Entries the fork server tests run in their workers (``tests/test_app_forkserver.py``).

Standard library only: a fork server that pre-imports them starts in about a second.
``record`` writes what the worker process looked like to ``out_dir/proc.json``; its run
config's seed picks what it does next: 0 returns, 1 raises, 2 sleeps until killed.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any


def record(config: Any, out_dir: Path, **_: Any) -> dict[str, Any]:
    proc = {
        "pid": os.getpid(),
        "ppid": os.getppid(),
        "pgid": os.getpgid(0),
        "sid": os.getsid(0),
        "cwd": os.getcwd(),
        "env": dict(os.environ),
        "sys_path": sys.path,
        "threads": threading.active_count(),
    }
    # written whole, then renamed: the test polls for it
    (out_dir / "proc.json.tmp").write_text(json.dumps(proc))
    os.replace(out_dir / "proc.json.tmp", out_dir / "proc.json")
    print(f"hello from job seed {config.seed}", flush=True)
    if config.seed == 1:
        raise RuntimeError("the job failed on purpose")
    if config.seed == 2:
        time.sleep(120)
    return {"status": "done"}
