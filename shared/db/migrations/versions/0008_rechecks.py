"""rechecks: designs measured again over fresh seeds, one row a seed

`robomorph recheck` measures a run's top designs (and designs from files, RoboGrammar's
say) again under the run's settings; each seed's result is stored as it ends, so that
`robomorph report` can draw the run's best against the file designs (`versus`). The
run's own rows are not touched.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24 03:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "rechecks",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("run_id", sa.String(length=32), nullable=False),
        sa.Column("batch", sa.String(length=32), nullable=False),
        sa.Column("design_id", sa.String(length=32), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("source", sa.String(length=8), nullable=False),
        sa.Column("source_name", sa.String(length=200), nullable=True),
        sa.Column("search_rank", sa.Integer(), nullable=True),
        sa.Column("search_fitness", sa.Float(), nullable=True),
        sa.Column("generation", sa.Integer(), nullable=True),
        sa.Column("slot", sa.Integer(), nullable=True),
        sa.Column("text", sa.Text(), nullable=True),
        sa.Column("terrain", sa.String(length=32), nullable=False),
        sa.Column("controller", sa.String(length=16), nullable=False),
        sa.Column("preset", sa.String(length=32), nullable=False),
        sa.Column("fitness_per", sa.String(length=16), nullable=False),
        sa.Column("settings", sa.JSON(), nullable=False),
        sa.Column("settings_hash", sa.String(length=16), nullable=False),
        sa.Column("sim_changed", sa.JSON(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("fitness", sa.Float(), nullable=True),
        sa.Column("rollouts", sa.Integer(), nullable=True),
        sa.Column("full_rollouts", sa.Integer(), nullable=True),
        sa.Column("median_length", sa.Float(), nullable=True),
        sa.Column("error_code", sa.String(length=64), nullable=True),
        sa.Column("error_message", sa.Text(), nullable=True),
        sa.Column("device", sa.String(length=128), nullable=True),
        sa.Column("result", sa.JSON(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_rechecks_run_id_runs"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_rechecks")),
    )
    with op.batch_alter_table("rechecks", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_rechecks_run_id"), ["run_id"], unique=False)
        batch_op.create_index("ix_rechecks_run_design_id", ["run_id", "design_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("rechecks", schema=None) as batch_op:
        batch_op.drop_index("ix_rechecks_run_design_id")
        batch_op.drop_index(batch_op.f("ix_rechecks_run_id"))
    op.drop_table("rechecks")
