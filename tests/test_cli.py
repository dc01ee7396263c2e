"""The command line: a run end to end, and bad input as a message with exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ilpo.cli import main

TINY = [
    "--dataset-size", "300", "--pretrain.epochs", "1", "--latent.epochs", "1",
    "--remap.steps", "40", "--remap.eval-every", "20", "--remap.final-episodes", "1",
]  # fmt: skip


def test_run_writes_summary_and_metrics(tmp_path: Path, capsys) -> None:
    code = main(["run", "--env", "CartPole-v1", "--method", "ilpo-mp", "--seed", "1", "--quiet",
                 "--out", str(tmp_path), *TINY])  # fmt: skip
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["method"] == "ilpo-mp" and summary["seed"] == 1
    assert summary["config"]["pretrain"]["epochs"] == 1
    assert (tmp_path / "metrics.jsonl").stat().st_size > 0
    assert "final return" in capsys.readouterr().out


def test_config_file_values_are_overridden_by_flags(tmp_path: Path) -> None:
    cfg = tmp_path / "run.toml"
    cfg.write_text('method = "guided"\nseed = 4\n[latent]\nepochs = 1\n[remap]\nsteps = 20\n')
    args = ["--seed", "2", "--quiet", "--out", str(tmp_path / "o"), "--dataset-size", "200",
            "--pretrain.epochs", "1", "--remap.final-episodes", "1"]  # fmt: skip
    code = main(["run", "--config", str(cfg), *args])
    assert code == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert (summary["method"], summary["seed"]) == ("guided", 2)
    assert summary["config"]["remap"]["steps"] == 20


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "NoSuchEnv-v9"], "unknown environment 'NoSuchEnv-v9'"),
        (["--env", "MountainCarContinuous-v0"], "discrete action space"),
        (["--latents", "1"], "between 2 and 256"),
        (["--latents", "many"], "integer >= 2, 'auto'"),
        (["--latent.epochs", "-3"], "--latent.epochs: Input should be greater than or equal to 1"),
        (["--remap.steps", "-1"], "--remap.steps"),
        (["--dataset", "/no/such/file.npz"], "does not exist"),
    ],
)
def test_bad_input_gets_a_clear_message_and_exit_code_2(
    tmp_path: Path, capsys, args, message
) -> None:
    code = main(["run", "--quiet", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err


def test_console_script_reports_errors_without_traceback(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("ilpo")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ilpo.cli"]
    proc = subprocess.run(
        [*cmd, "run", "--env", "Nope-v0", "--out", str(tmp_path)],
        capture_output=True, text=True, env={**os.environ}, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "unknown environment" in proc.stderr and "Traceback" not in proc.stderr


def test_dataset_record_and_list(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cp.npz"
    assert main(["dataset", "record", "--env", "CartPole-v1", "--expert", "noisy", "--noise", "0.3",
                 "--size", "150", "--seed", "2", "--out", str(out)]) == 0  # fmt: skip
    assert out.exists()
    assert main(["dataset", "info", str(out)]) == 0
    assert '"noise": 0.3' in capsys.readouterr().out


def test_expert_eval_prints_the_solved_return(capsys) -> None:
    assert main(["expert", "eval", "--env", "CartPole-v1", "--episodes", "2"]) == 0
    assert "CartPole-v1 deterministic: 500.0" in capsys.readouterr().out


def _parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    out = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out.extend(_parsers(sub))
    return out


def test_every_command_s_help_renders() -> None:
    """`ilpo expert --help` once raised TypeError: a help text's bare '%' is a format directive."""
    from app.cli import full_parser

    parsers = _parsers(full_parser())
    assert len(parsers) > 5
    for p in parsers:
        assert p.format_help()
