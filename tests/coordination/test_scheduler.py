"""The scheduler's guarantees, driven transaction by transaction with a synthetic
evaluator: one effect per task, fenced attempts, leases, the barrier, no backlog."""

from datetime import timedelta

import pytest
from sqlalchemy import func, select

from shared.coordination import scheduler
from shared.coordination.engine import generate_proposal
from shared.coordination.evaluation import evaluate_payload
from shared.db.engine import make_engine, make_session_factory, migrate
from shared.db.models import DesignRow, Evaluation, Generation, Run
from shared.evolution.config import EvolutionConfig
from shared.runconfig import RunConfig

TIMERS = scheduler.Timers(
    lease_s=30, dispatch_timeout_s=60, generate_timeout_s=120, worker_offline_s=60
)


def config(**evo) -> RunConfig:
    base = dict(generator="mutation", generations=2, population=4, k=2, seed=5)
    base.update(evo)
    return RunConfig(
        evaluator="synthetic",
        controller="mppi",
        preset="smoke",
        pictures=False,
        evolution=EvolutionConfig(**base),
    )


def tx(sessions, fn):
    with sessions() as s:
        out = fn(s)
        s.commit()
        return out


def add_worker(sessions, clock, name="w1", slots=2):
    return tx(sessions, lambda s: scheduler.register_worker(
        s, name=name, kind="gpu", queue=f"gpu.{name}", slots=slots, host="h", device="cpu", now=clock(),
    ).name)  # fmt: skip


def start(sessions, clock, cfg=None):
    def go(s):
        run = scheduler.create_run(s, cfg or config(), now=clock())
        return run.id, scheduler.start_run(s, run, now=clock())

    return tx(sessions, go)


def generate(sessions, clock, task):
    payload = tx(
        sessions,
        lambda s: scheduler.generate_payload(s, task.design_row, task.attempt, now=clock()),
    )
    if payload is None:
        return []
    proposal = generate_proposal(payload)
    return tx(
        sessions,
        lambda s: scheduler.record_proposal(
            s, task.design_row, task.attempt, proposal, now=clock(), timers=TIMERS
        ),
    )


def evaluate(sessions, clock, task, worker="w1"):
    payload = tx(
        sessions,
        lambda s: scheduler.claim_evaluation(
            s, task.evaluation, task.attempt, worker, claim_id="c", now=clock(), timers=TIMERS
        ),
    )
    if payload is None:
        return []
    result = evaluate_payload(payload)
    return tx(
        sessions,
        lambda s: scheduler.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
        ),
    )


def drive(sessions, clock, tasks, worker="w1"):
    """Run every task to quiescence, like a perfect transport."""
    tasks = list(tasks)
    while tasks:
        t = tasks.pop(0)
        if isinstance(t, scheduler.GenerateTask):
            tasks += generate(sessions, clock, t)
        elif isinstance(t, scheduler.VideoTask):
            continue  # videos need a recorded rollout; the synthetic evaluator has none
        else:
            tasks += evaluate(sessions, clock, t, worker=t.worker)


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
    assert len([t for t in more if isinstance(t, scheduler.EvaluateTask)]) == 1


def test_duplicate_and_stale_deliveries_have_one_effect(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    evals = generate(sessions, clock, tasks[0])
    assert generate(sessions, clock, tasks[0]) == []  # the same generate task again
    (task,) = evals
    payload = tx(
        sessions,
        lambda s: scheduler.claim_evaluation(
            s, task.evaluation, task.attempt, "w1", claim_id="a", now=clock(), timers=TIMERS
        ),
    )
    assert payload is not None
    # a duplicate message (another execution) cannot claim the running attempt
    assert (
        tx(
            sessions,
            lambda s: scheduler.claim_evaluation(
                s, task.evaluation, task.attempt, "w1", claim_id="b", now=clock(), timers=TIMERS
            ),
        )
        is None
    )
    result = evaluate_payload(payload)
    tx(
        sessions,
        lambda s: scheduler.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
        ),
    )
    bogus = dict(result, fitness=-99.0)
    tx(
        sessions,
        lambda s: scheduler.complete_evaluation(
            s, task.evaluation, task.attempt, bogus, now=clock(), timers=TIMERS
        ),
    )
    tx(
        sessions,
        lambda s: scheduler.complete_evaluation(
            s, task.evaluation, task.attempt + 1, bogus, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "done" and ev.fitness == result["fitness"]
        assert s.get(Run, run_id).status == "completed"


def _propose_same_design(sessions, clock, tasks):
    """Both generate tasks of a generation propose the first one's design."""
    payload = tx(
        sessions, lambda s: scheduler.generate_payload(s, tasks[0].design_row, 1, now=clock())
    )
    proposal = generate_proposal(payload)
    out = []
    for t in tasks:
        tx(sessions, lambda s, t=t: scheduler.generate_payload(s, t.design_row, 1, now=clock()))
        out += tx(
            sessions,
            lambda s, t=t: scheduler.record_proposal(
                s, t.design_row, 1, dict(proposal), now=clock(), timers=TIMERS
            ),
        )
    return out


def test_a_repeat_within_a_generation_is_evaluated_once(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    evals = _propose_same_design(sessions, clock, tasks)
    assert len(evals) == 1  # one evaluation for the two slots
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        assert (first.status, repeat.status, repeat.reused_from) == (
            "evaluating",
            "reused",
            first.id,
        )
        assert s.get(Run, run_id).status == "running"  # the barrier waits for the original
    drive(sessions, clock, evals)
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        assert first.fitness is not None and repeat.fitness == first.fitness
        assert (
            s.scalar(
                select(func.count()).select_from(Evaluation).where(Evaluation.run_id == run_id)
            )
            == 1
        )
        assert s.get(Run, run_id).status == "completed"


def test_a_repeat_of_a_failed_evaluation_fails_with_it(sessions, clock):
    add_worker(sessions, clock)
    cfg = config(population=2, generations=1).model_copy(
        update={"sim_overrides": {"synthetic_nan": True}}
    )
    run_id, tasks = start(sessions, clock, cfg)
    drive(sessions, clock, _propose_same_design(sessions, clock, tasks))
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        ev = s.scalars(select(Evaluation).where(Evaluation.design_row == first.id)).one()
        assert first.status == repeat.status == "failed" and repeat.error_code == ev.error_code
        assert f"row {first.id}" in repeat.error_message
        assert s.get(Run, run_id).status == "completed"


def test_expired_lease_goes_to_another_worker_then_fails_after_max_attempts(sessions, clock):
    add_worker(sessions, clock, "w1", slots=1)
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = generate(sessions, clock, tasks[0])
    assert tx(
        sessions,
        lambda s: scheduler.claim_evaluation(
            s, task.evaluation, 1, "w1", claim_id="x", now=clock(), timers=TIMERS
        ),
    )
    # w1 dies: no heartbeats. A second worker appears; the lease expires.
    clock.advance(31)
    add_worker(sessions, clock, "w2", slots=1)
    resent = tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
    again = [t for t in resent if isinstance(t, scheduler.EvaluateTask)]
    assert again and again[0].attempt == 2 and again[0].worker in ("w1", "w2")
    # the stale attempt 1 reports late: ignored
    tx(
        sessions,
        lambda s: scheduler.complete_evaluation(
            s, task.evaluation, 1, {"status": "ok", "fitness": 1.0}, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        assert s.get(Evaluation, task.evaluation).status == "dispatched"
    # attempts 2 and 3 also die
    for _attempt in (2, 3):
        clock.advance(61)
        for name in ("w1", "w2"):
            tx(sessions, lambda s, n=name: scheduler.worker_heartbeat(s, n, now=clock()))
        tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.status == "failed" and ev.error_code == "attempts_exhausted" and ev.attempt == 3
        assert s.get(Run, run_id).status == "completed"  # a poison design never blocks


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
            lambda s, t=t: scheduler.complete_evaluation(
                s,
                t.evaluation,
                t.attempt,
                {"status": "ok", "fitness": 5.0},
                now=clock(),
                timers=TIMERS,
            ),
        )
    tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        numbers = s.scalars(select(Generation.number).where(Generation.run_id == run_id)).all()
        assert sorted(numbers) == [1, 2]
        assert (
            s.scalar(select(func.count()).select_from(DesignRow).where(DesignRow.generation == 2))
            == 3
        )


def test_cancel_then_resume_continues(sessions, clock):
    add_worker(sessions, clock, slots=1)
    run_id, tasks = start(sessions, clock, config(population=3, generations=1))
    evals = []
    for t in tasks:
        evals += generate(sessions, clock, t)
    (first,) = evals
    assert tx(
        sessions,
        lambda s: scheduler.claim_evaluation(
            s, first.evaluation, first.attempt, "w1", claim_id="c", now=clock(), timers=TIMERS
        ),
    )
    run = tx(sessions, lambda s: scheduler.cancel_run(s, run_id, now=clock()).status)
    assert run == "cancelling"
    beat = tx(
        sessions,
        lambda s: scheduler.heartbeat_evaluation(
            s, first.evaluation, first.attempt, "w1", None, now=clock(), timers=TIMERS
        ),
    )
    assert beat["cancel"] is True
    clock.advance(31)
    tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        assert s.get(Run, run_id).status == "cancelled"
    resumed = tx(sessions, lambda s: scheduler.resume_run(s, run_id, now=clock()))
    drive(
        sessions,
        clock,
        resumed + tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS)),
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


def _videos_sent(tasks):
    return sorted(t.design_row for t in tasks if isinstance(t, scheduler.VideoTask))


def test_lost_video_tasks_are_sent_again_a_bounded_number_of_times(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=2))
    drive(sessions, clock, tasks)  # every video task is "lost": drive() never runs one
    with sessions() as s:
        asked = sorted(
            r.id
            for r in s.scalars(select(DesignRow).where(DesignRow.run_id == run_id))
            if r.video_requested_at
        )
        assert asked and all(s.get(DesignRow, i).video_attempts == 1 for i in asked)
    assert (
        _videos_sent(tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))) == []
    )  # not yet
    for attempt in (2, 3):
        clock.advance(TIMERS.generate_timeout_s + 1)
        assert (
            _videos_sent(tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS)))
            == asked
        )
        with sessions() as s:
            assert all(s.get(DesignRow, i).video_attempts == attempt for i in asked)
    clock.advance(TIMERS.generate_timeout_s + 1)
    assert (
        _videos_sent(tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))) == []
    )  # bounded


