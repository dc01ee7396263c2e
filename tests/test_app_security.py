"""The studio token, cross-origin refusal, path confinement and dataset uploads."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, ingest, make_settings, started
from fastapi.testclient import TestClient

from app.main import create_app
from app.security import OutsideDataDir, confine

TOKEN = "s3cret-token"


@pytest.fixture
def guarded(tmp_path: Path) -> tuple[TestClient, FakeExecutor]:
    executor = FakeExecutor()
    with TestClient(create_app(make_settings(tmp_path, token=TOKEN), executor)) as client:
        yield client, executor


def test_every_mutating_route_needs_the_token(guarded: tuple[TestClient, FakeExecutor]) -> None:
    client, _ = guarded
    # given every route of the app that is not a read (found in the schema, not listed by hand)
    paths = client.get("/openapi.json").json()["paths"]
    mutating = [
        (method.upper(), path)
        for path, ops in paths.items()
        for method in ops
        if method.upper() not in ("GET", "HEAD", "OPTIONS") and not path.startswith("/api/ingest")
    ]
    assert len(mutating) >= 9
    for method, path in mutating:
        url = (
            path.replace("{run_id}", "1").replace("{analysis_id}", "1").replace("{dataset_id}", "1")
        )
        # when called without, or with a wrong token, then 401
        assert client.request(method, url).status_code == 401, (method, path)
        assert (
            client.request(method, url, headers={"Authorization": "Bearer nope"}).status_code == 401
        )
    # and a method no route has is denied too (deny by default)
    assert client.request("PATCH", "/api/runs/1").status_code == 401
    assert client.request("PUT", "/api/anything").status_code == 401


def test_the_token_admits_and_reads_stay_open(guarded: tuple[TestClient, FakeExecutor]) -> None:
    client, executor = guarded
    assert client.get("/api/health").status_code == 200
    assert client.get("/api/runs").status_code == 200
    resp = client.post("/api/runs", json=MINIMAL_RUN, headers={"Authorization": f"Bearer {TOKEN}"})
    assert resp.status_code == 201
    alt = client.post("/api/runs", json=MINIMAL_RUN, headers={"X-ILPO-Token": TOKEN})
    assert alt.status_code == 201
    # the ingest path uses the job's token, not the studio's
    spec = started(executor, resp.json()["id"])
    assert ingest(client, spec.job_id, spec.token, {}).status_code == 200
    assert ingest(client, spec.job_id, TOKEN, {}).status_code == 401


def test_cross_origin_writes_are_refused(client: TestClient) -> None:
    evil = client.post("/api/runs", json=MINIMAL_RUN, headers={"Origin": "https://evil.example"})
    assert evil.status_code == 403
    same = client.post("/api/runs", json=MINIMAL_RUN, headers={"Origin": "http://testserver"})
    assert same.status_code == 201
    assert client.get("/api/runs", headers={"Origin": "https://evil.example"}).status_code == 200


def test_confine_keeps_paths_inside(tmp_path: Path) -> None:
    root = tmp_path / "data"
    (root / "uploads").mkdir(parents=True)
    (root / "uploads" / "a.npz").write_bytes(b"x")
    (tmp_path / "secret").write_text("no")
    (root / "link").symlink_to(tmp_path / "secret")
    assert confine(root, "uploads/a.npz") == (root / "uploads" / "a.npz").resolve()
    assert confine(root, str(root / "uploads" / "a.npz")) == (root / "uploads" / "a.npz").resolve()
    for bad in (
        "../secret",
        "/etc/passwd",
        str(tmp_path / "secret"),
        "link",
        "uploads/../../secret",
        "a\x00b",
    ):
        with pytest.raises(OutsideDataDir):
            confine(root, bad)


def dataset_bytes(
    n: int = 50, obs: int = 4, env: str = "CartPole-v1", **extra: np.ndarray
) -> bytes:
    rng = np.random.default_rng(0)
    states = rng.normal(size=(n, obs)).astype(np.float32)
    meta = {"format": "ilpo-dataset", "version": 1, "env_id": env, "size": n, "obs_shape": [obs]}
    arrays = {
        "states": states,
        "next_states": states + 0.1,
        "episodes": np.zeros(n, dtype=np.int32),
        "actions": rng.integers(0, 2, n),
        "metadata": np.array(json.dumps(meta)),
        **extra,
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def upload(client: TestClient, data: bytes, **params: str):  # type: ignore[no-untyped-def]
    return client.post(
        "/api/datasets", params=params, content=data,
        headers={"Content-Type": "application/octet-stream"},
    )  # fmt: skip


def test_upload_validates_and_registers(client: TestClient, executor: FakeExecutor) -> None:
    # when a valid dataset is uploaded
    data = dataset_bytes()
    resp = upload(client, data, name="my data.npz", env="CartPole-v1")
    # then it is registered inside the data directory
    assert resp.status_code == 201, resp.text
    ds = resp.json()
    assert ds["source"] == "upload" and ds["size"] == 50 and ds["has_actions"] is True
    assert ds["path"].startswith("uploads/my_data-") and ds["path"].endswith(".npz")
    assert client.get(f"/api/datasets/{ds['id']}").json()["sha256"] == ds["sha256"]
    assert any(d["id"] == ds["id"] for d in client.get("/api/datasets").json())
    # the same bytes again: the existing record
    again = upload(client, data, name="copy.npz")
    assert again.status_code == 200 and again.json()["id"] == ds["id"]
    # and a run can use it by its path
    run = client.post("/api/runs", json={**MINIMAL_RUN, "dataset": ds["path"]})
    assert run.status_code == 201
    # shown relative to the data directory; the worker gets the absolute path
    assert run.json()["config"]["dataset"] == ds["path"]
    spec = started(executor, run.json()["id"])
    assert Path(spec.config["dataset"]).is_absolute()
    # not while the run is active
    assert client.delete(f"/api/datasets/{ds['id']}").status_code == 409


def test_upload_of_the_wrong_shape_for_a_run(client: TestClient) -> None:
    ds = upload(client, dataset_bytes(obs=6, env="Acrobot-v1")).json()
    resp = client.post("/api/runs", json={**MINIMAL_RUN, "dataset": ds["path"]})
    assert resp.status_code == 422 and "do not fit CartPole-v1" in resp.json()["detail"][0]["msg"]


def test_bad_uploads_are_refused_with_the_reason(client: TestClient) -> None:
    assert upload(client, b"").status_code == 422
    garbage = upload(client, b"not a zip at all" * 100)
    assert garbage.status_code == 422 and "npz" in garbage.json()["detail"][0]["msg"]
    wrong_env = upload(client, dataset_bytes(), env="Acrobot-v1")
    assert wrong_env.status_code == 422
    assert "CartPole-v1" in wrong_env.json()["detail"][0]["msg"]
    no_meta = io.BytesIO()
    np.savez(no_meta, states=np.zeros((3, 4), np.float32))
    missing = upload(client, no_meta.getvalue())
    assert missing.status_code == 422 and "missing arrays" in missing.json()["detail"][0]["msg"]
    assert list((client.app.state.settings.data_dir / "uploads").iterdir()) == []  # type: ignore[attr-defined]


class Boom:
    """Unpickling this would create a file: proof that nothing is unpickled."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (Path.touch, (Path(self.marker),))


