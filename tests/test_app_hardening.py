"""Regressions of issue 9 (security and input validation): trusted hosts and Origin, one rule
for non-finite numbers, uploads validated from their headers in bounded memory, 4xx instead
of 500 for bad input, tokens and paths kept out of workers and replies, the OpenAPI document.
"""

from __future__ import annotations

import io
import json
import os
import stat
import sys
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, Server, ingest, serving, started, wait_for
from fastapi.testclient import TestClient
from test_app_security import dataset_bytes, upload

from app import cli
from app.executors.base import WorkerSpec
from app.executors.local import LocalExecutor
from app.settings import Settings
from app.wire import MAX_KEYS

BIG = 2**63  # one past the largest 64-bit integer


def running(client: TestClient, executor: FakeExecutor) -> tuple[int, str]:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    return run["id"], started(executor, run["id"]).token


def external(client: TestClient, **headers: str) -> httpx.Response:
    return client.post("/api/runs/external", json={"name": "x"}, headers=headers)


# ----------------------------------------------------------------------------- item 1


def test_dns_rebinding_host_is_refused_for_reads_and_writes(client: TestClient) -> None:
    # given a run, and a page on evil.example that rebound its name to the studio's address
    run_id = external(client).json()["run"]["id"]
    client.post(f"/api/runs/{run_id}/cancel")
    evil = {"Host": "evil.example:8000", "Origin": "http://evil.example:8000"}
    # then it can neither create, delete nor read
    assert external(client, **evil).status_code == 400
    assert client.delete(f"/api/runs/{run_id}", headers=evil).status_code == 400
    assert client.get("/api/runs", headers={"Host": "evil.example:8000"}).status_code == 400
    assert client.get(f"/api/runs/{run_id}").status_code == 200  # still there
    assert client.get("/api/runs").json()["total"] == 1


def test_origin_null_and_foreign_origins_are_refused_on_mutations(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, _ = running(client, executor)
    # a sandboxed iframe sends Origin: null
    assert client.post(f"/api/runs/{run_id}/cancel", headers={"Origin": "null"}).status_code == 403
    resp = client.post(
        "/api/datasets",
        content=dataset_bytes(),
        headers={"Origin": "null", "Content-Type": "text/plain"},
    )
    assert resp.status_code == 403
    # another site, or another port of a trusted host, is another origin
    for origin in ("http://evil.example", "http://localhost:3000", "file://", "http://[::1"):
        assert external(client, Origin=origin).status_code == 403, origin
    assert client.get(f"/api/runs/{run_id}").json()["cancel_requested"] is False
    # the studio's own pages (a trusted host on its port) and scripts (no Origin) are fine
    assert external(client, Origin="http://testserver").status_code == 201
    assert external(client, Origin="http://localhost").status_code == 201
    assert external(client).status_code == 201


def test_uploads_only_as_the_declared_binary_type(client: TestClient) -> None:
    data = dataset_bytes()
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "application/json"):
        resp = client.post("/api/datasets", content=data, headers={"Content-Type": ctype})
        assert resp.status_code == 415, ctype
    assert client.post("/api/datasets", content=data).status_code == 415  # no type
    assert upload(client, data).status_code == 201
    assert list((client.app.state.settings.data_dir / "uploads").glob(".upload-*")) == []  # type: ignore[attr-defined]


def test_trusted_hosts_defaults_and_settings() -> None:
    default = Settings.from_env(env={})
    assert default.trusted_hosts == {"localhost", "127.0.0.1", "::1"}
    lan = Settings.from_env(env={}, host="10.0.0.5", public_url="http://studio.lab:8000")
    assert {"10.0.0.5", "studio.lab", "localhost"} <= lan.trusted_hosts
    assert "0.0.0.0" not in Settings.from_env(env={}, host="0.0.0.0").trusted_hosts
    named = Settings.from_env(env={"ILPO_STUDIO_ALLOWED_HOSTS": "studio.lab, 127.0.0.1"})
    assert named.trusted_hosts == {"studio.lab", "127.0.0.1"}


