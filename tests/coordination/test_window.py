"""A generation's proposals in flight: the run's `proposals_in_flight`, capped by the
operator's `proposals_in_flight_max`; each recorded proposal sends the next row, unsent
rows are never resent by the sweeper, and the run still ends with every slot proposed."""

import dataclasses

from sqlalchemy import select

from robomorph.shared.coordination import lifecycle, runs, sweeper
from robomorph.shared.coordination.outbox import GenerateTask
from robomorph.shared.db.models import DesignRow, Run
from tests.coordination.bench import TIMERS, add_worker, config, drive, generate, start, tx


def _generate_tasks(tasks):
    return [t for t in tasks if isinstance(t, GenerateTask)]


def test_a_generation_sends_as_many_proposals_as_its_window_holds(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=6, proposals_in_flight=2))
    assert len(_generate_tasks(tasks)) == 2
    with sessions() as s:
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        assert sorted(r.attempt for r in rows) == [0, 0, 0, 0, 1, 1]  # 4 wait, unsent
    # a recorded proposal gives its place to the next slot, in the same transaction
    more = _generate_tasks(generate(sessions, clock, tasks[0]))
    assert len(more) == 1
    with sessions() as s:
        assert s.get(DesignRow, more[0].design_row).slot == 2


def test_the_operators_cap_bounds_what_a_run_asks(sessions, clock):
    capped = dataclasses.replace(TIMERS, proposals_in_flight_max=3)

    def go(s):
        run = runs.create_run(s, config(population=8, proposals_in_flight=8), now=clock())
        return lifecycle.start_run(s, run, now=clock(), timers=capped)

    assert len(_generate_tasks(tx(sessions, go))) == 3


def test_the_sweeper_resends_sent_rows_only_and_the_run_ends(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=5, proposals_in_flight=2))
    clock.advance(TIMERS.generate_timeout_s + 1)  # both sent tasks lost
    resent = _generate_tasks(tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS)))
    assert sorted(t.design_row for t in resent) == sorted(t.design_row for t in tasks)
    assert all(t.attempt == 2 for t in resent)
    undelivered = tx(sessions, lambda s: sweeper.resend_undelivered(s, now=clock()))
    assert len(_generate_tasks(undelivered)) == 2
    add_worker(sessions, clock)  # back after the long pause: its heartbeat is fresh
    drive(sessions, clock, resent)
    with sessions() as s:
        assert s.get(Run, run_id).status == "completed"
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        assert len(rows) == 5 * 2 and all(r.status != "pending" for r in rows)
