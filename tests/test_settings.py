"""app.settings on pydantic-settings: every environment variable that worked before still
does, an empty one is unset, and the token is a secret that never prints (repr, logs, any
GET under /api)."""

from __future__ import annotations

import logging
import typing
from pathlib import Path
from typing import Any, get_args

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, make_settings
from fastapi.testclient import TestClient
from pydantic import SecretStr

from app.main import create_app
from app.settings import Settings

TOKEN = "tok-3f9a-never-shown"
CONVENTIONAL = {
    "data_dir": "ILPO_DATA_DIR",
    "database_url": "DATABASE_URL",
    "ray_address": "RAY_ADDRESS",
}


def env_name(field: str) -> str:
    """The variable each field was read from before pydantic-settings (ILPO_STUDIO_TOKEN
    included: it is the prefix's)."""
    return CONVENTIONAL.get(field, f"ILPO_STUDIO_{field.upper()}")


def sample(field: str, annotation: Any, default: Any) -> tuple[str, Any]:
    """A valid value other than the default, as the variable's text and the parsed value."""
    if typing.get_origin(annotation) is typing.Literal:
        value = next(v for v in get_args(annotation) if v != default)
        return value, value
    options = [a for a in get_args(annotation) if a is not type(None)] or [annotation]
    kind = options[0]
    if kind is bool:
        return "1", True
    if kind is int:
        value = (default or 1) + 1
        return str(value), value
    if kind is float:
        value = (default or 1.0) * 2
        return str(value), value
    if kind is Path:
        return f"/tmp/{field}", Path(f"/tmp/{field}")
    if kind is SecretStr:
        return TOKEN, TOKEN
    if field == "allowed_hosts":
        return "studio.lab, 10.1.2.3", ("studio.lab", "10.1.2.3")
    return f"value-of-{field}", f"value-of-{field}"


@pytest.mark.parametrize("field", list(Settings.model_fields))
def test_every_field_is_read_from_the_variable_it_was_read_from_before(field: str) -> None:
    info = Settings.model_fields[field]
    default = None if info.default_factory else info.default
    text, expected = sample(field, info.annotation, default)
    settings = Settings.from_env(env={env_name(field): text})
    value = getattr(settings, field)
    if isinstance(value, SecretStr):
        value = value.get_secret_value()
    assert value == expected, env_name(field)


def test_only_the_studios_variables_are_read() -> None:
    # a field's bare name is no variable (DATA_DIR, TOKEN, HOST belong to other programs)
    s = Settings.from_env(env={"DATA_DIR": "/y", "TOKEN": "t", "HOST": "0.0.0.0", "PORT": "1"})
    assert s.data_dir != Path("/y") and s.token is None and s.host == "127.0.0.1"
    assert s.port == 8000
    # unknown ILPO_STUDIO_ variables (the workers' ingest token, say) are not settings
    Settings.from_env(env={"ILPO_STUDIO_INGEST_TOKEN": "x", "ILPO_STUDIO_NO_SUCH": "1"})


def test_empty_variables_are_unset_and_overrides_win(tmp_path: Path) -> None:
    env = {"ILPO_STUDIO_TOKEN": "", "ILPO_STUDIO_PORT": "", "ILPO_STUDIO_MAX_WORKERS": "7"}
    s = Settings.from_env(env=env, port=None, data_dir=tmp_path)
    assert s.token is None and s.port == 8000 and s.max_workers == 7 and s.data_dir == tmp_path
    assert Settings.from_env(env=env, max_workers=3).max_workers == 3
    assert Settings.from_env(env={}, token="").token is None  # an empty token is no token


def test_the_process_environment_is_read_without_a_mapping(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("ILPO_STUDIO_TOKEN", TOKEN)
    monkeypatch.setenv("ILPO_STUDIO_MAX_WORKERS", "9")
    s = Settings.from_env()
    assert s.token_value == TOKEN and s.max_workers == 9
    assert Settings.from_env(env={}).token is None  # a mapping replaces it


def test_the_token_never_prints_in_reprs_or_dumps() -> None:
    s = Settings.from_env(env={"ILPO_STUDIO_TOKEN": TOKEN})
    assert s.token_value == TOKEN
    for text in (repr(s), str(s), s.model_dump_json(), str(s.model_dump()), f"{s.token}"):
        assert TOKEN not in text


def test_the_token_is_in_no_reply_nor_log(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    executor = FakeExecutor()
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with TestClient(create_app(make_settings(tmp_path, token=TOKEN), executor)) as client:
        run = client.post("/api/runs", json=MINIMAL_RUN, headers=auth)
        assert run.status_code == 201, run.text
        assert client.post("/api/runs", json=MINIMAL_RUN).status_code == 401  # it guards
        paths = client.get("/openapi.json").json()["paths"]
        replies = [client.get("/openapi.json").text]
        for path, ops in paths.items():
            if "get" not in ops or "{" in path or path.endswith("stream"):
                continue  # the streams never end; the others are per-item reads
            replies.append(client.get(path).text)
        replies.append(client.get(f"/api/runs/{run.json()['id']}").text)
        health = client.get("/api/health").json()
    assert len(replies) > 5
    for reply in replies:
        assert TOKEN not in reply
    assert TOKEN not in caplog.text
    assert health["native"]["path"] in ("native", "torch")
