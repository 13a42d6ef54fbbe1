"""Helpers that drive the scheduler's transactions as a perfect transport would: a run
config with the synthetic evaluator, a worker, and generate/evaluate steps."""

from sqlalchemy import select

from robomorph.shared.coordination import (
    attempts,
    evolution_state,
    lifecycle,
    outbox,
    proposals,
    runs,
    worker_registry,
)
from robomorph.shared.coordination.evaluation import evaluate_payload
from robomorph.shared.coordination.generation import generate_proposal
from robomorph.shared.db.models import Evaluation
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.runconfig import RunConfig

TIMERS = outbox.Timers(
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
    return tx(sessions, lambda s: worker_registry.register_worker(
        s, name=name, kind="gpu", queue=f"gpu.{name}", slots=slots, host="h", device="cpu", now=clock(),
    ).name)  # fmt: skip


def start(sessions, clock, cfg=None):
    def go(s):
        run = runs.create_run(s, cfg or config(), now=clock())
        return run.id, lifecycle.start_run(s, run, now=clock(), timers=TIMERS)

    return tx(sessions, go)


def generate(sessions, clock, task):
    payload = tx(
        sessions,
        lambda s: proposals.generate_payload(s, task.design_row, task.attempt, now=clock()),
    )
    if payload is None:
        return []
    proposal = generate_proposal(payload)
    return tx(
        sessions,
        lambda s: proposals.record_proposal(
            s, task.design_row, task.attempt, proposal, now=clock(), timers=TIMERS
        ),
    )


def evaluate(sessions, clock, task, worker="w1"):
    payload = tx(
        sessions,
        lambda s: attempts.claim_evaluation(
            s, task.evaluation, task.attempt, worker, claim_id="c", now=clock(), timers=TIMERS
        ),
    )
    if payload is None:
        return []
    result = evaluate_payload(payload)
    return tx(
        sessions,
        lambda s: attempts.complete_evaluation(
            s, task.evaluation, task.attempt, result, now=clock(), timers=TIMERS
        ),
    )


def drive(sessions, clock, tasks, worker="w1"):
    """Run every task to quiescence, like a perfect transport."""
    tasks = list(tasks)
    while tasks:
        t = tasks.pop(0)
        if isinstance(t, outbox.GenerateTask):
            tasks += generate(sessions, clock, t)
        elif isinstance(t, outbox.VideoTask):
            continue  # videos need a recorded rollout; the synthetic evaluator has none
        else:
            tasks += evaluate(sessions, clock, t, worker=t.worker)


def dispatched(sessions, worker):
    with sessions() as s:
        return s.scalars(
            select(Evaluation).where(Evaluation.worker == worker, Evaluation.status == "dispatched")
        ).all()


def evaluation_payload(cfg=None, seed=11, **extra):
    """What a claimed evaluation of one of the run's initial few-shots carries."""
    cfg = cfg or config()
    text = evolution_state.fewshots(evolution_state.initial_state(cfg), cfg)[0]["design_text"]
    return {"design_text": text, "config": cfg.model_dump(mode="json"), "seed": seed, **extra}
