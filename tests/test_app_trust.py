"""Regressions of issue 30 (trust, round two): bounded memory for every request, no stored
row one caller can make unreadable for everyone, concurrent resumes that cannot duplicate a
sweep, metric replies compressed once, liveness stamped after the commit.

Items are numbered as in the issue; real servers where the fault needs one (a streamed
body, concurrent requests, a database locked by another process).
"""

from __future__ import annotations

import gzip
import io
import json
import signal
import sqlite3
import struct
import threading
import time
import tracemalloc
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    Server,
    ingest,
    make_settings,
    started,
    wait_for,
)
from fastapi.testclient import TestClient
from pydantic import ValidationError
from starlette.middleware import gzip as starlette_gzip
from test_app_security import dataset_bytes, upload

from app.library import MAX_MEMBERS, UploadRejected, validate_dataset_file
from app.main import create_app
from app.models import Job
from app.supervisor import out_dir
from app.wire import MAX_JSON_DEPTH, MAX_TEXT
from ilpo.config import CollapseConfig
from ilpo.sweeps.runner import SweepConfig

SURROGATE = "a\ud800b"
STARTUP_S = 60.0
"""A server's start-up allowance: a loaded 2-core machine takes more than the default 15 s."""


def nested(depth: int) -> dict[str, Any]:
    value: dict[str, Any] = {}
    for _ in range(depth):
        value = {"a": value}
    return value


def raw_json(client: TestClient | httpx.Client, method: str, url: str, text: str) -> Any:
    """A body sent as written: ``json.dumps`` would escape a lone surrogate for us."""
    return client.request(
        method, url, content=text.encode(), headers={"Content-Type": "application/json"}
    )


@pytest.fixture
def lenient(settings: Any, executor: FakeExecutor) -> Iterator[TestClient]:
    """A client that sees a server error as the 500 a caller gets (not as an exception)."""
    with TestClient(create_app(settings, executor), raise_server_exceptions=False) as c:
        yield c


def external_run(client: TestClient | httpx.Client, **body: Any) -> tuple[int, str]:
    resp = client.post("/api/runs/external", json={"name": "ext", **body})
    assert resp.status_code == 201, resp.text
    return resp.json()["run"]["id"], resp.json()["ingest_token"]


# ----------------------------------------------------------------------------- item 1


def test_a_deeply_nested_config_is_refused_before_anything_is_committed(
    lenient: TestClient,
) -> None:
    for depth in (MAX_JSON_DEPTH + 1, 300, 600):
        resp = lenient.post("/api/runs/external", json={"name": "deep", "config": nested(depth)})
        assert resp.status_code == 422, (depth, resp.status_code)
        assert "nested deeper" in resp.text
    # nothing was stored: the listings answer, empty
    assert lenient.get("/api/runs").json()["total"] == 0
    assert lenient.post("/api/runs/external", json={"config": nested(8), "name": "ok"}).is_success


def test_a_stored_unreadable_config_does_not_break_the_listings(lenient: TestClient) -> None:
    # given rows stored before the checks (written straight to the database)
    run_id, _ = external_run(lenient)
    studio = lenient.app.state.studio  # type: ignore[attr-defined]
    for bad in (nested(600), {"k": SURROGATE}):
        with studio.db.write() as s:
            job = s.get(Job, run_id)
            job.config = bad
            s.add(job)
        # then every read of runs still answers, and says why the config is not shown
        for url in ("/api/runs", "/api/runs?status=running", f"/api/runs?ids={run_id}"):
            resp = lenient.get(url)
            assert resp.status_code == 200, (url, resp.status_code)
            assert "unreadable" in resp.json()["items"][0]["config"]
        one = lenient.get(f"/api/runs/{run_id}")
        assert one.status_code == 200 and "unreadable" in one.json()["config"]


# ----------------------------------------------------------------------------- item 2


def test_json_routes_have_a_body_limit_counted_as_the_body_streams(
    servers: Any,
) -> None:
    server: Server = servers(fake=True, env={"ILPO_STUDIO_BODY_LIMIT": "65536"}).start(
        timeout=STARTUP_S
    )
    body = json.dumps({"name": "big", "config": {"blob": "x" * 200_000}}).encode()

    def chunks() -> Iterator[bytes]:  # no Content-Length: the limit must count
        for start in range(0, len(body), 8192):
            yield body[start : start + 8192]

    headers = {"Content-Type": "application/json"}
    for content in (body, chunks()):
        resp = server.http.post("/api/runs/external", content=content, headers=headers)
        assert resp.status_code == 413, resp.status_code
        assert "65536-byte limit" in resp.json()["detail"]
    assert server.http.get("/api/runs").json()["total"] == 0
    # a sweep, a run and an analysis request are held to it as well
    for url in ("/api/sweeps", "/api/runs", "/api/analyses"):
        assert server.http.post(url, content=body, headers=headers).status_code == 413, url
    # and a body under the limit is served as before
    assert server.http.post("/api/runs/external", json={"name": "small"}).status_code == 201


