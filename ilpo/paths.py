"""Where the studio keeps its data (stdlib only: the server reads it before anything heavy)."""

from __future__ import annotations

import os
from pathlib import Path


def data_dir() -> Path:
    """The studio's data directory: ``ILPO_DATA_DIR`` or ``~/.local/share/ilpo-studio``."""
    env = os.environ.get("ILPO_DATA_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "ilpo-studio"


# The committed report of the paper's claims (experiments/reproduce.py writes it).
REPRODUCTION_JSON = Path(__file__).resolve().parent / "assets" / "reproduction.json"
