"""Files that are whole or absent: a reader never sees a partial write (stdlib only).

A finished run's ``summary.json`` is the marker that it finished, and a sweep's ``sweep.json``
is read while it is rewritten, so both are written here: the text goes to a temporary file in
the same directory (``os.replace`` is atomic only within one file system), is flushed to disk,
and then replaces the target in one step. A writer killed at any point leaves the old file or
none, plus at most a hidden temporary file that no reader looks at.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` so that ``path`` holds either its old content or all of it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            # Without it a crash of the machine could rename an empty file into place.
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    # The rename itself survives a crash only once the directory entry is on disk (POSIX).
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)
