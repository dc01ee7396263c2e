"""ilpo/ and app/ type-check with mypy ([tool.mypy] in pyproject.toml), as the README's test
command runs it: a type error, an unused ``# type: ignore`` or one without an error code fails
like any other test."""

from __future__ import annotations

import os
import re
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


IGNORE = re.compile(r"#\s*type:\s*ignore\b(\[[^\]]*\])?(.*)$")


def test_every_type_ignore_says_why() -> None:
    """Issue 26: ``# type: ignore`` is left only where a library's types are wrong, and says
    so: a comment after it on its line, or a comment line right above it. A typed accessor,
    a narrowing or a Protocol replaces the others (``app.models.row_id`` for a stored row's
    ``int | None`` id)."""
    bare = []
    for path in sorted([*REPO.glob("app/**/*.py"), *REPO.glob("ilpo/**/*.py")]):
        lines = path.read_text().splitlines()
        for n, line in enumerate(lines):
            match = IGNORE.search(line)
            if match is None:
                continue
            after = match.group(2).strip()
            above = lines[n - 1].strip() if n > 0 else ""
            if not after.startswith("#") and not above.startswith("#"):
                bare.append(f"{path.relative_to(REPO)}:{n + 1}: {line.strip()}")
    assert not bare, "type: ignore without a reason:\n" + "\n".join(bare)