def test_pickles_in_an_upload_are_never_loaded(client: TestClient, tmp_path: Path) -> None:
    marker = tmp_path / "unpickled"
    evil = np.empty(1, dtype=object)
    evil[0] = Boom(str(marker))
    resp = upload(client, dataset_bytes(extra=evil))
    assert resp.status_code == 422
    assert not marker.exists()
    evil_states = io.BytesIO()
    np.savez(
        evil_states,
        states=evil,
        next_states=evil,
        episodes=np.zeros(1, np.int32),
        metadata=np.array("{}"),
    )
    assert upload(client, evil_states.getvalue()).status_code == 422
    assert not marker.exists()


def test_upload_size_limit_is_413(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, upload_limit=2048)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        resp = upload(client, b"x" * 5000)
        assert resp.status_code == 413

        def chunks():  # no Content-Length: the limit holds while streaming
            for _ in range(10):
                yield b"y" * 1000

        streamed = client.post(
            "/api/datasets", content=chunks(), headers={"Content-Type": "application/octet-stream"}
        )
        assert streamed.status_code == 413
        assert list((settings.data_dir / "uploads").iterdir()) == []


def test_archive_that_inflates_too_much_is_refused(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, upload_limit=4096)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("states.npy", b"\0" * 200_000)  # compresses to a few hundred bytes
    with TestClient(create_app(settings, FakeExecutor())) as client:
        resp = upload(client, buf.getvalue())
        assert resp.status_code == 422 and "unpacks to" in resp.json()["detail"][0]["msg"]


def test_delete_dataset(client: TestClient) -> None:
    ds = upload(client, dataset_bytes()).json()
    path = client.app.state.settings.data_dir / ds["path"]  # type: ignore[attr-defined]
    assert path.is_file()
    assert client.delete(f"/api/datasets/{ds['id']}").status_code == 204
    assert not path.exists()
    assert client.get(f"/api/datasets/{ds['id']}").status_code == 404


def test_cached_recordings_are_listed(client: TestClient) -> None:
    cache = client.app.state.settings.data_dir / "datasets"  # type: ignore[attr-defined]
    cache.mkdir(parents=True)
    (cache / "CartPole-v1-deterministic-n50-seed0.npz").write_bytes(dataset_bytes())
    listed = client.get("/api/datasets").json()
    assert [d["source"] for d in listed] == ["cache"]
    assert listed[0]["path"] == "datasets/CartPole-v1-deterministic-n50-seed0.npz"
    assert len(client.get("/api/datasets").json()) == 1  # listed once, not re-registered


def test_refused_requests_change_nothing(guarded: tuple[TestClient, FakeExecutor]) -> None:
    client, executor = guarded
    assert client.post("/api/runs", json=MINIMAL_RUN).status_code == 401
    assert client.post("/api/runs/external", json={"name": "x"}).status_code == 401
    assert client.get("/api/runs").json()["total"] == 0
    assert not executor.specs