@pytest.fixture(scope="module")
def real_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One real server for this module's tests that need the process (its Host guard, its
    memory); none of them changes what another checks."""
    with serving(tmp_path_factory.mktemp("real") / "data", fake=True) as server:
        yield server


def test_real_server_answers_loopback_names_only(real_server: Server) -> None:
    server = real_server
    port = server.port
    with httpx.Client(timeout=10) as http:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}"):
            resp = http.post(
                f"{server.url}/api/runs/external", json={"name": "ok"}, headers={"Host": host}
            )
            assert resp.status_code == 201, host
        ipv6 = http.get(f"{server.url}/api/health", headers={"Host": f"[::1]:{port}"})
        assert ipv6.status_code == 200
        evil = {"Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"}
        assert (
            http.post(f"{server.url}/api/runs/external", json={}, headers=evil).status_code == 400
        )
        assert http.get(f"{server.url}/api/health", headers=evil).status_code == 400


# ----------------------------------------------------------------------------- item 4


def test_non_finite_values_are_refused_at_ingest(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id, token = running(client, executor)
    headers = {"Authorization": f"Bearer {token}"}
    for literal in ("Infinity", "-Infinity", "NaN"):
        body = f'{{"points": [{{"step": 1, "metrics": {{"latent/unique_latents": {literal}}}}}]}}'
        resp = client.post(f"/api/ingest/{run_id}", content=body, headers=headers)
        assert resp.status_code == 422, literal
        assert resp.json()["detail"][0]["loc"][:2] == ["body", "points"]
    event = {"events": [{"kind": "info", "message": "m", "time": float("nan")}]}
    resp = client.post(
        f"/api/ingest/{run_id}", content=json.dumps(event), headers=headers
    )  # json.dumps writes NaN
    assert resp.status_code == 422
    result = client.post(
        f"/api/ingest/{run_id}", content='{"result": {"x": [1, Infinity]}}', headers=headers
    )
    assert result.status_code == 422 and "result" in result.json()["detail"][0]["loc"]
    # nothing was stored; a null is the way to say "no value"
    assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == 0
    ok = ingest(client, run_id, token, {"points": [{"step": 1, "metrics": {"a": None}}]})
    assert ok.status_code == 200
    assert client.get(f"/api/runs/{run_id}/metrics").json()["series"]["a"]["values"] == [None]


def test_non_finite_request_bodies_are_refused(client: TestClient) -> None:
    created = client.post(
        "/api/runs/external",
        content='{"name": "x", "config": {"lr": Infinity}}',
        headers={"Content-Type": "application/json"},
    )
    assert created.status_code == 422
    run = client.post(
        "/api/runs",
        content=json.dumps({**MINIMAL_RUN, "latent": {"lr": float("inf")}}),
        headers={"Content-Type": "application/json"},
    )
    assert run.status_code == 422
    assert client.get("/api/runs").json()["total"] == 0


def test_streams_survive_a_non_finite_batch(client: TestClient, executor: FakeExecutor) -> None:
    run_id, token = running(client, executor)
    sub_count = client.app.state.studio.broker.subscribers  # type: ignore[attr-defined]
    headers = {"Authorization": f"Bearer {token}"}
    codes: list[int] = []

    def worker() -> None:
        wait_for(lambda: sub_count(run_id) >= 1)
        bad = '{"seq": 1, "points": [{"step": 1, "metrics": {"latent/unique_latents": Infinity}}]}'
        codes.append(client.post(f"/api/ingest/{run_id}", content=bad, headers=headers).status_code)
        for seq, body in enumerate(
            [
                {"points": [{"step": 2, "metrics": {"latent/unique_latents": 2}}]},
                {"progress": {"phase": "latent", "step": 1, "total": 4}},
                {"result": {"status": "succeeded"}},
            ],
            start=2,
        ):
            codes.append(ingest(client, run_id, token, {"seq": seq, **body}).status_code)
        executor.exit(run_id, 0)

    thread = threading.Thread(target=worker)
    thread.start()
    text = client.get(f"/api/runs/{run_id}/stream").text
    thread.join()
    assert codes == [422, 200, 200, 200]
    assert "Infinity" not in text and "NaN" not in text
    names = [block.split("\n")[0] for block in text.split("\n\n") if block.startswith("event:")]
    assert names[0] == "event: hello" and names[-1] == "event: end"
    assert "event: metrics" in names and "event: progress" in names


def test_stored_non_finite_values_are_null_in_every_reply(
    client: TestClient, executor: FakeExecutor
) -> None:
    # given non-finite values already in the database (rows written before this rule)
    run_id, token = running(client, executor)
    point = {"step": 1, "metrics": {"latent/unique_latents": 1.0, "b": 2.0}}
    ingest(client, run_id, token, {"points": [point]})
    db = client.app.state.studio.db  # type: ignore[attr-defined]
    with db.engine.begin() as conn:
        conn.exec_driver_sql("UPDATE metric_point SET value = 9e999")
        conn.exec_driver_sql("UPDATE metric_series SET last_value = 9e999, vmax = 9e999")
    client.app.state.studio.writer.forget(run_id)  # type: ignore[attr-defined]
    # then REST, the exports and the SSE hello write null, never bare Infinity
    assert client.get(f"/api/runs/{run_id}/metrics").json()["series"]["b"]["values"] == [None]
    keys = client.get(f"/api/runs/{run_id}/metrics/keys").json()
    assert {k["last_value"] for k in keys} == {None}
    assert client.get(f"/api/runs/{run_id}").json()["live"]["unique_latents"] is None
    exported = client.get(f"/api/runs/{run_id}/metrics/export", params={"format": "json"})
    assert json.loads(exported.text)["series"]["b"] == [[1, None]]  # strict JSON parses
    assert "Infinity" not in exported.text
    csv = client.get(f"/api/runs/{run_id}/metrics/export", params={"format": "csv"}).text
    assert "1,b,\r\n" in csv and "inf" not in csv
    ingest(client, run_id, token, {"result": {"status": "succeeded"}})
    executor.exit(run_id, 0)
    wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "succeeded")
    hello = client.get(f"/api/runs/{run_id}/stream").text
    assert "Infinity" not in hello and '"last_value":null' in hello


# ----------------------------------------------------------------------------- item 5


def npy_header(shape: tuple[int, ...], dtype: str) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()  # magic and header


def zeros_npz(n: int, obs: int = 4, chunk_rows: int = 1 << 18) -> bytes:
    """A valid dataset of zeros, written in chunks (the test process never holds it)."""
    meta = {"format": "ilpo-dataset", "version": 1, "size": n, "obs_shape": [obs]}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, shape, dtype in (
            ("states", (n, obs), "<f4"),
            ("next_states", (n, obs), "<f4"),
            ("episodes", (n,), "<i4"),
        ):
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                fh.write(npy_header(shape, dtype))
                row = np.dtype(dtype).itemsize * (obs if len(shape) == 2 else 1)
                left = n
                while left:
                    take = min(chunk_rows, left)
                    fh.write(bytes(take * row))
                    left -= take
        meta_buf = io.BytesIO()
        np.save(meta_buf, np.array(json.dumps(meta)))
        zf.writestr("metadata.npy", meta_buf.getvalue())
    return buf.getvalue()


def peak_rss(pid: int) -> int:
    """VmHWM: the process's peak resident memory so far, in bytes."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_upload_memory_stays_bounded_by_a_chunk_not_the_dataset(real_server: Server) -> None:
    # given a compressible dataset that holds 2 x 128 MiB of states
    n = 8 << 20
    data = zeros_npz(n)
    assert len(data) < 2 << 20
    # (the module's server: the loopback test before sent it a few tiny requests, far below
    # the warm-up uploads' peak, so the peak measured after them is this upload's own)
    server = real_server
    assert server.proc is not None
    for _ in range(2):  # warm up the upload path (imports, numpy)
        assert upload_raw(server, dataset_bytes()).status_code in (200, 201)
    before = peak_rss(server.proc.pid)
    # when it is uploaded
    resp = upload_raw(server, data, timeout=120)
    # then it is accepted, and the server's peak memory grew by far less than the data
    assert resp.status_code == 201, resp.text
    assert resp.json()["size"] == n and resp.json()["n_episodes"] == 1
    grown = peak_rss(server.proc.pid) - before
    assert grown < 64 << 20, f"peak RSS grew by {grown >> 20} MiB for {2 * n * 16 >> 20} MiB"


