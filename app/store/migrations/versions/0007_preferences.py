"""Preference labels: a labeler's answer to "A or B?" between two clips of recorded episodes.

Revision ID: 0007
Revises: 0006
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | Sequence[str] | None = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "preferences",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("episode_a", sa.Integer(), nullable=False),
        sa.Column("a_start", sa.Integer(), nullable=False),
        sa.Column("a_end", sa.Integer(), nullable=False),
        sa.Column("episode_b", sa.Integer(), nullable=False),
        sa.Column("b_start", sa.Integer(), nullable=False),
        sa.Column("b_end", sa.Integer(), nullable=False),
        sa.Column("answer", sa.String(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.Double(), nullable=False),
        sa.Column("client_id", sa.String(), nullable=False),
        sa.ForeignKeyConstraint(["episode_a"], ["episodes.id"], name="fk_preferences_episode_a_episodes"),
        sa.ForeignKeyConstraint(["episode_b"], ["episodes.id"], name="fk_preferences_episode_b_episodes"),
        sa.ForeignKeyConstraint(["user_id"], ["users.id"], name="fk_preferences_user_id_users"),
        sa.PrimaryKeyConstraint("id", name="pk_preferences"),
        sa.UniqueConstraint("user_id", "client_id", name="uq_preferences_user_id_client_id"),
    )
    op.create_index("ix_preferences_episode_a", "preferences", ["episode_a"])
    op.create_index("ix_preferences_episode_b", "preferences", ["episode_b"])
    local = sa.text("user_id IS NULL")  # the local trainer's answers are idempotent too
    op.create_index("uq_preferences_local_client_id", "preferences", ["client_id"], unique=True,
                    sqlite_where=local, postgresql_where=local)


def downgrade() -> None:
    op.drop_table("preferences")
