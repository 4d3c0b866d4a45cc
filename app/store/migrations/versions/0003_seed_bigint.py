"""episodes.seed as a 64-bit integer on PostgreSQL (the sim's seeds pass 2**31).

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # SQLite's INTEGER is already 64-bit (and a batch copy would trip over the foreign keys).
    if op.get_bind().dialect.name == "postgresql":
        op.alter_column("episodes", "seed", type_=sa.BigInteger(), existing_type=sa.Integer(),
                        existing_nullable=False)


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.alter_column("episodes", "seed", type_=sa.Integer(), existing_type=sa.BigInteger(),
                        existing_nullable=False)