def upload_raw(server: Server, data: bytes, timeout: float = 30) -> httpx.Response:
    return server.http.post(
        "/api/datasets",
        content=data,
        headers={"Content-Type": "application/octet-stream"},
        timeout=timeout,
    )


def test_absurd_headers_and_foreign_members_are_refused_before_loading(
    client: TestClient,
) -> None:
    # a header declaring 14.6 TiB in a few bytes
    huge = io.BytesIO()
    with zipfile.ZipFile(huge, "w") as zf:
        zf.writestr("states.npy", npy_header((2**40, 4), "<f4") + b"\0" * 64)
    resp = upload(client, huge.getvalue())
    assert resp.status_code == 422 and "declares" in resp.json()["detail"][0]["msg"]
    # a member that is not .npy (np.load would hand it over as bytes)
    odd = io.BytesIO()
    with zipfile.ZipFile(odd, "w") as zf:
        for name in ("states", "next_states", "episodes", "metadata"):
            zf.writestr(name, b"not an array")
    resp = upload(client, odd.getvalue(), name="mine.npz")
    assert resp.status_code == 422 and "is not a .npy array" in resp.json()["detail"][0]["msg"]
    # messages name the user's file, never the temporary one
    assert "mine.npz" in resp.json()["detail"][0]["msg"]
    assert ".upload-" not in resp.text