def test_listings_name_a_large_config_instead_of_serving_it(client: TestClient) -> None:
    run_id, _ = external_run(client, config={"blob": "x" * 300_000})
    listed = client.get("/api/runs")
    assert listed.status_code == 200
    assert len(listed.content) < 20_000  # the whole 300 kB config is not in the page
    assert "omitted" in listed.json()["items"][0]["config"]
    assert len(client.get(f"/api/runs/{run_id}").json()["config"]["blob"]) == 300_000


def test_worker_error_logs_and_results_are_bounded_when_stored(client: TestClient) -> None:
    run_id, token = external_run(client)
    huge = "e" * 2_000_000
    # an error message and a log line of 2 MB are kept as their head and tail
    assert ingest(client, run_id, token, {"seq": 0, "logs": [huge]}).status_code == 200
    body = {"seq": 1, "error": {"message": huge, "traceback": huge}}
    assert ingest(client, run_id, token, body).status_code == 200
    studio = client.app.state.studio  # type: ignore[attr-defined]
    with studio.db.read() as s:
        stored = s.get(Job, run_id).error
    assert len(stored) < MAX_TEXT + 200_000 and "characters cut" in stored
    logs = client.get(f"/api/runs/{run_id}/logs").json()
    assert logs["size"] < MAX_TEXT + 1000
    # a result too large for the row is refused (a run summary is a few kB)
    big = {"status": "succeeded", "final_return": 1.0, "latents": 2, "junk": "x" * 2_000_000}
    resp = ingest(client, run_id, token, {"seq": 2, "result": big})
    assert resp.status_code == 422 and "bytes" in resp.text


# ----------------------------------------------------------------------------- item 3


def crafted_directory(path: Path, entries: int, declared: int | None = None) -> None:
    """A valid .npz, then ``entries`` central-directory records all naming its first member
    (what a 235 MB attack file holds 5,000,000 of); ``declared`` entries in the end record."""
    data = dataset_bytes()
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        first = zf.infolist()[0]
    eocd = data.rfind(b"PK\x05\x06")
    *_, cd_offset, _ = struct.unpack_from("<4s4H2LH", data, eocd)
    record_len = 46 + struct.unpack_from("<H", data, cd_offset + 28)[0]
    record_len += sum(struct.unpack_from("<2H", data, cd_offset + 30))
    record = data[cd_offset : cd_offset + record_len]
    assert record[46 : 46 + len(first.filename)] == first.filename.encode()
    directory = record * entries
    count = min(declared if declared is not None else entries, 0xFFFF)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, count, count, len(directory), cd_offset, 0)
    path.write_bytes(data[:cd_offset] + directory + end)


def test_an_archive_with_a_huge_directory_is_refused_in_bounded_memory(tmp_path: Path) -> None:
    path = tmp_path / "many.npz"
    crafted_directory(path, 150_000, declared=100)  # the end record even lies about it
    tracemalloc.start()
    try:
        with pytest.raises(UploadRejected, match=r"directory|members"):
            validate_dataset_file(path, None, 1 << 30, "many.npz")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # zipfile would build an object per entry (hundreds of MB for the attack's 5,000,000)
    assert peak < 16 * 1024 * 1024, peak
    crafted_directory(path, MAX_MEMBERS + 1)
    with pytest.raises(UploadRejected, match="members"):
        validate_dataset_file(path, None, 1 << 30, "many.npz")


# ----------------------------------------------------------------------------- item 4


def test_a_sweep_is_counted_before_it_is_expanded() -> None:
    body = {
        "env": "CartPole-v1",
        "methods": ["ilpo", "ilpo-mp", "guided"],
        "experts": [f"noisy:{n / 100:.2f}" for n in range(1, 51)],
        "latents": {m: list(range(2, 257)) for m in ("ilpo", "ilpo-mp", "guided")},
        "seeds": 1000,
    }
    assert len(json.dumps(body)) < 10_000
    tracemalloc.start()
    try:
        with pytest.raises(ValidationError, match="at most"):
            SweepConfig.model_validate(body)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 32 * 1024 * 1024, peak  # it took 1.3 GB and 13 s before


