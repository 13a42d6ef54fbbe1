"""The sweeper: expired leases go to another worker until attempts run out, and an
offline worker's unclaimed evaluation goes back at once."""

from robomorph.shared.coordination import attempts, outbox, sweeper, worker_registry
from robomorph.shared.db.models import Evaluation, Run
from tests.coordination.bench import TIMERS, add_worker, config, evaluate, generate, start, tx


def test_expired_lease_goes_to_another_worker_then_fails_after_max_attempts(sessions, clock):
    add_worker(sessions, clock, "w1", slots=1)
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = generate(sessions, clock, tasks[0])
    assert tx(
        sessions,
        lambda s: attempts.claim_evaluation(
            s, task.evaluation, 1, "w1", claim_id="x", now=clock(), timers=TIMERS
        ),
    )
    # w1 dies: no heartbeats. A second worker appears; the lease expires.
    clock.advance(31)
    add_worker(sessions, clock, "w2", slots=1)
    resent = tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
    again = [t for t in resent if isinstance(t, outbox.EvaluateTask)]
    assert again and again[0].attempt == 2 and again[0].worker in ("w1", "w2")
    # the stale attempt 1 reports late: ignored
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, 1, {"status": "ok", "fitness": 1.0}, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        assert s.get(Evaluation, task.evaluation).status == "dispatched"
    # attempts 2 and 3 also die
    for _attempt in (2, 3):
        clock.advance(61)
        for name in ("w1", "w2"):
            tx(sessions, lambda s, n=name: worker_registry.worker_heartbeat(s, n, now=clock()))
        tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "failed" and ev.error_code == "attempts_exhausted" and ev.attempt == 3
        assert s.get(Run, run_id).status == "completed"  # a poison design never blocks


def test_an_offline_workers_unclaimed_evaluation_goes_back_at_once(sessions, clock):
    add_worker(sessions, clock, "w1", slots=1)
    _, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = generate(sessions, clock, tasks[0])  # sent to w1, which dies before claiming it
    add_worker(sessions, clock, "w2", slots=1)
    clock.advance(TIMERS.worker_offline_s - 1)
    tx(sessions, lambda s: worker_registry.worker_heartbeat(s, "w2", now=clock()))
    assert not [t for t in tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
                if isinstance(t, outbox.EvaluateTask)]  # w1 still counts as alive  # fmt: skip
    clock.advance(2)  # w1 offline; the dispatch timeout (60 s from dispatch) has not passed
    tx(sessions, lambda s: worker_registry.worker_heartbeat(s, "w2", now=clock()))
    resent = [t for t in tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
              if isinstance(t, outbox.EvaluateTask)]  # fmt: skip
    assert [(t.evaluation, t.attempt, t.worker) for t in resent] == [(task.evaluation, 2, "w2")]
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.history == [{"attempt": 1, "worker": "w1", "outcome": "worker_offline"}]
    # w1 was only slow: its late claim of attempt 1 is refused, attempt 2 runs on w2
    assert (
        tx(
            sessions,
            lambda s: attempts.claim_evaluation(
                s, task.evaluation, 1, "w1", claim_id="late", now=clock(), timers=TIMERS
            ),
        )
        is None
    )
    evaluate(sessions, clock, resent[0], worker="w2")
    with sessions() as s:
        assert s.get(Evaluation, task.evaluation).status == "done"


def test_resend_undelivered_sends_untouched_tasks_again_with_their_attempt(sessions, clock):
    add_worker(sessions, clock, slots=1)
    _, tasks = start(sessions, clock, config(population=2, generations=1))
    # nothing older than a minute yet; then the two generate tasks, not yet taken
    assert tx(sessions, lambda s: sweeper.resend_undelivered(s, now=clock(), older_than_s=60)) == []
    clock.advance(61)
    again = tx(sessions, lambda s: sweeper.resend_undelivered(s, now=clock(), older_than_s=60))
    assert sorted(again, key=lambda t: t.design_row) == sorted(tasks, key=lambda t: t.design_row)
    # once their proposals are in, the dispatched and unclaimed evaluation is sent again
    add_worker(sessions, clock, slots=1)  # a heartbeat: the worker is live
    sent = [e for t in tasks for e in generate(sessions, clock, t)]
    assert len(sent) == 1  # one slot: the other waits in the database
    clock.advance(61)
    assert (
        tx(sessions, lambda s: sweeper.resend_undelivered(s, now=clock(), older_than_s=60)) == sent
    )
