"""ilpo/ and app/ type-check with mypy ([tool.mypy] in pyproject.toml), as the README's test
command runs it: a type error, an unused ``# type: ignore`` or one without an error code fails
like any other test."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(900)
def test_mypy_reports_no_errors() -> None:
    # The repository's (ignored) cache keeps a rerun incremental: about 25 s of CPU cold, a few
    # seconds once only the changed modules are checked again.
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(REPO / ".mypy_cache")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=840,
        env=env,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Success: no issues found" in done.stdout