# ----------------------------------------------------------------------------- item 5


def test_concurrent_resumes_create_the_missing_members_once(servers: Any) -> None:
    # a group entry point that cannot be imported: every group fails at once, no training
    server: Server = servers(
        max_workers=1, env={"ILPO_STUDIO_GROUP": "app_fake_pipeline:no_such_group"}
    ).start(timeout=STARTUP_S)
    sweep = {
        "env": "CartPole-v1", "methods": ["ilpo", "ilpo-mp"], "experts": ["deterministic"],
        "seeds": 2, "remaps": 1,
    }  # fmt: skip
    resp = server.http.post("/api/sweeps", json=sweep)
    assert resp.status_code == 201, resp.text
    sweep_id = resp.json()["id"]

    def settled() -> bool:
        runs = server.http.get(f"/api/sweeps/{sweep_id}/runs").json()
        return all(r["status"] in ("failed", "crashed", "cancelled") for r in runs)

    wait_for(settled, timeout=60, interval=0.1)
    # when six callers resume it at the same moment
    barrier = threading.Barrier(6)
    codes: list[int] = []

    def resume() -> None:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            barrier.wait()
            codes.append(http.post(f"/api/sweeps/{sweep_id}/resume").status_code)

    threads = [threading.Thread(target=resume) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    # then one resume queued the 4 members again, the others were refused
    assert sorted(codes) == [202, 409, 409, 409, 409, 409], codes
    runs = server.http.get(f"/api/sweeps/{sweep_id}/runs").json()
    assert len(runs) == 8  # 4 first attempts + 4 resumed, never 24


# ----------------------------------------------------------------------------- item 6


def test_a_cached_metric_reply_is_compressed_once(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    run_id, token = external_run(client)
    points = [{"step": i, "metrics": {"latent/loss": 1.0 / (i + 1)}} for i in range(3000)]
    assert ingest(client, run_id, token, {"seq": 0, "points": points}).status_code == 200
    compressions = 0
    real_middleware = starlette_gzip.GZipResponder.apply_compression
    real_gzip = gzip.compress

    async def counted_middleware(self: Any, body: bytes, *, more_body: bool) -> bytes:
        nonlocal compressions
        compressions += bool(body)
        return await real_middleware(self, body, more_body=more_body)

    def counted_gzip(data: bytes, *args: Any, **kwargs: Any) -> bytes:
        nonlocal compressions
        compressions += 1
        return real_gzip(data, *args, **kwargs)

    monkeypatch.setattr(starlette_gzip.GZipResponder, "apply_compression", counted_middleware)
    monkeypatch.setattr(gzip, "compress", counted_gzip)
    url = f"/api/runs/{run_id}/metrics?keys=latent/loss&max_points=5000"
    plain = client.get(url, headers={"Accept-Encoding": "identity"})
    assert plain.headers.get("content-encoding") is None
    for _ in range(5):
        resp = client.get(url, headers={"Accept-Encoding": "gzip"})
        assert resp.headers["content-encoding"] == "gzip"
        assert resp.json() == plain.json()  # httpx decompressed it
    assert compressions == 1, compressions
    # a new point makes a new reply: compressed once more
    more = {"seq": 1, "points": [{"step": 5000, "metrics": {"latent/loss": 0.0}}]}
    assert ingest(client, run_id, token, more).status_code == 200
    wait_for(lambda: len(client.get(url).json()["series"]["latent/loss"]["steps"]) == 3001)
    assert compressions == 2, compressions


def test_concurrent_gzip_readers_of_a_new_reply_compress_it_once(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The 50 readers of issue 30's bench: a reply made while many clients wait for it is
    gzipped once, not once per client that arrived before the first compression ended."""
    run_id, token = external_run(client)
    points = [{"step": i, "metrics": {"latent/loss": 1.0 / (i + 1)}} for i in range(3000)]
    assert ingest(client, run_id, token, {"seq": 0, "points": points}).status_code == 200
    compressions = 0
    real_gzip = gzip.compress

    def slow_gzip(data: bytes, *args: Any, **kwargs: Any) -> bytes:
        nonlocal compressions
        compressions += 1
        time.sleep(0.3)  # a 2 MB reply's compression: every reader arrives while it runs
        return real_gzip(data, *args, **kwargs)

    monkeypatch.setattr(gzip, "compress", slow_gzip)
    url = f"/api/runs/{run_id}/metrics?keys=latent/loss&max_points=5000"
    bodies: list[bytes] = []

    def read() -> None:
        resp = client.get(url, headers={"Accept-Encoding": "gzip"})
        assert resp.status_code == 200 and resp.headers["content-encoding"] == "gzip"
        bodies.append(resp.content)

    readers = [threading.Thread(target=read) for _ in range(12)]
    for reader in readers:
        reader.start()
    for reader in readers:
        reader.join()
    assert len(bodies) == 12 and len(set(bodies)) == 1
    assert compressions == 1, compressions


def test_a_metric_reply_answers_304_while_its_data_is_unchanged(client: TestClient) -> None:
    run_id, token = external_run(client)
    points = [{"step": i, "metrics": {"a": float(i)}} for i in range(2000)]
    assert ingest(client, run_id, token, {"seq": 0, "points": points}).status_code == 200
    url = f"/api/runs/{run_id}/metrics?max_points=500"
    first = client.get(url, headers={"Accept-Encoding": "gzip"})
    etag = first.headers["etag"]
    assert first.status_code == 200 and first.headers["cache-control"] == "no-cache"
    # one validator for either encoding; no body while unchanged
    plain = client.get(url, headers={"Accept-Encoding": "identity"})
    assert plain.headers["etag"] == etag and plain.json() == first.json()
    for sent in (etag, etag.removeprefix("W/"), f'"other", {etag}', "*"):
        again = client.get(url, headers={"If-None-Match": sent, "Accept-Encoding": "gzip"})
        assert again.status_code == 304 and again.content == b"", sent
        assert again.headers["etag"] == etag
    assert client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200
    # a new point: a new reply, a new validator
    more = {"seq": 1, "points": [{"step": 5000, "metrics": {"a": -1.0}}]}
    assert ingest(client, run_id, token, more).status_code == 200
    fresh = wait_for(
        lambda: (r := client.get(url, headers={"If-None-Match": etag})).status_code == 200 and r
    )
    assert fresh.headers["etag"] != etag and fresh.json()["series"]["a"]["count"] == 2001


def test_gzip_of_a_reply_is_what_the_identity_reply_holds(client: TestClient) -> None:
    run_id, token = external_run(client)
    points = [{"step": i, "metrics": {"a": float(i)}} for i in range(500)]
    assert ingest(client, run_id, token, {"seq": 0, "points": points}).status_code == 200
    url = f"/api/runs/{run_id}/metrics"
    raw = client.get(url, headers={"Accept-Encoding": "gzip"})
    stream = client.build_request("GET", url, headers={"Accept-Encoding": "gzip"})
    wire = client.send(stream, stream=True)
    body = b"".join(wire.iter_raw())
    assert gzip.decompress(body) == client.get(url, headers={"Accept-Encoding": "identity"}).content
    assert raw.headers["vary"] == "Accept-Encoding"


# ----------------------------------------------------------------------------- item 7


def test_crafted_text_and_numbers_are_422_not_500(lenient: TestClient) -> None:
    cases = [
        ("POST", "/api/runs/external", json.dumps({"name": "x"}).replace("x", "a\\ud800b")),
        ("POST", "/api/runs/external", '{"name": "x", "env": "a\\udc00"}'),
        ("POST", "/api/runs/external", '{"name": "x", "config": {"k\\ud800": 1}}'),
        ("POST", "/api/sweeps", '{"name": "a\\ud800b", "seeds": 1, "methods": ["ilpo"]}'),
        ("POST", "/api/analyses", '{"name": "a\\ud800b", "dataset_id": 1}'),
        ("POST", "/api/analyses", json.dumps({"dataset_id": 2**63})),
        ("POST", "/api/analyses", json.dumps({"dataset_id": -(2**63) - 1})),
        ("POST", "/api/runs/external", json.dumps({"name": "x", "config": {"log_every": "abc"}})),
    ]
    for method, url, text in cases:
        resp = raw_json(lenient, method, url, text)
        assert resp.status_code == 422, (url, text, resp.status_code, resp.text[:200])
    run_id, _ = external_run(lenient)
    resp = raw_json(lenient, "PATCH", f"/api/runs/{run_id}", '{"tags": ["a\\ud800b"]}')
    assert resp.status_code == 422
    resp = raw_json(lenient, "PATCH", f"/api/runs/{run_id}", '{"name": "a\\ud800b"}')
    assert resp.status_code == 422
    assert lenient.get("/api/runs").status_code == 200
    assert lenient.get("/api/sweeps").json()["total"] == 0


def test_a_stored_bad_log_every_fails_a_latents_batch_with_422(lenient: TestClient) -> None:
    run_id, token = external_run(lenient)
    studio = lenient.app.state.studio  # type: ignore[attr-defined]
    with studio.db.write() as s:  # a row stored before the check at creation
        job = s.get(Job, run_id)
        job.config = {"log_every": "abc"}
        s.add(job)
    batch = {"seq": 0, "latents": [{"step": 1, "n_latents": 4, "counts": [1, 2, 3, 4]}]}
    resp = ingest(lenient, run_id, token, batch)
    assert resp.status_code == 422 and "log_every" in resp.text


def encrypted_flag(data: bytes) -> bytes:
    """The archive with the 'encrypted' bit set on every member (directory and local)."""
    out = bytearray(data)
    for sig, offset in ((b"PK\x01\x02", 8), (b"PK\x03\x04", 6)):
        at = out.find(sig)
        while at >= 0:
            flags = struct.unpack_from("<H", out, at + offset)[0]
            struct.pack_into("<H", out, at + offset, flags | 0x1)
            at = out.find(sig, at + 4)
    return bytes(out)


def test_crafted_archives_are_422_not_500(lenient: TestClient) -> None:
    resp = upload(lenient, encrypted_flag(dataset_bytes()))
    assert resp.status_code == 422 and "encrypted" in resp.text
    deep = "[" * 50_000 + "]" * 50_000
    buf = io.BytesIO()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(10, 4)).astype(np.float32)
    np.savez(
        buf, states=states, next_states=states, episodes=np.zeros(10, dtype=np.int32),
        metadata=np.array(deep),
    )  # fmt: skip
    resp = upload(lenient, buf.getvalue())
    assert resp.status_code == 422, resp.text[:300]
    assert lenient.get("/api/datasets").json() == []


# ----------------------------------------------------------------------------- item 8, 11


def hold_write_lock(db: Path, seconds: float, ready: threading.Event) -> None:
    """Another process's writer: an exclusive transaction on the studio's SQLite file."""
    con = sqlite3.connect(db, timeout=30, isolation_level=None)
    try:
        con.execute("BEGIN EXCLUSIVE")
        ready.set()
        time.sleep(seconds)
        con.execute("COMMIT")
    finally:
        con.close()


def test_an_external_run_created_behind_a_locked_database_is_not_crashed(
    servers: Any, tmp_path: Path
) -> None:
    server: Server = servers(
        fake=True,
        env={"ILPO_STUDIO_HEARTBEAT_TIMEOUT": "1.5", "ILPO_STUDIO_SUPERVISOR_INTERVAL": "0.05"},
    ).start(timeout=STARTUP_S)
    ready = threading.Event()
    # 3 s: twice the heartbeat timeout, so a liveness stamped before the commit is stale at
    # the 201 already
    locker = threading.Thread(
        target=hold_write_lock, args=(server.data_dir / "studio.db", 3.0, ready)
    )
    locker.start()
    assert ready.wait(10)
    resp = server.http.post("/api/runs/external", json={"name": "late"}, timeout=30)
    locker.join()
    assert resp.status_code == 201, resp.text
    run_id = resp.json()["run"]["id"]
    # within its heartbeat timeout of the 201 it is running, not crashed for a silence
    # that was the database's
    time.sleep(0.8)
    assert server.run(run_id)["status"] == "running"


def test_a_database_locked_past_its_busy_timeout_is_503_with_retry_after(
    servers: Any,
) -> None:
    server: Server = servers(fake=True, env={"ILPO_STUDIO_DB_BUSY_TIMEOUT": "0.5"}).start(
        timeout=STARTUP_S
    )
    run_id, token = external_run(server.http)
    ready = threading.Event()
    locker = threading.Thread(
        target=hold_write_lock, args=(server.data_dir / "studio.db", 3.0, ready)
    )
    locker.start()
    assert ready.wait(10)
    try:
        batch = {"seq": 0, "points": [{"step": 1, "metrics": {"a": 1.0}}]}
        resp = ingest(server.http, run_id, token, batch)
    finally:
        locker.join()
    assert resp.status_code == 503, resp.text
    assert resp.headers["retry-after"] == "1"
    # and the retry the header asks for is stored
    assert ingest(server.http, run_id, token, batch).status_code == 200
    operation = server.http.get("/openapi.json").json()["paths"]["/api/ingest/{job_id}"]["post"]
    assert "Retry-After" in operation["responses"]["503"]["headers"]


# ----------------------------------------------------------------------------- item 15


def test_collapse_bounds_and_external_collapse_checked_at_creation(client: TestClient) -> None:
    for field in ("threshold", "window", "warmup", "dead_after", "probe_every"):
        with pytest.raises(ValidationError):
            CollapseConfig.model_validate({field: 2**63})
    for field in ("effective_latents_below", "separation_below"):
        with pytest.raises(ValidationError):
            CollapseConfig.model_validate({field: 2.0**63})
    resp = client.post(
        "/api/runs/external", json={"name": "x", "config": {"collapse": {"window": 2**63}}}
    )
    assert resp.status_code == 422 and "config.collapse" in resp.text
    assert client.get("/api/runs").json()["total"] == 0
    ok = {"collapse": {"window": 4, "warmup": 0}, "log_every": 2}
    assert client.post("/api/runs/external", json={"name": "x", "config": ok}).is_success


def test_body_limit_settings_are_per_route(tmp_path: Path) -> None:
    from app.limits import route_limit

    limit = route_limit(make_settings(tmp_path, body_limit=2048))
    assert limit("POST", "/api/runs/external")[0] == 2048
    assert limit("POST", "/api/datasets")[0] == 256 * 1024 * 1024
    assert limit("POST", "/api/ingest/3")[0] == 32 * 1024 * 1024


# ----------------------------------------------------------------------------- item 9


def test_sweep_members_are_backfilled_from_their_journals(tmp_path: Path) -> None:
    settings = make_settings(tmp_path)
    sweep = {
        "env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"], "seeds": 2,
        "remaps": 1,
    }  # fmt: skip
    first = FakeExecutor()
    with TestClient(create_app(settings, first)) as client:
        created = client.post("/api/sweeps", json=sweep).json()
        spec = started(first, created["group_jobs"][0])
        member = spec.config["members"][0]["job_id"]
        # the server got 2 of the 6 points the member's worker journaled
        sent = [{"step": s, "metrics": {"latent/loss": float(s)}} for s in (1, 2)]
        assert ingest(client, member, spec.token, {"seq": 0, "points": sent}).is_success
        journal = out_dir(settings, member) / "metrics.jsonl"
        journal.parent.mkdir(parents=True, exist_ok=True)
        journal.write_text("".join(json.dumps({"step": s, "latent/loss": float(s)}) + "\n"
                                   for s in range(1, 7)))  # fmt: skip
    # when the server restarts without the group's worker (kill -9 of both)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        run = wait_for(
            lambda: (r := client.get(f"/api/runs/{member}").json())["status"] == "crashed" and r
        )
        # then the member has its journal's points, and says it is complete
        assert run["metric_points"] == 6
        assert run["missing_points"] == 0 and run["incomplete"] is False
        keys = client.get(f"/api/runs/{member}/metrics/keys").json()
        assert keys[0]["count"] == 6


# ----------------------------------------------------------------------------- item 10


def test_every_64_bit_step_that_is_stored_can_be_read(client: TestClient) -> None:
    run_id, token = external_run(client)
    steps = [-(2**63), -(2**62) - 1, 0, 2**62 + 1, 2**63 - 1]
    points = [{"step": s, "metrics": {"a": float(i)}} for i, s in enumerate(steps)]
    assert ingest(client, run_id, token, {"seq": 0, "points": points}).status_code == 200
    url = f"/api/runs/{run_id}/metrics"
    assert client.get(f"/api/runs/{run_id}/metrics/keys").json()[0]["count"] == 5
    assert client.get(url).json()["series"]["a"]["steps"] == steps
    # the bounds are a 64-bit after (exclusive) and before (inclusive)
    page = client.get(url, params={"after": -(2**63), "before": 2**62 + 1}).json()
    assert page["series"]["a"]["steps"] == steps[1:4]
    assert client.get(url, params={"after": 2**63 - 1}).json()["series"]["a"]["steps"] == []
    # downsampled reads see them too
    many = [{"step": s, "metrics": {"b": 1.0}} for s in range(-(2**63), -(2**63) + 3000)]
    many += [{"step": 2**63 - 1, "metrics": {"b": 2.0}}]
    assert ingest(client, run_id, token, {"seq": 1, "points": many}).status_code == 200
    data = client.get(url, params={"keys": "b", "max_points": 100}).json()["series"]["b"]
    assert data["downsampled"] and data["count"] == 3001
    assert data["steps"][-1] == 2**63 - 1


# ----------------------------------------------------------------------------- item 13


def worker_of(server: Server) -> int | None:
    """The pid of the server's (one) worker process, from /proc: a child of the server
    (Popen), or of the server's fork server (``app.worker --fork-server``, not a worker)."""
    assert server.proc is not None
    procs: dict[int, tuple[int, bytes]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        procs[int(entry.name)] = (int(stat.rsplit(")", 1)[1].split()[1]), cmdline)
    fork_servers = {
        pid
        for pid, (ppid, cmdline) in procs.items()
        if ppid == server.proc.pid and b"--fork-server" in cmdline
    }
    for pid, (ppid, cmdline) in procs.items():
        ours = ppid == server.proc.pid or ppid in fork_servers
        if ours and b"app.worker" in cmdline and pid not in fork_servers:
            return pid
    return None


def test_a_group_worker_has_one_sink_thread_for_all_its_members(
    servers: Any, tmp_path: Path
) -> None:
    # the group holds after its last step (FAKE_HOLD): its 40 members' sinks are open while
    # the test counts, however slowly a loaded machine got there
    hold = tmp_path / "hold"
    hold.mkdir()
    steps = 10
    server: Server = servers(
        env={
            "ILPO_STUDIO_GROUP": "app_fake_pipeline:fake_group",
            "FAKE_STEP_SLEEP": "0.05",
            "FAKE_HOLD": str(hold),
        }
    ).start(timeout=STARTUP_S)
    sweep = {
        "env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"], "seeds": 40,
        "remaps": 1, "run": {"remap": {"steps": steps}},
    }  # fmt: skip
    resp = server.http.post("/api/sweeps", json=sweep)
    assert resp.status_code == 201, resp.text
    sweep_id = resp.json()["id"]
    pid = wait_for(lambda: worker_of(server), timeout=30)

    def members_reported() -> bool:
        runs = server.http.get(f"/api/sweeps/{sweep_id}/runs").json()
        return all(r["metric_points"] == steps for r in runs)

    wait_for(members_reported, timeout=60, interval=0.1)
    threads = len(list(Path(f"/proc/{pid}/task").iterdir()))
    sockets = sum(1 for fd in Path(f"/proc/{pid}/fd").iterdir() if "socket" in str(fd.readlink()))
    # 40 members: before, 40 sink threads (and connections) beside the group's own
    assert threads < 15, threads
    assert sockets < 8, sockets
    # and every member still gets all its points and its result
    (hold / "release-group").touch()
    done = wait_for(
        lambda: (
            (b := server.http.get(f"/api/sweeps/{sweep_id}").json())["status"]
            in ("succeeded", "failed", "crashed")
            and b
        ),
        timeout=60,
        interval=0.2,
    )
    assert done["status"] == "succeeded", done["counts"]
    runs = server.http.get(f"/api/sweeps/{sweep_id}/runs").json()
    assert {r["metric_points"] for r in runs} == {steps}


# ----------------------------------------------------------------------------- item 12


def test_a_worker_that_cannot_report_exits_within_its_report_budget(
    servers: Any, tmp_path: Path
) -> None:
    # a 3 s budget: before, close, final report and shutdown each had their own (3 x 3 s and
    # more), over the bound below
    budget = 3.0
    hold = tmp_path / "hold"
    hold.mkdir()
    server: Server = servers(
        fake=True, env={"ILPO_STUDIO_REPORT_TIMEOUT": str(budget), "FAKE_HOLD": str(hold)}
    ).start(timeout=STARTUP_S)
    run = server.submit({**MINIMAL_RUN, "remap": {"steps": 50}})
    running = wait_for(
        lambda: (r := server.run(run["id"]))["status"] == "running" and r["worker_ref"] and r,
        timeout=30,
    )
    pid = int(running["worker_ref"].split(":")[1])
    server.stop(signal.SIGKILL)  # the server is gone for good: nothing can be reported
    journal = server.data_dir / "jobs" / str(run["id"]) / "out" / "metrics.jsonl"
    # the worker is held at its training's end (FAKE_HOLD) until the server is gone: it ends
    # its training (the journal's last point, the eval) only now
    (hold / "release-0").touch()

    def gone() -> bool:
        try:
            return b"app.worker" not in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return True

    wait_for(gone, timeout=120, interval=0.1)
    exited = time.time()
    # the journal's last point is the training's end; then the pipeline's close, the final
    # report and the shutdown share one budget
    trained = journal.stat().st_mtime
    assert json.loads(journal.read_text().splitlines()[-1]) == {"step": 50, "eval/return": 42.0}
    assert exited - trained < budget + 4.0, exited - trained


# ----------------------------------------------------------------------------- item 14


def test_options_and_wrong_methods_answer_with_allow(client: TestClient) -> None:
    resp = client.options("/api/runs")
    assert resp.status_code == 204 and resp.headers["allow"] == "GET, OPTIONS, POST"
    assert client.options("/api/runs/7").headers["allow"] == "DELETE, GET, OPTIONS, PATCH"
    # a literal path is its own, though a parameter route matches it too
    for method, url, allow in (
        ("PATCH", "/api/runs/external", "OPTIONS, POST"),
        ("DELETE", "/api/analyses/return-vs-k", "GET, OPTIONS"),
        ("PUT", "/api/runs/7", "DELETE, GET, OPTIONS, PATCH"),
    ):
        resp = client.request(method, url)
        assert resp.status_code == 405, (method, url, resp.status_code)
        assert resp.headers["allow"] == allow
    assert client.options("/api/nothing").status_code == 404


def test_the_method_table_is_the_openapi_documents(client: TestClient) -> None:
    # read from the routes (the document costs a second of CPU to build): the same paths and
    # methods as the public API the document describes
    from app.methods import public_methods

    paths = client.get("/openapi.json").json()["paths"]
    documented = {
        path: {m.upper() for m in operations if m != "parameters"}
        for path, operations in paths.items()
    }
    assert public_methods(client.app.routes) == documented  # type: ignore[attr-defined]


def test_openapi_documents_the_guard_and_limit_statuses(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path, operations in paths.items():
        for method, operation in operations.items():
            codes = operation["responses"]
            assert "400" in codes, (method, path)  # a Host this studio does not answer to
            if method in ("post", "put", "patch", "delete"):
                assert {"401", "403", "503"} <= codes.keys(), (method, path)
            if "requestBody" in operation:
                assert "413" in codes, (method, path)


# ----------------------------------------------------------------------------- item 16


def test_csv_export_keeps_formulas_out_of_spreadsheets(client: TestClient) -> None:
    run_id, token = external_run(client)
    keys = ['=HYPERLINK("http://evil")', "+1+1", "-2", "@SUM(A1)", "latent/loss"]
    body = {"seq": 0, "points": [{"step": 1, "metrics": dict.fromkeys(keys, 1.0)}]}
    assert ingest(client, run_id, token, body).status_code == 200
    text = client.get(f"/api/runs/{run_id}/metrics/export").text
    cells = [line.split(",", 2)[1] for line in text.splitlines()[1:] if line]
    for cell in cells:
        assert not cell.lstrip('"').startswith(("=", "+", "-", "@")), cell
    assert "latent/loss" in cells


def test_a_short_token_and_a_bracketed_host_are_settled_at_start(tmp_path: Path) -> None:
    from app.settings import MIN_TOKEN_LENGTH, Settings

    with pytest.raises(ValidationError, match="at least"):
        Settings.from_env(env={"ILPO_STUDIO_TOKEN": "x" * (MIN_TOKEN_LENGTH - 1)})
    assert Settings.from_env(env={"ILPO_STUDIO_TOKEN": "x" * MIN_TOKEN_LENGTH}).token
    ipv6 = Settings.from_env(env={}, host="[::1]")
    assert ipv6.host == "::1" and ipv6.worker_url.startswith("http://[::1]:")
    ipv6.check_exposure()  # loopback, and a socket can bind it (the brackets are gone)


def test_serve_binds_a_bracketed_ipv6_loopback(servers: Any) -> None:
    import socket

    with socket.socket(socket.AF_INET6) as probe:
        try:
            probe.bind(("::1", 0))
        except OSError:
            pytest.skip("no IPv6 loopback here")
    server: Server = servers(fake=True)
    server.args += ["--host", "[::1]"]
    server.url = f"http://[::1]:{server.port}"
    server.http = httpx.Client(base_url=server.url, timeout=10.0)
    server.start(timeout=STARTUP_S)
    assert server.http.get("/api/health").status_code == 200
