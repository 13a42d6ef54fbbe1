"""The worker registry: register (again), heartbeat, drain and leave."""

import pytest
from sqlalchemy import select

from robomorph.shared.coordination import worker_registry
from robomorph.shared.db.models import Evaluation, Worker
from robomorph.shared.errors import NotFoundError
from tests.coordination.bench import TIMERS, add_worker, config, generate, start, tx


def test_registering_again_updates_the_worker_and_brings_it_back_online(sessions, clock):
    add_worker(sessions, clock, slots=2)
    tx(sessions, lambda s: worker_registry.deregister_worker(s, "w1", now=clock(), timers=TIMERS))
    clock.advance(5)
    tx(sessions, lambda s: worker_registry.register_worker(
        s, name="w1", kind="gpu", queue="gpu.w1b", slots=4, host="h2", device="cuda:0", now=clock(),
    ))  # fmt: skip
    with sessions() as s:
        (w,) = s.scalars(select(Worker)).all()
        assert (w.status, w.queue, w.slots, w.host, w.device) == (
            "online",
            "gpu.w1b",
            4,
            "h2",
            "cuda:0",
        )


def test_a_heartbeat_from_an_unknown_worker_is_not_found(sessions, clock):
    with sessions() as s, pytest.raises(NotFoundError, match="register first"):
        worker_registry.worker_heartbeat(s, "ghost", now=clock())


def test_a_draining_worker_stays_draining_until_it_registers_again(sessions, clock):
    add_worker(sessions, clock)
    beat = worker_registry.worker_heartbeat
    assert tx(sessions, lambda s: beat(s, "w1", now=clock(), draining=True).status) == "draining"
    clock.advance(10)
    assert tx(sessions, lambda s: beat(s, "w1", now=clock()).status) == "draining"
    add_worker(sessions, clock)
    assert tx(sessions, lambda s: beat(s, "w1", now=clock()).status) == "online"


def test_a_leaving_workers_unclaimed_work_goes_to_another_with_a_new_attempt(sessions, clock):
    add_worker(sessions, clock, slots=2)
    _, tasks = start(sessions, clock, config(population=2, generations=1))
    sent = [e for t in tasks for e in generate(sessions, clock, t)]
    assert {e.worker for e in sent} == {"w1"}
    add_worker(sessions, clock, name="w2", slots=2)
    resent = tx(
        sessions, lambda s: worker_registry.deregister_worker(s, "w1", now=clock(), timers=TIMERS)
    )
    assert sorted(e.evaluation for e in resent) == sorted(e.evaluation for e in sent)
    assert {(e.worker, e.queue, e.attempt) for e in resent} == {("w2", "gpu.w2", 2)}
    with sessions() as s:
        assert s.get(Worker, "w1").status == "offline"
        assert {ev.worker for ev in s.scalars(select(Evaluation)).all()} == {"w2"}


def test_an_unknown_worker_leaving_changes_nothing(sessions, clock):
    assert tx(
        sessions, lambda s: worker_registry.deregister_worker(s, "ghost", now=clock(), timers=TIMERS)
    ) == []  # fmt: skip