def test_a_video_that_cannot_be_made_is_not_asked_for_again(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    drive(sessions, clock, tasks)
    with sessions() as s:
        asked = [
            r.id
            for r in s.scalars(select(DesignRow).where(DesignRow.run_id == run_id))
            if r.video_requested_at
        ]
    assert asked
    for row in asked:  # the video worker asks for its payload: no rollout was recorded
        assert tx(sessions, lambda s, row=row: scheduler.video_payload(s, row)) is None
    clock.advance(TIMERS.generate_timeout_s + 1)
    assert (
        _videos_sent(tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))) == []
    )


def test_concurrent_proposals_lose_no_llm_usage(sessions, clock):
    """Proposals of one run are recorded in concurrent transactions; the run's token and
    cost totals (the budget cap reads them) must count every one."""
    import threading
    import time

    run_id, tasks = start(sessions, clock, config(population=4, generations=1))
    proposals = []
    for t in tasks:
        payload = tx(
            sessions, lambda s, t=t: scheduler.generate_payload(s, t.design_row, 1, now=clock())
        )
        usage = {"model": "m", "prompt_tokens": 100, "completion_tokens": 10, "cost_usd": 0.01}
        proposals.append((t, dict(generate_proposal(payload), usage=usage)))
    errors = []

    def record(t, proposal):
        try:
            with sessions() as s:
                scheduler.record_proposal(s, t.design_row, 1, proposal, now=clock(), timers=TIMERS)
                time.sleep(0.2)  # hold the transaction open while the others run
                s.commit()
        except Exception as exc:  # pragma: no cover - the failure message
            errors.append(exc)

    threads = [threading.Thread(target=record, args=p) for p in proposals]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert not errors
    with sessions() as s:
        run = s.get(Run, run_id)
        assert (run.prompt_tokens, run.completion_tokens) == (400, 40)
        assert abs(run.cost_usd - 0.04) < 1e-9


def test_topology_order_puts_one_design_per_topology_first():
    from collections import Counter

    queued = [(i, "r", t) for i, t in enumerate("AABBAC")] + [(6, "r", None), (7, "other", "A")]
    # nothing in flight: the first of A, B, C (and the keyless, and the other run's A) first
    assert scheduler.topology_order(queued, Counter()) == [0, 2, 5, 6, 7, 1, 3, 4]
    # one of run r's A already running: r's queued As wait behind the rest
    assert scheduler.topology_order(queued, Counter({("r", "A"): 1})) == [2, 5, 6, 7, 0, 3, 1, 4]


def test_dispatch_starts_one_design_per_topology_first(sessions, clock):
    """Designs carry their topology from the generate side; with two free slots and
    queued designs of topologies A, A, B, B (oldest first), A and B go first."""
    run_id, tasks = start(sessions, clock, config(population=4, generations=1))
    recorded = []
    for task, topology in zip(tasks, ["aaaa", "aaaa", "bbbb", "bbbb"], strict=True):
        payload = tx(
            sessions,
            lambda s, t=task: scheduler.generate_payload(s, t.design_row, t.attempt, now=clock()),
        )
        proposal = generate_proposal(payload)
        assert len(proposal["topology"]) == 16  # the real key, from the loaded MuJoCo model
        recorded += tx(sessions, lambda s, t=task, p=dict(proposal, topology=topology):
                       scheduler.record_proposal(s, t.design_row, t.attempt, p, now=clock(), timers=TIMERS))  # fmt: skip
    assert recorded == []  # no worker yet: all four wait in the database
    add_worker(sessions, clock, slots=2)
    sent = tx(sessions, lambda s: scheduler.dispatch_evaluations(s, now=clock(), timers=TIMERS))
    with sessions() as s:
        topology_of = {ev.id: row.topology for ev, row in s.execute(
            select(Evaluation, DesignRow).join(DesignRow, DesignRow.id == Evaluation.design_row)
            .where(Evaluation.run_id == run_id))}  # fmt: skip
    assert sorted(topology_of[t.evaluation] for t in sent) == ["aaaa", "bbbb"]
    drive(sessions, clock, sent)
    with sessions() as s:
        assert s.get(Run, run_id).status == "completed"


def test_a_malformed_topology_key_is_dropped_not_stored(sessions, clock):
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = tasks
    payload = tx(
        sessions,
        lambda s: scheduler.generate_payload(s, task.design_row, task.attempt, now=clock()),
    )
    proposal = dict(generate_proposal(payload), topology="'; DROP TABLE designs; --")
    tx(
        sessions,
        lambda s: scheduler.record_proposal(
            s, task.design_row, task.attempt, proposal, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        (row,) = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        assert row.status == "evaluating" and row.topology is None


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


def _dispatched(sessions, worker):
    with sessions() as s:
        return s.scalars(
            select(Evaluation).where(Evaluation.worker == worker, Evaluation.status == "dispatched")
        ).all()


def test_every_path_that_dispatches_uses_the_configured_timers(sessions, clock):
    # A proposal, a result and a worker leaving each dispatch the backlog; each must give the
    # dispatched evaluation the configured dispatch timeout (60 s here), not the default 600 s.
    add_worker(sessions, clock, "w1", slots=1)
    _, tasks = start(sessions, clock, config(population=3, generations=1))
    sent = [e for t in tasks for e in generate(sessions, clock, t)]
    assert len(sent) == 1  # one slot
    [ev] = _dispatched(sessions, "w1")
    assert scheduler._aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )

    clock.advance(5)
    (after_result,) = [
        t for t in evaluate(sessions, clock, sent[0]) if isinstance(t, scheduler.EvaluateTask)
    ]
    [ev] = _dispatched(sessions, "w1")
    assert ev.id == after_result.evaluation
    assert scheduler._aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )

    clock.advance(5)
    add_worker(sessions, clock, "w2", slots=1)
    moved = tx(sessions, lambda s: scheduler.deregister_worker(s, "w1", now=clock(), timers=TIMERS))
    assert [t.worker for t in moved] == ["w2"]
    [ev] = _dispatched(sessions, "w2")
    assert scheduler._aware(ev.lease_expires_at) == clock() + timedelta(
        seconds=TIMERS.dispatch_timeout_s
    )


