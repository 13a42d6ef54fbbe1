"""remember each design's topology, so the dispatcher can start one per topology first

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 05:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.add_column(sa.Column("topology", sa.String(32), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("topology")
