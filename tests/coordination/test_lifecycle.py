"""A run's life, transaction by transaction with a synthetic evaluator: it completes with
one terminal evaluation per design, it cancels and resumes, and one seed gives one run."""

from sqlalchemy import select

from robomorph.shared.coordination import attempts, lifecycle, sweeper
from robomorph.shared.db.models import DesignRow, Evaluation, Generation, Run
from tests.coordination.bench import TIMERS, add_worker, config, drive, generate, start, tx


def test_a_run_completes_and_every_design_has_one_terminal_evaluation(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock)
    drive(sessions, clock, tasks)
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "completed" and run.current_generation == 2
        gens = s.scalars(select(Generation).where(Generation.run_id == run_id)).all()
        assert [g.status for g in gens] == ["done", "done"]
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        assert len(rows) == 8
        for row in rows:
            evs = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).all()
            if row.status == "evaluated":
                assert len(evs) == 1 and evs[0].status == "done" and evs[0].fitness == row.fitness
            else:
                assert row.status in ("invalid", "reused") and not evs
        assert run.best_fitness == max(r.fitness for r in rows if r.fitness is not None)


def test_cancel_then_resume_continues(sessions, clock):
    add_worker(sessions, clock, slots=1)
    run_id, tasks = start(sessions, clock, config(population=3, generations=1))
    evals = []
    for t in tasks:
        evals += generate(sessions, clock, t)
    (first,) = evals
    assert tx(
        sessions,
        lambda s: attempts.claim_evaluation(
            s, first.evaluation, first.attempt, "w1", claim_id="c", now=clock(), timers=TIMERS
        ),
    )
    run = tx(sessions, lambda s: lifecycle.cancel_run(s, run_id, now=clock()).status)
    assert run == "cancelling"
    beat = tx(
        sessions,
        lambda s: attempts.heartbeat_evaluation(
            s, first.evaluation, first.attempt, "w1", None, now=clock(), timers=TIMERS
        ),
    )
    assert beat.cancel is True
    clock.advance(31)
    tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        assert s.get(Run, run_id).status == "cancelled"
    resumed = tx(sessions, lambda s: lifecycle.resume_run(s, run_id, now=clock(), timers=TIMERS))
    drive(
        sessions,
        clock,
        resumed + tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS)),
    )
    with sessions() as s:
        assert s.get(Run, run_id).status == "completed"


def test_same_seed_same_designs_and_fitness(sessions, clock):
    add_worker(sessions, clock, slots=3)
    texts = []
    for _ in range(2):
        run_id, tasks = start(sessions, clock, config(seed=11))
        drive(sessions, clock, tasks)
        with sessions() as s:
            rows = s.scalars(
                select(DesignRow)
                .where(DesignRow.run_id == run_id)
                .order_by(DesignRow.generation, DesignRow.slot)
            ).all()
            texts.append([(r.design_id, r.fitness) for r in rows])
    assert texts[0] == texts[1]
