"""``summary.json`` is the marker of a finished run: written atomically, read in one place."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ilpo.running.pipeline import write_summary
from ilpo.summary import SUMMARY_FILE, RunSummary, summary_on_disk, write_summary_file

ROOT = Path(__file__).resolve().parents[1]


def _summary(n: int) -> dict[str, object]:
    return {"status": "succeeded", "final_return": 1.0, "final_returns": [0.5] * n}


def test_summary_round_trips_and_a_missing_or_partial_file_reads_as_none(tmp_path: Path) -> None:
    assert summary_on_disk(tmp_path) is None
    written = write_summary(_summary(3), tmp_path)
    assert summary_on_disk(tmp_path) == written
    text = (tmp_path / SUMMARY_FILE).read_text()
    (tmp_path / SUMMARY_FILE).write_text(text[: len(text) // 2])
    assert summary_on_disk(tmp_path) is None
    # Only the target is left behind, no temporary file.
    write_summary_file(written, tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == [SUMMARY_FILE]


@pytest.mark.parametrize("old", [True, False], ids=["over-an-old-file", "first-write"])
def test_a_writer_killed_mid_write_leaves_the_old_file_or_none(tmp_path: Path, old: bool) -> None:
    """The kernel kills the writer once it has written half of the new summary (RLIMIT_FSIZE
    and SIGXFSZ, which Python ignores by default): a reader then finds the old summary whole,
    or no summary, never the half-written one."""
    if old:
        write_summary({"status": "stopped", "final_return": -3.0}, tmp_path)
    new = RunSummary(**_summary(20_000)).model_dump_json(indent=2)  # > 100 kB
    limit = len(new) // 2
    script = textwrap.dedent(
        f"""
        import resource, signal, sys
        from pathlib import Path
        from ilpo.summary import RunSummary, write_summary_file  # the writer, without torch
        summary = RunSummary(**{_summary(20_000)!r})
        signal.signal(signal.SIGXFSZ, signal.SIG_DFL)
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        write_summary_file(summary, Path(sys.argv[1]))
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == -25, proc.stderr  # killed by SIGXFSZ, mid-write
    seen = summary_on_disk(tmp_path)
    if old:
        assert seen is not None and seen.status == "stopped" and seen.final_return == -3.0
    else:
        assert seen is None and not (tmp_path / SUMMARY_FILE).exists()


def _sources() -> list[Path]:
    return sorted(p for d in ("ilpo", "app") for p in (ROOT / d).rglob("*.py"))


def test_summary_json_is_named_and_parsed_only_in_ilpo_summary() -> None:
    """Every reader goes through ``summary_on_disk`` / ``read_summary``: no other module spells
    the file's name or parses a ``RunSummary`` from JSON text itself."""
    home = ROOT / "ilpo" / "summary.py"
    offenders = []
    for path in _sources():
        if path == home:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            named = isinstance(node, ast.Constant) and node.value == SUMMARY_FILE
            parsed = (
                isinstance(node, ast.Attribute)
                and node.attr == "model_validate_json"
                and isinstance(node.value, ast.Name)
                and node.value.id == "RunSummary"
            )
            if named or parsed:
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []
