"""Batch claims (`batch_claims.claim_batch`, issue 41): a worker that holds one attempt claims
queued evaluations of its design's topology and its run's batch settings, and nothing
else; each claimed one is an attempt of its own, leased, heartbeated, expired and
completed alone."""

from datetime import timedelta

from sqlalchemy import select

from robomorph.shared.coordination import (
    attempts,
    batch_claims,
    columns,
    dispatch,
    lifecycle,
    sweeper,
    worker_registry,
)
from robomorph.shared.coordination.evaluation import batch_key, evaluate_payload
from robomorph.shared.db.models import DesignRow, Evaluation
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.runconfig import RunConfig
from tests.coordination.bench import TIMERS, add_worker, config, generate, start, tx


def sac_config(seed: int = 5, **fields) -> RunConfig:
    """A SAC run (it trains in batches) with the synthetic stand-in (no physics here)."""
    evolution = EvolutionConfig(generator="mutation", generations=1, population=6, k=2, seed=seed)
    return RunConfig(evaluator="synthetic", controller="sac", preset="smoke", pictures=False,
                     evolution=evolution, **fields)  # fmt: skip


def queued_run(sessions, clock, cfg: RunConfig, topologies: str) -> tuple[str, list[int]]:
    """A started run whose proposals all wait as queued evaluations (there is no worker
    yet); its first evaluations' designs get the topology keys `topologies` (one letter
    each), the rest "z". The key only orders and groups work: the test sets it, rather
    than search the generator for designs that share one."""
    run_id, tasks = start(sessions, clock, cfg)
    assert [e for t in tasks for e in generate(sessions, clock, t)] == []  # none sent

    def assign(s):
        evs = s.scalars(
            select(Evaluation).where(Evaluation.run_id == run_id).order_by(Evaluation.id)
        ).all()
        assert len(evs) >= len(topologies), "fewer distinct designs than the test needs"
        for i, ev in enumerate(evs):
            key = topologies[i] if i < len(topologies) else "f"
            s.get(DesignRow, ev.design_row).topology = key * 8
        return [ev.id for ev in evs[: len(topologies)]]

    return run_id, tx(sessions, assign)


def claim_leader(sessions, clock):
    """The first evaluation dispatched to a new one-slot worker, claimed (claim id "c")."""
    add_worker(sessions, clock, slots=1)
    (task,) = tx(sessions, lambda s: dispatch.dispatch_evaluations(s, now=clock(), timers=TIMERS))
    assert tx(sessions, lambda s: attempts.claim_evaluation(
        s, task.evaluation, task.attempt, "w1", claim_id="c", now=clock(), timers=TIMERS
    ))  # fmt: skip
    return task


def claim_batch(sessions, clock, task, more: int, claim_id: str = "c"):
    return tx(sessions, lambda s: batch_claims.claim_batch(
        s, task.evaluation, task.attempt, "w1", claim_id=claim_id, more=more, now=clock(),
        timers=TIMERS,
    ))  # fmt: skip


def rows(sessions, ids) -> dict[int, tuple]:
    """Each evaluation's (status, worker, attempt)."""
    with sessions() as s:
        evs = {i: s.get(Evaluation, i) for i in ids}
        return {i: (e.status, e.worker, e.attempt) for i, e in evs.items()}


def test_a_batch_takes_queued_designs_of_its_topology_and_settings_and_leaves_the_rest(
    sessions, clock
):
    _, (a0, a1, b0, a2) = queued_run(sessions, clock, sac_config(5), "aaba")
    _, (c0, c1) = queued_run(sessions, clock, sac_config(6), "aa")  # other seed, same settings
    other = sac_config(7, sim_overrides={"learning_rate": 1e-3})
    _, (d0,) = queued_run(sessions, clock, other, "a")  # same topology, other settings
    assert batch_key(other) != batch_key(sac_config(5)) == batch_key(sac_config(6))

    task = claim_leader(sessions, clock)
    assert task.evaluation == a0  # dispatch's order: the oldest of each topology first
    claimed = claim_batch(sessions, clock, task, more=3)
    # its own run's first, oldest first; then another run of the same settings
    assert [p.evaluation for p in claimed] == [a1, a2, c0]
    assert all(p.attempt == 1 and p.design_text for p in claimed)
    seeds = {p.evaluation: p.seed for p in claimed}
    assert len(set(seeds.values())) == 3  # each its own slot's seed, as dispatched alone
    state = rows(sessions, [a0, a1, a2, c0, c1, b0, d0])
    assert {i: state[i] for i in (a0, a1, a2, c0)} == dict.fromkeys(
        (a0, a1, a2, c0), ("running", "w1", 1)
    )
    # another topology, a full batch's leftovers and other settings stay queued
    assert {i: state[i][0] for i in (c1, b0, d0)} == dict.fromkeys((c1, b0, d0), "queued")


def test_a_batch_claim_again_returns_what_it_holds_and_tops_it_up(sessions, clock):
    _, (a0, a1, a2, a3) = queued_run(sessions, clock, sac_config(), "aaaa")
    task = claim_leader(sessions, clock)
    first = claim_batch(sessions, clock, task, more=2)
    again = claim_batch(sessions, clock, task, more=2)  # the reply was lost: asked again
    assert [p.evaluation for p in first] == [p.evaluation for p in again] == [a1, a2]
    assert [p.attempt for p in again] == [1, 1]  # no attempt spent twice
    more = claim_batch(sessions, clock, task, more=3)
    assert [p.evaluation for p in more] == [a1, a2, a3]
    assert claim_batch(sessions, clock, task, more=3, claim_id="other") == []  # not its claim


def test_nothing_joins_a_run_that_does_not_batch_or_a_draining_worker(sessions, clock):
    mppi = config(population=6, generations=1)
    baked = sac_config(sim_overrides={"model_in_state": False})  # the design not an argument
    assert batch_key(mppi) is None and batch_key(baked) is None
    _, (m0, m1) = queued_run(sessions, clock, mppi, "aa")
    task = claim_leader(sessions, clock)
    assert claim_batch(sessions, clock, task, more=4) == []
    assert rows(sessions, [m1])[m1][0] == "queued"

    _, (a0, a1, a2) = queued_run(sessions, clock, sac_config(), "aaa")
    tx(sessions, lambda s: worker_registry.worker_heartbeat(s, "w1", now=clock(), draining=True))
    ev_task = tx(sessions, lambda s: _dispatch_to(s, a0, clock))
    assert tx(sessions, lambda s: attempts.claim_evaluation(
        s, a0, ev_task, "w1", claim_id="d", now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert tx(sessions, lambda s: batch_claims.claim_batch(
        s, a0, ev_task, "w1", claim_id="d", more=2, now=clock(), timers=TIMERS
    )) == []  # fmt: skip


def _dispatch_to(s, evaluation, clock) -> int:
    """Send one evaluation to w1 by hand (a draining worker gets no dispatch)."""
    ev = s.get(Evaluation, evaluation)
    ev.attempt += 1
    ev.status, ev.worker = "dispatched", "w1"
    ev.lease_expires_at = clock() + timedelta(seconds=TIMERS.dispatch_timeout_s)
    return ev.attempt


def test_each_attempt_of_a_batch_keeps_its_own_lease_cancel_and_result(sessions, clock):
    _, (a0, a1, a2) = queued_run(sessions, clock, sac_config(5), "aaa")
    run_c, (c0,) = queued_run(sessions, clock, sac_config(6), "a")
    task = claim_leader(sessions, clock)
    extra = {p.evaluation: p for p in claim_batch(sessions, clock, task, more=3)}
    assert sorted(extra) == [a1, a2, c0]

    # another run's attempt in the batch is cancelled alone, at its heartbeat
    tx(sessions, lambda s: lifecycle.cancel_run(s, run_c, now=clock()))

    def beat(evaluation, attempt):
        return tx(sessions, lambda s: attempts.heartbeat_evaluation(
            s, evaluation, attempt, "w1", {"phase": "train"}, now=clock(), timers=TIMERS
        ))  # fmt: skip

    clock.advance(TIMERS.lease_s - 5)
    assert beat(c0, 1).cancel and not beat(a1, 1).cancel and not beat(a0, task.attempt).cancel
    with sessions() as s:
        assert columns.aware(s.get(Evaluation, a1).lease_expires_at) == clock() + timedelta(
            seconds=TIMERS.lease_s
        )
    # a2 sent no heartbeat: its lease alone expires, and it goes back to the queue
    clock.advance(10)
    tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))
    state = rows(sessions, [a0, a1, a2])
    assert state[a2] == ("queued", None, 1) and state[a1][0] == state[a0][0] == "running"
    with sessions() as s:
        assert s.get(Evaluation, a2).history[-1]["outcome"] == "lease_expired"

    # each completes with its own result; a late result of the expired attempt is refused
    for evaluation, payload in ((a1, extra[a1]), (a2, extra[a2])):
        tx(sessions, lambda s, e=evaluation, p=payload: attempts.complete_evaluation(
            s, e, p.attempt, evaluate_payload(p), now=clock(), timers=TIMERS
        ))  # fmt: skip
    with sessions() as s:
        done, late = s.get(Evaluation, a1), s.get(Evaluation, a2)
        assert done.status == "done" and done.fitness == evaluate_payload(extra[a1]).fitness
        assert late.status == "queued" and late.result is None


def test_a_batch_holds_one_slot_so_the_workers_other_slots_still_get_work(sessions, clock):
    _, (a0, a1, a2, b0, b1) = queued_run(sessions, clock, sac_config(), "aaabb")
    add_worker(sessions, clock, slots=2)
    sent = tx(sessions, lambda s: dispatch.dispatch_evaluations(s, now=clock(), timers=TIMERS))
    assert sorted(t.evaluation for t in sent) == [a0, b0]  # one per topology first
    task = next(t for t in sent if t.evaluation == a0)
    assert tx(sessions, lambda s: attempts.claim_evaluation(
        s, a0, task.attempt, "w1", claim_id="c", now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert [p.evaluation for p in claim_batch(sessions, clock, task, more=4)] == [a1, a2]
    # slot 1 trains three designs, slot 2 waits for b0: no slot is free, nothing is sent
    assert (
        tx(sessions, lambda s: dispatch.dispatch_evaluations(s, now=clock(), timers=TIMERS)) == []
    )
    with sessions() as s:
        assert dispatch.slots_in_use(s)["w1"] == 2
    # b0 done: its slot is free again, and b1 goes to it while the batch still trains
    other = next(t for t in sent if t.evaluation == b0)
    payload = tx(sessions, lambda s: attempts.claim_evaluation(
        s, b0, other.attempt, "w1", claim_id="d", now=clock(), timers=TIMERS
    ))  # fmt: skip
    after = tx(sessions, lambda s: attempts.complete_evaluation(
        s, b0, other.attempt, evaluate_payload(payload), now=clock(), timers=TIMERS
    ))  # fmt: skip
    assert [t.evaluation for t in after] == [b1]


def peek(sessions, clock, task, *, most: int, groups: int, claim_id: str = "c"):
    return tx(sessions, lambda s: batch_claims.peek_batches(
        s, task.evaluation, task.attempt, "w1", claim_id=claim_id, most=most, groups=groups,
    ))  # fmt: skip


def test_a_peek_shows_the_next_batches_topology_by_topology_and_claims_nothing(sessions, clock):
    _, (a0, a1, b0, a2, b1) = queued_run(sessions, clock, sac_config(5), "aabab")
    _, (c0,) = queued_run(sessions, clock, sac_config(6), "c")  # another run, same settings
    other = sac_config(7, sim_overrides={"learning_rate": 1e-3})
    _, (d0, d1) = queued_run(sessions, clock, other, "bb")  # other settings: never shown
    task = claim_leader(sessions, clock)
    assert task.evaluation == a0
    assert [p.evaluation for p in claim_batch(sessions, clock, task, more=1)] == [a1]
    before = rows(sessions, [a2, b0, b1, c0, d0, d1])
    groups = peek(sessions, clock, task, most=2, groups=3)
    # in the order their oldest came (b0 before a2), up to `most` each; c from another run
    assert [[p.evaluation for p in g] for g in groups] == [[b0, b1], [a2], [c0]]
    assert all(p.design_text and p.config for g in groups for p in g)
    assert [len(g) for g in peek(sessions, clock, task, most=8, groups=1)] == [2]
    assert rows(sessions, [a2, b0, b1, c0, d0, d1]) == before  # nothing claimed or sent
    assert peek(sessions, clock, task, most=2, groups=3, claim_id="other") == []  # not its claim


def test_a_peek_of_a_run_that_does_not_batch_is_empty(sessions, clock):
    mppi = config(population=6, generations=1)
    _, (m0, m1) = queued_run(sessions, clock, mppi, "aa")
    task = claim_leader(sessions, clock)
    assert peek(sessions, clock, task, most=4, groups=2) == []