# ----------------------------------------------------------------------------- item 6


@pytest.mark.parametrize(
    "body",
    [
        {"points": [{"step": BIG, "metrics": {"a": 1.0}}]},
        {"points": [{"step": -BIG - 1, "metrics": {"a": 1.0}}]},
        {"seq": BIG},
        {"progress": {"phase": "latent", "step": BIG}},
        {"progress": {"phase": "latent", "step": 1, "total": BIG}},
        {"points": [{"step": 1, "metrics": {f"k{i}": 1.0 for i in range(MAX_KEYS + 1)}}]},
        {"points": [{"step": s, "metrics": {f"k{s}": 1.0}} for s in range(MAX_KEYS + 1)]},
    ],
    ids=["step", "step-low", "seq", "progress-step", "progress-total", "keys", "batch-keys"],
)
def test_out_of_range_batches_are_422(
    client: TestClient, executor: FakeExecutor, body: dict[str, Any]
) -> None:
    run_id, token = running(client, executor)
    resp = ingest(client, run_id, token, body)
    assert resp.status_code == 422, resp.text
    assert isinstance(resp.json()["detail"], list)
    assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == 0


def test_out_of_range_query_integers_are_422(client: TestClient, executor: FakeExecutor) -> None:
    run_id, _ = running(client, executor)
    for url in (
        f"/api/runs?offset={BIG}",
        f"/api/analyses?offset={BIG}",
        f"/api/runs/{run_id}/metrics?after={BIG}",
        f"/api/runs/{run_id}/metrics?before={BIG}",
        f"/api/runs/{run_id}/metrics?after={-BIG - 1}",
        f"/api/runs/{run_id}/events?after={BIG}",
        f"/api/runs/{run_id}/logs?offset={BIG}",
    ):
        resp = client.get(url)
        assert resp.status_code == 422, url
        assert resp.json()["detail"][0]["loc"][0] == "query"
    largest = 2**63 - 1
    assert client.get(f"/api/runs/{run_id}/metrics?after={largest}").status_code == 200
    assert client.get(f"/api/runs?offset={largest}").json()["items"] == []


