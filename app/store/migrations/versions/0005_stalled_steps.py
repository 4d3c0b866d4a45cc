"""Steps the agent flew because the person's held input went stale (a page stall), and their
count per episode, so a "demonstration" with agent steps in it shows as such.

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | Sequence[str] | None = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("steps", sa.Column("stalled", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.add_column("episodes", sa.Column("stalled_steps", sa.Integer(), nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("stalled_steps")
    with op.batch_alter_table("steps") as batch:
        batch.drop_column("stalled")
