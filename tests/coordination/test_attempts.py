"""Evaluation attempts are fenced: duplicate and stale deliveries have one effect, a
heartbeat renews only its own attempt's lease and carries cancellation, a failed result
fails the design, and a result without a finite fitness is refused."""

import math
from datetime import timedelta

import pytest
from pydantic import ValidationError

from robomorph.shared.coordination import attempts, columns, lifecycle
from robomorph.shared.coordination.evaluation import evaluate_payload
from robomorph.shared.db.models import DesignRow, Evaluation, Run
from robomorph.shared.protocol.result import EvaluationResult
from tests.coordination.bench import TIMERS, add_worker, config, generate, start, tx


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
    recorded = []  # what on_recorded heard: the one delivery that was recorded
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS,
            on_recorded=recorded.append,
        ),
    )  # fmt: skip
    bogus = result.model_copy(update={"fitness": -99.0})
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, bogus, now=clock(), timers=TIMERS,
            on_recorded=recorded.append,
        ),
    )  # fmt: skip
    tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt + 1, bogus, now=clock(), timers=TIMERS,
            on_recorded=recorded.append,
        ),
    )  # fmt: skip
    assert recorded == ["done"]
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "done" and ev.fitness == result.fitness
        assert s.get(Run, run_id).status == "completed"


def _claimed(sessions, clock):
    add_worker(sessions, clock, slots=1)
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = [e for t in tasks for e in generate(sessions, clock, t)]
    assert tx(sessions, lambda s: attempts.claim_evaluation(
        s, task.evaluation, task.attempt, "w1", claim_id="a", now=clock(), timers=TIMERS
    ))  # fmt: skip
    return run_id, task


def test_a_heartbeat_renews_the_lease_and_keeps_the_progress(sessions, clock):
    _, task = _claimed(sessions, clock)
    clock.advance(20)
    beat = tx(sessions, lambda s: attempts.heartbeat_evaluation(
        s, task.evaluation, task.attempt, "w1", {"phase": "train"}, now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert (beat.ok, beat.cancel) == (True, False)
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.progress == {"phase": "train"}
        assert columns.aware(ev.lease_expires_at) == clock() + timedelta(seconds=TIMERS.lease_s)


@pytest.mark.parametrize(("attempt", "worker"), [(2, "w1"), (1, "w2")])
def test_a_heartbeat_of_another_attempt_or_worker_is_told_to_stop(sessions, clock, attempt, worker):
    _, task = _claimed(sessions, clock)
    beat = tx(sessions, lambda s: attempts.heartbeat_evaluation(
        s, task.evaluation, attempt, worker, None, now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert (beat.ok, beat.cancel) == (False, True)


def test_a_heartbeat_carries_the_cancellation_of_its_run(sessions, clock):
    run_id, task = _claimed(sessions, clock)
    tx(sessions, lambda s: lifecycle.cancel_run(s, run_id, now=clock()))
    beat = tx(sessions, lambda s: attempts.heartbeat_evaluation(
        s, task.evaluation, task.attempt, "w1", None, now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert (beat.ok, beat.cancel) == (True, True)


@pytest.mark.parametrize(
    "result",
    [
        {"status": "ok", "fitness": "fast"},
        {"status": "ok"},
        {"status": "ok", "fitness": float("nan")},
        {"status": "failed", "fitness": float("inf")},
    ],
)
def test_a_result_without_a_finite_fitness_is_refused_and_changes_nothing(sessions, clock, result):
    """The protocol's model refuses it (the coordinator answers a 422 naming the field);
    the worker's evaluator process turns such a result into a failed one before sending."""
    _, task = _claimed(sessions, clock)
    with pytest.raises(ValidationError) as refused:
        tx(sessions, lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
        ))  # fmt: skip
    assert [e["loc"] for e in refused.value.errors()] == [("fitness",)]
    with sessions() as s:
        assert s.get(Evaluation, task.evaluation).status == "running"


def test_non_finite_numbers_of_a_failed_result_are_stored_as_strings(sessions, clock):
    """A diverged evaluation's rollouts hold NaN averages: JSON (and a Postgres JSON column)
    has no NaN, so they are stored as "NaN"/"Infinity" and read back as floats."""
    _, task = _claimed(sessions, clock)
    nan, inf = float("nan"), float("inf")
    rollouts = {"lengths": [3, 5], "averages": [nan, -inf], "std": nan, "min": nan, "max": inf,
                "nonfinite": 2}  # fmt: skip
    result = {"status": "failed", "failure": {"code": "nan_state", "message": "diverged"},
              "rollouts": rollouts, "timings": {"total_s": inf}}  # fmt: skip
    tx(sessions, lambda s: attempts.complete_evaluation(
        s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
    ))  # fmt: skip
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "failed" and ev.error_code == "nan_state"
        assert ev.result["rollouts"]["averages"] == ["NaN", "-Infinity"]
        back = EvaluationResult.model_validate(ev.result)
    assert math.isnan(back.rollouts.averages[0]) and back.rollouts.max == inf


@pytest.mark.parametrize(
    "result",
    [
        {"status": "failed", "failure": {"code": "diverged", "message": "NaN in qpos"}},
        {"status": "failed"},
    ],
)
def test_a_failed_result_fails_the_design(sessions, clock, result):
    _, task = _claimed(sessions, clock)
    tx(sessions, lambda s: attempts.complete_evaluation(
        s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
    ))  # fmt: skip
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "failed" and ev.fitness is None and ev.error_code
        assert s.get(DesignRow, ev.design_row).status == "failed"
        assert ev.history[-1]["outcome"] == "failed"
