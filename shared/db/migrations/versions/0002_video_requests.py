"""remember video requests, so lost video tasks are sent again

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12 21:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.add_column(sa.Column("video_requested_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(
            sa.Column("video_attempts", sa.Integer(), server_default="0", nullable=False)
        )


def downgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("video_attempts")
        batch.drop_column("video_requested_at")
