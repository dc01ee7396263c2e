"""The console script: ``serve`` here, everything else delegated to ``ilpo.cli``."""

from __future__ import annotations

import pytest

from app import cli
from app.settings import Settings


def test_help_lists_serve_next_to_the_library_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "serve" in out and "run" in out and "analyze" in out


def test_other_subcommands_are_delegated(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["envs"]) == 0
    assert "CartPole-v1" in capsys.readouterr().out


def test_serve_builds_settings_from_flags(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:  # type: ignore[no-untyped-def]
    seen: dict[str, object] = {}

    def fake_run(app: object, **kwargs: object) -> None:
        seen.update(kwargs)
        seen["settings"] = app.state.settings  # type: ignore[attr-defined]

    import uvicorn

    monkeypatch.setattr(uvicorn, "run", fake_run)
    monkeypatch.delenv("ILPO_STUDIO_TOKEN", raising=False)
    code = cli.main(
        [
            "serve",
            "--port",
            "9001",
            "--max-workers",
            "3",
            "--data-dir",
            str(tmp_path),
            "--executor",
            "local",
        ]
    )
    assert code == 0
    settings = seen["settings"]
    assert isinstance(settings, Settings)
    assert (settings.host, settings.port, settings.max_workers) == ("127.0.0.1", 9001, 3)
    assert settings.data_dir == tmp_path
    assert settings.resolved_database_url == f"sqlite:///{tmp_path / 'studio.db'}"
    assert seen["host"] == "127.0.0.1" and seen["port"] == 9001


def test_serve_rejects_bad_flags(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["serve", "--max-workers", "0"]) == 2
    assert "max_workers" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["serve", "--executor", "slurm"])


def test_settings_from_environment(tmp_path) -> None:  # type: ignore[no-untyped-def]
    env = {
        "ILPO_DATA_DIR": str(tmp_path),
        "DATABASE_URL": "postgresql+psycopg://u@h/db",
        "ILPO_STUDIO_TOKEN": "a-long-enough-token",
        "ILPO_STUDIO_MAX_WORKERS": "5",
        "RAY_ADDRESS": "ray://head:10001",
    }
    s = Settings.from_env(env=env, host="0.0.0.0")
    assert s.data_dir == tmp_path and s.token_value == "a-long-enough-token" and s.max_workers == 5
    assert s.resolved_database_url.startswith("postgresql")
    assert s.ray_address == "ray://head:10001"
    assert s.worker_url == "http://127.0.0.1:8000"  # a wildcard bind is reached on loopback
