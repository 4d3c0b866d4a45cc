"""Each episode's last observation and MuJoCo state (after its last step), so an export has the
N+1 observations of an N-step episode (Minari's layout) without replaying it.

Episodes recorded before this revision have NULL there; ``app.export`` replays them from their
seed and actions (exact, and checked against every stored state: docs/data.md).

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | Sequence[str] | None = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("episodes", sa.Column("final_obs", sa.LargeBinary(), nullable=True))
    op.add_column("episodes", sa.Column("final_mj_state", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("final_mj_state")
        batch.drop_column("final_obs")
