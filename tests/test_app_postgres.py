"""The service on a real PostgreSQL server (``DATABASE_URL=postgresql+psycopg://...``).

One throw-away server per module (Debian's binaries, data and unix socket in a temp dir; see
``postgres_server``); every test gets a database of its own. The service's own API tests run
here again with the ``settings`` fixture pointing at PostgreSQL, then PostgreSQL-specific ones:
migrations, row locking between two writers that share no lock, concurrent ingest into a real
server process, downsampled reads equal to SQLite's on the same data.
"""

from __future__ import annotations

import itertools
import random
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    FakeExecutor,
    ingest,
    make_settings,
    missing_service,
    started,
)
from fastapi.testclient import TestClient
from postgres_server import PostgresServer, PostgresUnavailable
from sqlalchemy import inspect
from sqlmodel import SQLModel

# The service's own flows, collected again here against PostgreSQL (``settings`` below).
from test_app_api import (  # noqa: F401
    test_cancel_a_running_run_stops_then_records_cancelled,
    test_delete_only_finished_runs,
    test_export_csv_and_json,
    test_failed_run_keeps_error_and_log_tail,
    test_list_filters_and_paginates,
    test_logs_events_and_artifacts,
    test_succeeded_run_carries_summary_and_final_return,
    test_unknown_ids_are_404,
)
from test_app_ingest import (  # noqa: F401
    test_downsampled_reads_are_exact_per_bucket,
    test_external_run_logs_through_ingest,
    test_ingest_needs_the_jobs_own_token,
    test_ingest_refused_after_the_job_ended,
    test_ingest_stores_points_progress_events_and_heartbeat,
    test_nan_is_refused_and_null_is_stored,
    test_raw_reads_with_after_before_and_globs,
    test_retried_batch_is_not_stored_twice,
    test_sse_stream_of_a_finished_run,
)
from test_app_reliability import test_downsampled_count_with_descending_and_shuffled_steps  # noqa: F401
from test_app_stream import test_runs_carry_live_flags_from_the_series_summaries  # noqa: F401

import app.models  # noqa: F401  (the tables)
from app.db import Database, current_revision
from app.main import create_app
from app.models import JobKind, JobStatus
from app.queries import jobs as job_queries

_names = itertools.count()


@pytest.fixture(scope="module")
def pg() -> Iterator[PostgresServer]:
    try:
        server = PostgresServer.start()
    except PostgresUnavailable as exc:
        missing_service(f"no PostgreSQL server: {exc}")
    yield server
    server.stop()


@pytest.fixture
def pg_url(pg: PostgresServer) -> str:
    return pg.create_database(f"t{next(_names)}")


@pytest.fixture
def settings(tmp_path: Path, pg_url: str) -> Any:
    """Overrides app_fixtures' SQLite settings: every client test here runs on PostgreSQL."""
    return make_settings(tmp_path, database_url=pg_url)


def test_the_service_runs_on_postgresql(client: TestClient) -> None:
    assert client.get("/api/health").json()["database"] == "postgresql"


def test_migrations_build_exactly_the_models(pg_url: str) -> None:
    db = Database(pg_url)
    db.migrate()
    with db.engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), SQLModel.metadata) == []
    assert current_revision(db.engine) == "0004_sweeps"
    indexes = {i["name"]: i["column_names"] for i in inspect(db.engine).get_indexes("metric_point")}
    assert indexes["ix_metric_point_series_step"] == ["series_id", "step"]
    db.migrate()  # again: a no-op
    from alembic import command

    from app.db import _alembic_config

    with db.engine.begin() as conn:
        command.downgrade(_alembic_config(conn), "base")
    assert set(inspect(db.engine).get_table_names()) <= {"alembic_version"}
    db.migrate()
    assert "job" in inspect(db.engine).get_table_names()
    db.close()


