"""Evaluation attempts are fenced: duplicate and stale deliveries have one effect."""

from shared.coordination import (
    attempts,
)
from shared.coordination.evaluation import evaluate_payload
from shared.db.models import Evaluation, Run
from tests.coordination.bench import (
    TIMERS,
    add_worker,
    config,
    generate,
    start,
    tx,
)


def test_duplicate_and_stale_deliveries_have_one_effect(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    evals = generate(sessions, clock, tasks[0])
    assert generate(sessions, clock, tasks[0]) == []  # the same generate task again
    (task,) = evals
    payload = tx(
        sessions,
        lambda s: attempts.claim_evaluation(
            s, task.evaluation, task.attempt, "w1", claim_id="a", now=clock(), timers=TIMERS
        ),
    )
    assert payload is not None
    # a duplicate message (another execution) cannot claim the running attempt
    assert (
        tx(
            sessions,
            lambda s: attempts.claim_evaluation(
                s, task.evaluation, task.attempt, "w1", claim_id="b", now=clock(), timers=TIMERS
            ),
        )
        is None
    )
    result = evaluate_payload(payload)
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
        ),
    )
    bogus = dict(result, fitness=-99.0)
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, bogus, now=clock(), timers=TIMERS
        ),
    )
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt + 1, bogus, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "done" and ev.fitness == result["fitness"]
        assert s.get(Run, run_id).status == "completed"
