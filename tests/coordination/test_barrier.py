"""The generation barrier: it advances exactly once, records the few-shots' parent rows,
and tells the engine re-measured members of Q (`elite_draws`)."""

import pytest
from sqlalchemy import func, select

from robomorph.shared.coordination import attempts, outbox, proposals, sweeper
from robomorph.shared.coordination.generation import generate_proposal
from robomorph.shared.db.models import DesignRow, Evaluation, Generation, Run
from tests.coordination.bench import (
    TIMERS,
    add_worker,
    config,
    drive,
    evaluate,
    generate,
    start,
    tx,
)


def test_generation_barrier_advances_exactly_once(sessions, clock):
    add_worker(sessions, clock, slots=4)
    run_id, tasks = start(sessions, clock, config(population=3, generations=2))
    evals = []
    for t in tasks:
        evals += generate(sessions, clock, t)
    nxt = []
    for t in evals:
        nxt += evaluate(sessions, clock, t)
    # replaying every completion again must not open generation 3 or duplicate generation 2
    for t in evals:
        tx(
            sessions,
            lambda s, t=t: attempts.complete_evaluation(
                s,
                t.evaluation,
                t.attempt,
                {"status": "ok", "fitness": 5.0},
                now=clock(),
                timers=TIMERS,
            ),
        )
    tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        numbers = s.scalars(select(Generation.number).where(Generation.run_id == run_id)).all()
        assert sorted(numbers) == [1, 2]
        assert (
            s.scalar(select(func.count()).select_from(DesignRow).where(DesignRow.generation == 2))
            == 3
        )


def test_a_generation_stores_the_rows_of_its_fewshot_parents(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=4, generations=3, k=2))
    drive(sessions, clock, tasks)
    with sessions() as s:
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        gens = {
            g.number: g for g in s.scalars(select(Generation).where(Generation.run_id == run_id))
        }
        by_id = {r.id: r for r in rows}
        # generation 1's few-shots are random designs that no row evaluated
        assert all(r.parents == [] for r in rows if r.generation == 1)
        for number in (2, 3):
            elites = [f["design_id"] for f in gens[number].fewshots if f.get("design_id")]
            assert elites, number
            for row in (r for r in rows if r.generation == number):
                parents = [by_id[p] for p in row.parents]
                assert [p.design_id for p in parents] == elites
                assert all(p.status == "evaluated" and p.generation < number for p in parents)


def _rows_in_order(s, run_id):
    return s.scalars(
        select(DesignRow)
        .where(DesignRow.run_id == run_id)
        .order_by(DesignRow.generation, DesignRow.slot)
    ).all()


def test_elite_draws_evaluate_qs_members_again_and_rank_them_by_the_mean(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=4, generations=3, k=2, elite_draws=2))
    drive(sessions, clock, tasks)
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "completed"
        rows = _rows_in_order(s, run_id)
        draws: dict[str, list[float]] = {}
        for row in rows:
            if row.status == "evaluated":
                draws.setdefault(row.design_id, []).append(row.fitness)
        remeasures = [r for r in rows if r.reasoning and r.reasoning.startswith("Re-measured")]
        assert remeasures and all(r.generation > 1 and r.slot < 2 for r in remeasures)
        for row in remeasures:  # a second evaluation of its own, not a reuse
            assert row.status == "evaluated" and len(draws[row.design_id]) == 2
            (ev,) = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).all()
            assert ev.status == "done"
        assert max(len(d) for d in draws.values()) == 2
        best = s.get(DesignRow, run.best_design)
        mine = draws[best.design_id]
        assert run.best_fitness == pytest.approx(sum(mine) / len(mine))
        stats = [g.stats for g in s.scalars(select(Generation).where(Generation.run_id == run_id))]
        assert sum(st["remeasured"] for st in stats) == len(remeasures)


def test_a_design_proposed_again_reuses_the_mean_of_its_draws(sessions, clock):
    """Generation 2 draws the best design again (slot 0) while the generator proposes it
    too (slot 1, reused); in generation 3 it has its two draws and both slots propose it:
    reused, with the mean the engine ranks it by, not its first draw."""
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=3, k=1, elite_draws=2))

    def finish(evaluations):
        out = []
        for t in evaluations:
            out += evaluate(sessions, clock, t)
        return [t for t in out if isinstance(t, outbox.GenerateTask)]

    evals = []
    for t in tasks:
        evals += [x for x in generate(sessions, clock, t) if isinstance(x, outbox.EvaluateTask)]
    gen2 = finish(evals)
    assert len(gen2) == 2
    payload = tx(sessions, lambda s: proposals.generate_payload(s, gen2[0].design_row, 1, now=clock()))  # fmt: skip
    assert payload.remeasure is not None
    again = generate_proposal(payload)
    assert again.reasoning.startswith("Re-measured")

    def propose(rows, proposal):
        out = []
        for t in rows:
            tx(sessions, lambda s, t=t: proposals.generate_payload(s, t.design_row, 1, now=clock()))
            out += tx(sessions, lambda s, t=t: proposals.record_proposal(
                s, t.design_row, 1, dict(proposal), now=clock(), timers=TIMERS))  # fmt: skip
        return out

    evals = [t for t in propose(gen2, again) if isinstance(t, outbox.EvaluateTask)]
    assert len(evals) == 1  # slot 0 draws again; slot 1 reuses the stored fitness
    gen3 = finish(evals)
    propose(gen3, again)  # two draws already: both slots reuse, the run ends
    with sessions() as s:
        run = s.get(Run, run_id)
        assert run.status == "completed"
        rows = _rows_in_order(s, run_id)
        key = rows[2].design_id
        draws = [r.fitness for r in rows if r.design_id == key and r.status == "evaluated"]
        assert len(draws) == 2 and draws[0] != draws[1]
        assert [(r.generation, r.status) for r in rows if r.design_id == key][1:] == [
            (2, "evaluated"), (2, "reused"), (3, "reused"), (3, "reused")
        ]  # fmt: skip
        assert rows[3].fitness == draws[0]  # before generation 2's draw: the one it had
        mean = (draws[0] + draws[1]) / 2
        assert rows[4].fitness == rows[5].fitness == mean == run.best_fitness
