"""Reliability: resumable chunked ingest batches, missing points of incomplete runs.

Revision ID: 0002_reliability
Revises: 0001
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_reliability"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("job") as batch:
        batch.add_column(sa.Column("ingest_partial_seq", sa.Integer(), nullable=True))
        batch.add_column(
            sa.Column("ingest_partial_values", sa.Integer(), nullable=False, server_default="0")
        )
        batch.add_column(sa.Column("missing_points", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("job") as batch:
        batch.drop_column("missing_points")
        batch.drop_column("ingest_partial_values")
        batch.drop_column("ingest_partial_seq")