def test_an_offline_workers_unclaimed_evaluation_goes_back_at_once(sessions, clock):
    add_worker(sessions, clock, "w1", slots=1)
    _, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = generate(sessions, clock, tasks[0])  # sent to w1, which dies before claiming it
    add_worker(sessions, clock, "w2", slots=1)
    clock.advance(TIMERS.worker_offline_s - 1)
    tx(sessions, lambda s: scheduler.worker_heartbeat(s, "w2", now=clock()))
    assert not [t for t in tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
                if isinstance(t, scheduler.EvaluateTask)]  # w1 still counts as alive  # fmt: skip
    clock.advance(2)  # w1 offline; the dispatch timeout (60 s from dispatch) has not passed
    tx(sessions, lambda s: scheduler.worker_heartbeat(s, "w2", now=clock()))
    resent = [t for t in tx(sessions, lambda s: scheduler.sweep(s, now=clock(), timers=TIMERS))
              if isinstance(t, scheduler.EvaluateTask)]  # fmt: skip
    assert [(t.evaluation, t.attempt, t.worker) for t in resent] == [(task.evaluation, 2, "w2")]
    with sessions() as s:
        ev = s.get(Evaluation, task.evaluation)
        assert ev.history == [{"attempt": 1, "worker": "w1", "outcome": "worker_offline"}]
    # w1 was only slow: its late claim of attempt 1 is refused, attempt 2 runs on w2
    assert (
        tx(
            sessions,
            lambda s: scheduler.claim_evaluation(
                s, task.evaluation, 1, "w1", claim_id="late", now=clock(), timers=TIMERS
            ),
        )
        is None
    )
    evaluate(sessions, clock, resent[0], worker="w2")
    with sessions() as s:
        assert s.get(Evaluation, task.evaluation).status == "done"


@pytest.fixture
def pg_sessions(postgres_db_url):
    """Postgres only: SQLite has one writer at a time, and the race needs two at once."""
    migrate(postgres_db_url)
    engine = make_engine(postgres_db_url)
    yield make_session_factory(engine)
    engine.dispose()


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
            lambda s, t=t: scheduler.generate_payload(s, t.design_row, t.attempt, now=clock()),
        )
        for t in tasks
    ]
    proposals = [generate_proposal(p) for p in payloads]
    assert (
        all(p.get("error_code") is None for p in proposals)
        and proposals[0]["text"] != proposals[1]["text"]
    )
    with sessions() as first, sessions() as second:
        a = scheduler.record_proposal(
            first, tasks[0].design_row, tasks[0].attempt, proposals[0], now=clock(), timers=TIMERS
        )
        b = scheduler.record_proposal(
            second, tasks[1].design_row, tasks[1].attempt, proposals[1], now=clock(), timers=TIMERS
        )
        first.commit()
        second.commit()
    assert len(a) == 1 and b == []  # w1's row was held by `first`: the second left it alone
    assert len(_dispatched(sessions, "w1")) == 1
    with sessions() as s:
        assert (
            s.scalar(
                select(func.count()).select_from(Evaluation).where(Evaluation.status == "queued")
            )
            == 1
        )
    # the next dispatch (a heartbeat, the sweeper) sends the other once the slot is free
    evaluate(sessions, clock, a[0])
    assert len(_dispatched(sessions, "w1")) == 1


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
        return [t for t in out if isinstance(t, scheduler.GenerateTask)]

    evals = []
    for t in tasks:
        evals += [x for x in generate(sessions, clock, t) if isinstance(x, scheduler.EvaluateTask)]
    gen2 = finish(evals)
    assert len(gen2) == 2
    payload = tx(sessions, lambda s: scheduler.generate_payload(s, gen2[0].design_row, 1, now=clock()))  # fmt: skip
    assert payload["remeasure"] is not None
    again = generate_proposal(payload)
    assert again["reasoning"].startswith("Re-measured")

    def propose(rows, proposal):
        out = []
        for t in rows:
            tx(sessions, lambda s, t=t: scheduler.generate_payload(s, t.design_row, 1, now=clock()))
            out += tx(sessions, lambda s, t=t: scheduler.record_proposal(
                s, t.design_row, 1, dict(proposal), now=clock(), timers=TIMERS))  # fmt: skip
        return out

    evals = [t for t in propose(gen2, again) if isinstance(t, scheduler.EvaluateTask)]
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
