"""The log of modality switches (each stage change of a run, by hand or automatic).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "switches",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("time", sa.Double(), nullable=False),
        sa.Column("episode_index", sa.Integer(), nullable=False),
        sa.Column("from_mode", sa.String(), nullable=False),
        sa.Column("to_mode", sa.String(), nullable=False),
        sa.Column("reason", sa.String(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_switches_run_id_id", "switches", ["run_id", "id"])


def downgrade() -> None:
    op.drop_index("ix_switches_run_id_id", table_name="switches")
    op.drop_table("switches")