def test_two_writers_without_a_shared_lock_finish_a_job_once(pg_url: str) -> None:
    # given two Database objects (two server processes: no in-process writer lock in common)
    # and 30 running jobs
    first, second = Database(pg_url), Database(pg_url)
    first.migrate()
    ids = []
    for _ in range(30):
        job = job_queries.create_job(first, JobKind.run, MINIMAL_RUN)
        assert job_queries.claim_job(first, job.id, "h", "fake") is not None  # type: ignore[arg-type]
        ids.append(job.id)
    # when both finish every job at the same moment with different statuses
    barrier = threading.Barrier(2)

    def finish(db: Database, status: JobStatus) -> None:
        for job_id in ids:
            barrier.wait()
            job_queries.finish_job(db, job_id, status, error=status.value)

    threads = [
        threading.Thread(target=finish, args=(first, JobStatus.succeeded)),
        threading.Thread(target=finish, args=(second, JobStatus.crashed)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    # then each job got exactly one final status (the row lock orders the two writers) and
    # the status it kept is the one its single "status" event records
    for job_id in ids:
        job = job_queries.get_job(first, job_id)
        assert job is not None and job.status in ("succeeded", "crashed")
        finals = [
            e.message
            for e in job_queries.list_events(first, job_id)
            if e.kind == "status" and e.message not in ("queued", "running")
        ]
        assert len(finals) == 1, finals
        assert finals[0].startswith(job.status)
    first.close()
    second.close()


def _points(seed: int, n: int) -> list[tuple[int, float]]:
    rng = random.Random(seed)
    return [(s * 2 + rng.randint(0, 1), rng.uniform(-5, 5)) for s in range(n)]


def test_concurrent_ingest_into_a_real_server(servers: Any, pg_url: str, tmp_path: Path) -> None:
    # given a real server on PostgreSQL with 4 running external runs
    server = servers(env={"DATABASE_URL": pg_url}).start()
    created = [
        server.http.post("/api/runs/external", json={"name": f"ext{i}"}).json() for i in range(4)
    ]
    n = 6_000
    data = {c["run"]["id"]: _points(c["run"]["id"], n) for c in created}

    # when 4 threads each post their run's points in 30 batches at the same time
    errors: list[str] = []

    def post(run_id: int, token: str) -> None:
        with httpx.Client(base_url=server.url, timeout=60) as http:
            pts = data[run_id]
            for seq, start in enumerate(range(0, n, 200), 1):
                chunk = pts[start : start + 200]
                body = {
                    "seq": seq,
                    "points": [{"step": s, "metrics": {"x": v, "y": -v}} for s, v in chunk],
                }
                r = http.post(
                    f"/api/ingest/{run_id}", json=body, headers={"Authorization": f"Bearer {token}"}
                )
                if r.status_code != 200:
                    errors.append(r.text)

    threads = [
        threading.Thread(target=post, args=(c["run"]["id"], c["ingest_token"])) for c in created
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    # then every point is stored once, and each run's downsampled read is exact
    assert not errors, errors[:3]
    for run_id, pts in data.items():
        run = server.run(run_id)
        assert run["metric_points"] == 2 * n
        got = server.http.get(
            f"/api/runs/{run_id}/metrics", params={"keys": "x", "max_points": 100}
        ).json()["series"]["x"]
        assert got["count"] == n and got["downsampled"] is True
        prev = -1
        for step, last, vmin, vmax in zip(
            got["steps"], got["values"], got["min"], got["max"], strict=True
        ):
            bucket = [v for s, v in pts if prev < s <= step]
            assert (last, vmin, vmax) == (bucket[-1], min(bucket), max(bucket))
            prev = step


def test_downsampled_reads_equal_sqlites_on_the_same_data(tmp_path: Path, pg_url: str) -> None:
    # given the same series ingested into a SQLite studio and a PostgreSQL one
    rng = random.Random(7)
    ascending = [(s, rng.uniform(-1, 1)) for s in range(0, 60_000, 3)]
    shuffled = [(s, rng.uniform(-1, 1)) for s in range(5_000)]
    rng.shuffle(shuffled)
    with_nan = [(s, None if s % 11 == 0 else float(s)) for s in range(3_000)]
    reads: list[list[Any]] = []
    for url in (f"sqlite:///{tmp_path / 's.db'}", pg_url):
        executor = FakeExecutor()
        settings = make_settings(tmp_path / url.split(":")[0], database_url=url)
        with TestClient(create_app(settings, executor)) as client:
            run = client.post("/api/runs", json=MINIMAL_RUN).json()
            token = started(executor, run["id"]).token
            seq = 0
            for key, series in (("a", ascending), ("b", shuffled), ("c", with_nan)):
                for start in range(0, len(series), 2_500):
                    seq += 1
                    chunk = series[start : start + 2_500]
                    points = [{"step": s, "metrics": {key: v}} for s, v in chunk]
                    body = {"seq": seq, "points": points}
                    assert ingest(client, run["id"], token, body).status_code == 200
            got = []
            ranges: list[dict[str, int]] = [
                {"max_points": 1000}, {"max_points": 37},
                {"max_points": 200, "after": 999, "before": 40_001}, {},
            ]  # fmt: skip
            for key, params in itertools.product("abc", ranges):
                body = client.get(
                    f"/api/runs/{run['id']}/metrics", params={"keys": key, **params}
                ).json()
                got.append(body["series"][key])
            got.append(client.get(f"/api/runs/{run['id']}/metrics/keys").json())
            reads.append(got)
    # then every read is identical, value for value
    sqlite_reads, pg_reads = reads
    assert any(r.get("downsampled") for r in sqlite_reads[:-1] if isinstance(r, dict))
    assert pg_reads == sqlite_reads
