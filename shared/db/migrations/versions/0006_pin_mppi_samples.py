"""runs created before MPPI's 128 samples a replan keep planning with 64

MPPI's replans now draw 128 samples (`MPPIConfig.samples`) where every evaluation before
drew RoboGrammar's 64, in every preset but `smoke` (which sets 32 itself). A run stores
its preset and overrides, not the resolved settings, so a run created before would plan
its remaining designs (on `robomorph run --resume`, or when the service picks it up
again) with twice the samples of its first ones. Its sim_overrides are given the old
value explicitly, unless its preset or its overrides chose the samples.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-23 21:50:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

OLD_DEFAULTS = {"mppi.samples": 64}
PRESETS_WITH_THEIR_OWN = {"smoke"}  # presets that set mppi.samples themselves

runs = sa.table("runs", sa.column("id", sa.String), sa.column("config", sa.JSON))


def upgrade() -> None:
    conn = op.get_bind()
    for run_id, config in conn.execute(sa.select(runs.c.id, runs.c.config)).all():
        if config.get("preset") in PRESETS_WITH_THEIR_OWN:
            continue
        overrides = dict(config.get("sim_overrides") or {})  # flat, dotted names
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