def test_long_path_components_are_422(client: TestClient) -> None:
    for path in ("a" * 300, "uploads/" + "b" * 256 + ".npz", "c/" * 3000):
        resp = client.post("/api/runs", json={**MINIMAL_RUN, "dataset": path})
        assert resp.status_code == 422, path[:20]
        assert resp.json()["detail"][0]["loc"] == ["body", "dataset"]


def npz_with_metadata(**meta: Any) -> bytes:
    n = 10
    states = np.zeros((n, 4), np.float32)
    full = {"format": "ilpo-dataset", "version": 1, **meta}
    buf = io.BytesIO()
    np.savez(
        buf,
        states=states,
        next_states=states,
        episodes=np.zeros(n, np.int32),
        metadata=np.array(json.dumps(full)),
    )
    return buf.getvalue()


@pytest.mark.parametrize(
    "meta",
    [
        {"version": None},
        {"version": [1]},
        {"size": [10]},
        {"obs_shape": 4},
        {"env_id": ["CartPole-v1"]},
        {"noise": "loud"},
        {"created": "yesterday"},
    ],
    ids=["version-null", "version-list", "size-list", "obs-int", "env-list", "noise", "created"],
)
def test_metadata_of_the_wrong_type_is_422_and_leaves_no_file(
    client: TestClient, meta: dict[str, Any]
) -> None:
    resp = upload(client, npz_with_metadata(**meta))
    assert resp.status_code == 422, resp.text
    field = next(iter(meta))
    assert f"metadata field {field}" in resp.json()["detail"][0]["msg"]
    assert list((client.app.state.settings.data_dir / "uploads").iterdir()) == []  # type: ignore[attr-defined]
    assert client.get("/api/datasets").json() == []


def test_the_same_checks_for_a_run_dataset(client: TestClient) -> None:
    # a file placed in the data directory by hand is inspected the same way
    path = client.app.state.settings.data_dir / "uploads" / "manual.npz"  # type: ignore[attr-defined]
    path.parent.mkdir(parents=True)
    path.write_bytes(npz_with_metadata(env_id=["x"]))
    resp = client.post("/api/runs", json={**MINIMAL_RUN, "dataset": "uploads/manual.npz"})
    assert resp.status_code == 422 and "metadata field env_id" in resp.json()["detail"][0]["msg"]


# ----------------------------------------------------------------------------- item 10


