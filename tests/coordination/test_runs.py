"""The run row: created with its config, looked up, and a dead driver's in-flight work
released back to the backlog."""

import pytest
from sqlalchemy import select

from robomorph.shared.coordination import attempts, lifecycle, runs
from robomorph.shared.db.models import Evaluation, Run
from robomorph.shared.errors import NotFoundError
from tests.coordination.bench import TIMERS, add_worker, config, generate, start, tx


def test_a_created_run_is_pending_and_reads_back_its_config(sessions, clock):
    cfg = config(generations=3)
    run_id = tx(sessions, lambda s: runs.create_run(s, cfg, now=clock(), run_id="r1").id)
    with sessions() as s:
        run = runs.get_run(s, run_id)
        assert run_id == "r1" and run.status == "pending"
        assert run.generations_total == 3 and run.current_generation == 0
        assert runs.run_config(run) == cfg


def test_an_unknown_run_is_not_found(sessions):
    with sessions() as s, pytest.raises(NotFoundError, match="no run 'nope'"):
        runs.get_run(s, "nope")


def _in_flight(sessions, clock):
    """A run with one evaluation running on w1 and one dispatched to it."""
    add_worker(sessions, clock, slots=2)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    evals = [e for t in tasks for e in generate(sessions, clock, t)]
    assert len(evals) == 2
    first = evals[0]
    assert tx(sessions, lambda s: attempts.claim_evaluation(
        s, first.evaluation, first.attempt, "w1", claim_id="c", now=clock(), timers=TIMERS
    ))  # fmt: skip
    return run_id, evals


def test_a_dead_drivers_work_goes_back_to_the_backlog_marked_interrupted(sessions, clock):
    run_id, evals = _in_flight(sessions, clock)
    assert tx(sessions, lambda s: runs.release_interrupted(s, [run_id])) == 2
    with sessions() as s:
        for ev in s.scalars(select(Evaluation).where(Evaluation.run_id == run_id)).all():
            assert ev.status == "queued" and ev.worker is None and ev.claim_id is None
            assert ev.lease_expires_at is None and ev.progress is None
            assert ev.history[-1] == {"attempt": 1, "worker": "w1", "outcome": "interrupted"}
    # a late result of the interrupted attempt is refused once it is dispatched again
    first = evals[0]
    assert tx(sessions, lambda s: attempts.complete_evaluation(
        s, first.evaluation, first.attempt, {"status": "ok", "fitness": 1.0}, now=clock(), timers=TIMERS
    )) == []  # fmt: skip


def test_release_leaves_other_runs_alone(sessions, clock):
    run_id, _ = _in_flight(sessions, clock)
    assert tx(sessions, lambda s: runs.release_interrupted(s, ["another"])) == 0
    with sessions() as s:
        statuses = s.scalars(select(Evaluation.status).where(Evaluation.run_id == run_id)).all()
        assert sorted(statuses) == ["dispatched", "running"]


def test_a_cancelling_run_ends_when_its_last_running_evaluation_does(sessions, clock):
    run_id, evals = _in_flight(sessions, clock)
    assert (
        tx(sessions, lambda s: lifecycle.cancel_run(s, run_id, now=clock()).status) == "cancelling"
    )
    tx(sessions, lambda s: runs.finish_cancelling(s, runs.get_run(s, run_id), now=clock()))
    with sessions() as s:
        assert s.get(Run, run_id).status == "cancelling"  # one evaluation still runs
    first = evals[0]
    tx(sessions, lambda s: attempts.complete_evaluation(
        s, first.evaluation, first.attempt, {"status": "ok", "fitness": 1.0}, now=clock(), timers=TIMERS
    ))  # fmt: skip
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "cancelled" and run.finished_at is not None
