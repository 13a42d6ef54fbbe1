"""Dispatch: no backlog on a GPU queue, one design per topology first, the configured
timers on every path that dispatches, and no free slot counted twice by concurrent
transactions."""

from datetime import timedelta

from sqlalchemy import func, select

from robomorph.shared.coordination import columns, dispatch, outbox, proposals, worker_registry
from robomorph.shared.coordination.generation import generate_proposal
from robomorph.shared.db.models import DesignRow, Evaluation, Run
from tests.coordination.bench import (
    TIMERS,
    add_worker,
    config,
    dispatched,
    drive,
    evaluate,
    generate,
    start,
    tx,
)


def test_no_backlog_on_a_gpu_queue(sessions, clock):
    add_worker(sessions, clock, slots=2)
    _, tasks = start(sessions, clock, config(population=6, generations=1))
    sent = []
    for t in tasks:
        sent += generate(sessions, clock, t)
    assert len(sent) == 2  # two slots: the rest wait in the database
    with sessions() as s:
        queued = s.scalar(
            select(func.count()).select_from(Evaluation).where(Evaluation.status == "queued")
        )
        assert queued >= 3
    more = evaluate(sessions, clock, sent[0])
    assert len([t for t in more if isinstance(t, outbox.EvaluateTask)]) == 1


def test_topology_order_puts_one_design_per_topology_first():
    from collections import Counter

    queued = [(i, "r", t) for i, t in enumerate("AABBAC")] + [(6, "r", None), (7, "other", "A")]
    # nothing in flight: the first of A, B, C (and the keyless, and the other run's A) first
    assert dispatch.topology_order(queued, Counter()) == [0, 2, 5, 6, 7, 1, 3, 4]
    # one of run r's A already running: r's queued As wait behind the rest
    assert dispatch.topology_order(queued, Counter({("r", "A"): 1})) == [2, 5, 6, 7, 0, 3, 1, 4]


def test_dispatch_starts_one_design_per_topology_first(sessions, clock):
    """Designs carry their topology from the generate side; with two free slots and
    queued designs of topologies A, A, B, B (oldest first), A and B go first."""
    run_id, tasks = start(sessions, clock, config(population=4, generations=1))
    recorded = []
    for task, topology in zip(tasks, ["aaaa", "aaaa", "bbbb", "bbbb"], strict=True):
        payload = tx(
            sessions,
            lambda s, t=task: proposals.generate_payload(s, t.design_row, t.attempt, now=clock()),
        )
        proposal = generate_proposal(payload)
        assert len(proposal.topology) == 16  # the real key, from the loaded MuJoCo model
        recorded += tx(sessions, lambda s, t=task, p=dict(proposal, topology=topology):
                       proposals.record_proposal(s, t.design_row, t.attempt, p, now=clock(), timers=TIMERS))  # fmt: skip
    assert recorded == []  # no worker yet: all four wait in the database
    add_worker(sessions, clock, slots=2)
    sent = tx(sessions, lambda s: dispatch.dispatch_evaluations(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        topology_of = {ev.id: row.topology for ev, row in s.execute(
            select(Evaluation, DesignRow).join(DesignRow, DesignRow.id == Evaluation.design_row)
            .where(Evaluation.run_id == run_id))}  # fmt: skip
    assert sorted(topology_of[t.evaluation] for t in sent) == ["aaaa", "bbbb"]
    drive(sessions, clock, sent)
    with sessions() as s:
        assert s.get(Run, run_id).status == "completed"


def test_every_path_that_dispatches_uses_the_configured_timers(sessions, clock):
    # A proposal, a result and a worker leaving each dispatch the backlog; each must give the
    # dispatched evaluation the configured dispatch timeout (60 s here), not the default 600 s.
    add_worker(sessions, clock, "w1", slots=1)
    _, tasks = start(sessions, clock, config(population=3, generations=1))
    sent = [e for t in tasks for e in generate(sessions, clock, t)]
    assert len(sent) == 1  # one slot
    [ev] = dispatched(sessions, "w1")
    assert columns.aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )

    clock.advance(5)
    (after_result,) = [
        t for t in evaluate(sessions, clock, sent[0]) if isinstance(t, outbox.EvaluateTask)
    ]
    [ev] = dispatched(sessions, "w1")
    assert ev.id == after_result.evaluation
    assert columns.aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )

    clock.advance(5)
    add_worker(sessions, clock, "w2", slots=1)
    moved = tx(
        sessions, lambda s: worker_registry.deregister_worker(s, "w1", now=clock(), timers=TIMERS)
    )
    assert [t.worker for t in moved] == ["w2"]
    [ev] = dispatched(sessions, "w2")
    assert columns.aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )


def test_concurrent_dispatches_never_count_one_free_slot_twice(pg_sessions, clock):
    """Two proposals recorded at once (a generate worker's two processes): each
    transaction adds its own evaluation, which the other cannot see, and dispatches. The
    second must not send the slot that the first, not yet committed, has filled."""
    sessions = pg_sessions
    add_worker(sessions, clock, "w1", slots=1)
    _, tasks = start(sessions, clock, config(population=2, generations=1))
    payloads = [
        tx(
            sessions,
            lambda s, t=t: proposals.generate_payload(s, t.design_row, t.attempt, now=clock()),
        )
        for t in tasks
    ]
    replies = [generate_proposal(p) for p in payloads]
    assert all(p.error_code is None for p in replies) and replies[0].text != replies[1].text
    with sessions() as first, sessions() as second:
        a = proposals.record_proposal(
            first, tasks[0].design_row, tasks[0].attempt, replies[0], now=clock(), timers=TIMERS
        )
        b = proposals.record_proposal(
            second, tasks[1].design_row, tasks[1].attempt, replies[1], now=clock(), timers=TIMERS
        )
        first.commit()
        second.commit()
    assert len(a) == 1 and b == []  # w1's row was held by `first`: the second left it alone
    assert len(dispatched(sessions, "w1")) == 1
    with sessions() as s:
        assert (
            s.scalar(
                select(func.count()).select_from(Evaluation).where(Evaluation.status == "queued")
            )
            == 1
        )
    # the next dispatch (a heartbeat, the sweeper) sends the other once the slot is free
    evaluate(sessions, clock, a[0])
    assert len(dispatched(sessions, "w1")) == 1
