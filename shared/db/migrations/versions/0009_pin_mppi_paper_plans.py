"""runs created before the paper preset's 25 Hz, 256-sample MPPI plans keep the old plans

The `paper` preset's MPPI now replans at 25 Hz (`mppi.hold_steps` 2, `mppi.horizon` 24)
with 256 samples a replan, where every `paper` evaluation before planned at 16.7 Hz (3
and 16) with 128. A run stores its preset and overrides, not the resolved settings, so a
`paper` run created before would plan its remaining designs (on `robomorph run --resume`,
or when the service picks it up again) otherwise than its first ones. Its sim_overrides
are given the old values explicitly, each unless its overrides chose it (a run pinned to
64 samples by revision 0006 keeps 64).

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24 09:45:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None

OLD_PLANS = {"mppi.samples": 128, "mppi.hold_steps": 3, "mppi.horizon": 16}
PRESETS_CHANGED = {"paper"}  # the presets whose MPPI settings changed

runs = sa.table("runs", sa.column("id", sa.String), sa.column("config", sa.JSON))


def upgrade() -> None:
    conn = op.get_bind()
    for run_id, config in conn.execute(sa.select(runs.c.id, runs.c.config)).all():
        if config.get("preset", "paper") not in PRESETS_CHANGED:
            continue
        overrides = dict(config.get("sim_overrides") or {})  # flat, dotted names
        pinned = {**OLD_PLANS, **overrides}
        if pinned != overrides:
            conn.execute(
                runs.update()
                .where(runs.c.id == run_id)
                .values(config={**config, "sim_overrides": pinned})
            )


def downgrade() -> None:
    # The settings are explicit values a run could also have been given by hand: keep them.
    pass
