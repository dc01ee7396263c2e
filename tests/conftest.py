"""Shared fixtures: every test gets its own data directory."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _isolated_data_dir(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> Path:
    # Datasets recorded by one test are cached for the session, never in the user's directory.
    root = tmp_path_factory.getbasetemp() / "ilpo-data"
    monkeypatch.setenv("ILPO_DATA_DIR", str(root))
    return root
