"""Dataset records (uploads and the recordings cached by runs)."""

from __future__ import annotations

from sqlalchemy import delete
from sqlmodel import col, select

from app.db import Database
from app.models import ACTIVE, DatasetRecord, Job


def list_datasets(db: Database) -> list[DatasetRecord]:
    with db.read() as s:
        return list(s.exec(select(DatasetRecord).order_by(col(DatasetRecord.id))).all())


def get_dataset(db: Database, dataset_id: int) -> DatasetRecord | None:
    with db.read() as s:
        return s.get(DatasetRecord, dataset_id)


def dataset_by_path(db: Database, path: str) -> DatasetRecord | None:
    with db.read() as s:
        return s.exec(select(DatasetRecord).where(col(DatasetRecord.path) == path)).first()


def dataset_by_sha256(db: Database, sha256: str) -> DatasetRecord | None:
    with db.read() as s:
        return s.exec(select(DatasetRecord).where(col(DatasetRecord.sha256) == sha256)).first()


def add_dataset(db: Database, record: DatasetRecord) -> DatasetRecord:
    with db.write() as s:
        s.add(record)
        s.flush()
        s.refresh(record)
        return record


def delete_dataset(db: Database, dataset_id: int) -> None:
    with db.write() as s:
        s.execute(delete(DatasetRecord).where(col(DatasetRecord.id) == dataset_id))


def active_jobs_using(db: Database, dataset_path: str) -> int:
    """Queued or running jobs whose config names this dataset (absolute path)."""
    with db.read() as s:
        jobs = s.exec(select(Job).where(col(Job.status).in_([a.value for a in ACTIVE]))).all()
    return sum(
        1 for j in jobs if dataset_path in (j.config.get("dataset"), j.config.get("dataset_path"))
    )
