"""runs created before `keep_policy` keep scoring the policy their training ends with

Trained controllers (sac, ppo) now score the best policy of their training curve
(`SimConfig.keep_policy="best"`), where every evaluation before scored the last one. A
run stores its preset and overrides, not the resolved settings, so a run created
before would score its remaining designs (on `robomorph run --resume`, or when the
service picks it up again) by another rule than its first ones. Its sim_overrides are
given the old value explicitly.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-23 18:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

OLD_DEFAULTS = {"keep_policy": "last"}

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
    # The setting is an explicit value a run could also have been given by hand: keep it.
    pass