def test_non_loopback_bind_without_token_refuses_to_start(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("ILPO_STUDIO_TOKEN", raising=False)
    monkeypatch.delenv("ILPO_STUDIO_INSECURE_NO_TOKEN", raising=False)
    for host in ("0.0.0.0", "::", "192.168.1.10"):
        assert cli.main(["serve", "--host", host]) == 2
        assert "--insecure-no-token" in capsys.readouterr().err
    # explicit opt-ins pass the check (flag or environment), as does a token
    Settings.from_env(env={}, host="0.0.0.0", insecure_no_token=True).check_exposure()
    Settings.from_env(env={"ILPO_STUDIO_INSECURE_NO_TOKEN": "1"}, host="::").check_exposure()
    Settings.from_env(env={"ILPO_STUDIO_TOKEN": "t" * 12}, host="0.0.0.0").check_exposure()
    Settings.from_env(env={}, host="::1").check_exposure()


def test_workers_do_not_inherit_the_studio_token(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # given a server environment holding the studio token, and a "python" that dumps its env
    monkeypatch.setenv("ILPO_STUDIO_TOKEN", "studio-secret")
    dump = tmp_path / "env.txt"
    python = tmp_path / "python"
    python.write_text(f"#!/bin/sh\nenv > {dump}\n")
    python.chmod(python.stat().st_mode | stat.S_IEXEC)
    spec = WorkerSpec(
        job_id=1, kind="run", config={}, out_dir=str(tmp_path / "out"),
        data_dir=str(tmp_path), log_path=str(tmp_path / "job" / "worker.log"),
        server_url="http://127.0.0.1:1", token="job-token", entry="x:y",
    )  # fmt: skip
    executor = LocalExecutor(python=str(python))
    ref = executor.start(spec)
    wait_for(lambda: executor.poll(ref) is not None, timeout=10)
    env = dict(line.split("=", 1) for line in dump.read_text().splitlines() if "=" in line)
    assert env["ILPO_STUDIO_INGEST_TOKEN"] == "job-token"
    assert "ILPO_STUDIO_TOKEN" not in env
    assert os.environ["ILPO_STUDIO_TOKEN"] == "studio-secret"  # the server keeps its own


def test_replies_show_paths_relative_to_the_data_dir(
    client: TestClient, executor: FakeExecutor
) -> None:
    data_dir = client.app.state.settings.data_dir.resolve()  # type: ignore[attr-defined]
    run_id, token = running(client, executor)
    cached = f"{data_dir}/datasets/CartPole-v1-n300.npz"
    ingest(
        client,
        run_id,
        token,
        {
            "events": [{"kind": "info", "message": f"recorded 300 transitions to {cached}"}],
            "logs": [f"loading {cached}"],
            "result": {"status": "succeeded", "dataset": {"path": cached, "size": 300}},
        },
    )
    executor.exit(run_id, 0)
    run = wait_for(
        lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] == "succeeded" and r
    )
    texts = [
        json.dumps(run),
        client.get(f"/api/runs/{run_id}/events").text,
        client.get(f"/api/runs/{run_id}/logs").text,
        client.get("/api/runs").text,
    ]
    for text in texts:
        assert str(data_dir) not in text
    assert run["summary"]["dataset"]["path"] == "datasets/CartPole-v1-n300.npz"
    assert "recorded 300 transitions to datasets/CartPole-v1-n300.npz" in texts[1]


def test_openapi_documents_404_and_stream_and_csv_types(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path, operations in paths.items():
        if "{" in path:
            for method, op in operations.items():
                assert "404" in op["responses"], (method, path)
    for path in ("/api/stream", "/api/runs/{run_id}/stream", "/api/analyses/{analysis_id}/stream"):
        assert list(paths[path]["get"]["responses"]["200"]["content"]) == ["text/event-stream"]
    export = paths["/api/runs/{run_id}/metrics/export"]["get"]["responses"]["200"]["content"]
    assert set(export) == {"text/csv", "application/json"}
    assert "409" in paths["/api/runs/{run_id}/cancel"]["post"]["responses"]
    assert {"413", "415"} <= set(paths["/api/datasets"]["post"]["responses"])


def test_empty_upload_detail_is_the_documented_array(client: TestClient) -> None:
    resp = upload(client, b"")
    assert resp.status_code == 422
    detail = resp.json()["detail"]
    assert isinstance(detail, list) and detail[0]["loc"] == ["body"]
    assert "empty upload" in detail[0]["msg"]


# ----------------------------------------------------------------------------- the client


def test_studio_sink_applies_the_wire_rules_at_write(
    client: TestClient, executor: FakeExecutor
) -> None:
    from app.client import StudioSink

    run_id, token = running(client, executor)
    sink = StudioSink("http://testserver", run_id, token, flush_interval=0.05, client=client)
    # what the server would refuse fails at the caller, with the reason
    with pytest.raises(ValueError, match="at most 200 characters"):
        sink.write(1, {"k" * 201: 1.0})
    with pytest.raises(ValueError, match="less than or equal"):
        sink.write(BIG, {"a": 1.0})
    # a step with more keys than a batch may hold is split; non-finite values become null
    wide = {f"latent/usage/{i}": float(i) for i in range(MAX_KEYS + 10)}
    wide["latent/usage/0"] = float("inf")
    sink.write(1, wide)
    sink.start()
    assert sink.flush(timeout=60) and sink.gone is None
    assert client.get(f"/api/runs/{run_id}").json()["metric_points"] == MAX_KEYS + 10
    usage0 = client.get(f"/api/runs/{run_id}/metrics", params={"keys": "latent/usage/0"}).json()
    assert usage0["series"]["latent/usage/0"]["values"] == [None]
    sink._closing = True  # the TestClient is the caller's: do not close it
