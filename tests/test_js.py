"""The dashboard's JavaScript: biome (formatter and linter, pinned in package.json), the
TypeScript checker over the `// @ts-check` modules (tsc, pinned too; tsconfig.json) and the
pure helpers' unit tests under node's built-in test runner. Skipped only without node."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NODE = shutil.which("node")
NPM = shutil.which("npm")

pytestmark = pytest.mark.skipif(
    NODE is None or NPM is None, reason="node/npm not installed: the JS checks need Node >= 18"
)


def _tool(name: str) -> Path:
    tool = REPO / "node_modules" / ".bin" / name
    if not tool.exists():  # a fresh clone: install exactly what package-lock.json pins
        done = subprocess.run(
            [str(NPM), "ci", "--no-audit", "--no-fund"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, f"npm ci failed:\n{done.stdout}\n{done.stderr}"
    return tool


def _biome() -> Path:
    return _tool("biome")


def test_biome_formats_and_lints_the_dashboard() -> None:
    done = subprocess.run(
        [str(_biome()), "ci", "--colors=off", "static/js", "tests/js"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, f"biome ci static/js tests/js:\n{done.stdout}\n{done.stderr}"


def test_tsc_type_checks_the_checked_modules() -> None:
    """`tsc --noEmit -p .`: every module with `// @ts-check` against the API types generated
    from the OpenAPI schema (static/types/api.d.ts) and the ambient ones (globals.d.ts)."""
    done = subprocess.run(
        [str(_tool("tsc")), "--noEmit", "--pretty", "false", "-p", "."],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, f"tsc --noEmit -p .:\n{done.stdout}\n{done.stderr}"


def test_every_dashboard_module_is_type_checked() -> None:
    """tsconfig.json checks only the modules that opt in (`checkJs: false`): each of
    static/js must start with `// @ts-check`, so a new module cannot slip past tsc."""
    modules = sorted((REPO / "static" / "js").rglob("*.js"))
    assert len(modules) > 50  # the glob found the dashboard
    unchecked = [
        str(m.relative_to(REPO))
        for m in modules
        if m.read_text(encoding="utf-8").splitlines()[:1] != ["// @ts-check"]
    ]
    assert not unchecked, f"modules without `// @ts-check` as their first line: {unchecked}"


def test_pure_helpers_under_node_test() -> None:
    done = subprocess.run(
        [str(NODE), "--test", "tests/js/"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, f"node --test:\n{done.stdout}\n{done.stderr}"
    assert "# fail 0" in done.stdout
