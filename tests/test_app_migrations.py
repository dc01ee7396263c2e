"""Schema migrations (Alembic): versioned, complete, reversible."""

from __future__ import annotations

from pathlib import Path

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import create_engine, inspect
from sqlmodel import SQLModel

import app.models  # noqa: F401  (the tables)
from app.db import Database, current_revision, upgrade


def test_migrations_build_exactly_the_models(tmp_path: Path) -> None:
    # given an empty database, when migrated to head
    db = Database(f"sqlite:///{tmp_path / 'm.db'}")
    db.migrate()
    # then the schema matches the SQLModel tables with no difference left
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), SQLModel.metadata)
    assert diff == []
    assert current_revision(db.engine) == "0002_reliability"
    tables = set(inspect(db.engine).get_table_names())
    assert {
        "job",
        "metric_series",
        "metric_point",
        "metric_rollup",
        "job_event",
        "dataset",
    } <= tables
    indexes = {i["name"]: i["column_names"] for i in inspect(db.engine).get_indexes("metric_point")}
    assert indexes["ix_metric_point_series_step"] == ["series_id", "step"]
    # and migrating again is a no-op
    db.migrate()
    db.close()


def test_downgrade_to_base_and_back(tmp_path: Path) -> None:
    engine = create_engine(f"sqlite:///{tmp_path / 'd.db'}")
    upgrade(engine)
    from alembic import command

    from app.db import _alembic_config

    with engine.begin() as conn:
        command.downgrade(_alembic_config(conn), "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    upgrade(engine)
    assert "job" in inspect(engine).get_table_names()


def test_sqlite_runs_in_wal_mode_with_a_busy_timeout(tmp_path: Path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'w.db'}")
    with db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    db.close()
