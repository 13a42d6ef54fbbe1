"""what a pending design may still spend of its run's LLM budget

A run's proposals are in flight at once; each slot holds the most its LLM calls can cost
(`designs.llm_reserved_usd`) from the moment its generate task takes its payload until
its proposal is recorded, so concurrent slots never spend past the run's budget.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-23 23:40:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.add_column(sa.Column("llm_reserved_usd", sa.Float, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("llm_reserved_usd")
