"""runs created before joint actuation was a setting keep the joints they were run with

The `paper`, `fast` and `smoke` presets now drive joints with position servos
(`SimConfig.actuation="position"`), and MPPI gives no weight to plans that fall
(`mppi.avoid_falls`). A run stores its preset and overrides, not the resolved settings,
so a run created before would evaluate its remaining designs (on `robomorph run
--resume`, or when the service picks it up again) under the new defaults, mixing two
tasks in one population. Its sim_overrides are given the old values explicitly.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-23 14:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

OLD_DEFAULTS = {"actuation": "torque", "mppi.avoid_falls": False}

runs = sa.table("runs", sa.column("id", sa.String), sa.column("config", sa.JSON))


def upgrade() -> None:
    conn = op.get_bind()
    for run_id, config in conn.execute(sa.select(runs.c.id, runs.c.config)).all():
        overrides = dict(config.get("sim_overrides") or {})
        pinned = {**OLD_DEFAULTS, **overrides}
        if pinned != overrides:
            conn.execute(
                runs.update()
                .where(runs.c.id == run_id)
                .values(config={**config, "sim_overrides": pinned})
            )


def downgrade() -> None:
    # The settings were explicit values a run could also have been given by hand: keep them.
    pass
