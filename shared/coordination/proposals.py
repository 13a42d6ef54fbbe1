"""The coordinator's side of a generate task: what the task needs, and its proposal
recorded once (invalid ones with their error, valid ones queued for evaluation or
reusing an earlier evaluation of the same design), with the LLM's usage and cost."""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.barrier import maybe_advance
from robomorph.shared.coordination.columns import clip, decode_picture
from robomorph.shared.coordination.dispatch import dispatch_evaluations, topology_key
from robomorph.shared.coordination.generation import generation_request
from robomorph.shared.coordination.outbox import Task, Timers
from robomorph.shared.coordination.runs import get_run, run_config
from robomorph.shared.coordination.window import send_proposals
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    EvalStatus,
    Evaluation,
    Generation,
    LLMCall,
    Run,
    RunStatus,
)
from robomorph.shared.evolution.llm_generator import proposal_cost_bound
from robomorph.shared.protocol.messages import DesignProposal, GeneratePayload, Usage
from robomorph.shared.runconfig import RunConfig


def generate_payload(
    s: Session, design_row: int, attempt: int, *, now: datetime
) -> GeneratePayload | None:
    """What a generate task needs, or None when the attempt is stale."""
    row = s.get(DesignRow, design_row)
    if row is None or row.attempt != attempt or row.status != DesignStatus.PENDING:
        return None
    run = s.get(Run, row.run_id)
    if run is None or run.status != RunStatus.RUNNING:
        return None
    gen = s.scalars(
        select(Generation).where(Generation.run_id == run.id, Generation.number == row.generation)
    ).one()
    row.updated_at = now  # taken: the sweeper resends only long-untouched generate tasks
    if row.taken_at is None:
        row.taken_at = now
    config = run_config(run)
    payload = GeneratePayload(
        design_row=row.id,
        attempt=attempt,
        run_id=run.id,
        generation=row.generation,
        slot=row.slot,
        config=run.config,
        fewshots=gen.fewshots,
        remeasure=evolution_state.remeasure(run.engine_state, config, row.slot),
    )
    evolution = config.evolution
    if evolution.budget_usd is not None and evolution.generator == "llm":
        if payload.remeasure is None:
            payload.llm_budget_usd = _reserve_budget(s, run, config, row, payload)
    return payload


def _reserve_budget(
    s: Session, run: Run, config: RunConfig, row: DesignRow, payload: GeneratePayload
) -> float | None:
    """What this slot may spend: the most its LLM calls can cost (`proposal_cost_bound`),
    held on its row until its proposal is recorded, if that fits the run's budget beside
    what is spent and what its other pending rows hold; else 0 (sent nothing, the slot
    fails with `llm_budget_exceeded`). A new attempt of the row replaces its hold.
    Reservations of one run serialise on its row (FOR UPDATE; SQLite has one writer).
    None for a model without a price: its client refuses the budget (`llm_unknown_price`)."""
    most = proposal_cost_bound(config.evolution, generation_request(config, payload).prompt)
    if most is None:
        return None
    spent = s.scalar(select(Run.cost_usd).where(Run.id == run.id).with_for_update())
    held = s.scalar(
        select(func.coalesce(func.sum(DesignRow.llm_reserved_usd), 0.0)).where(
            DesignRow.run_id == run.id,
            DesignRow.status == DesignStatus.PENDING,
            DesignRow.id != row.id,
        )
    )
    grant = most if spent + held + most <= config.evolution.budget_usd else 0.0
    row.llm_reserved_usd = grant
    return grant


def record_proposal(
    s: Session, design_row: int, attempt: int, proposal: DesignProposal | Mapping[str, Any],
    *, now: datetime, timers: Timers,
) -> list[Task]:  # fmt: skip
    """Store a generated proposal: invalid ones are recorded with their error and skipped;
    valid ones are evaluated (or reuse an earlier evaluation of the same design, unless
    the slot re-measures a member of Q). Its place in the run's window goes to the next
    unsent row of the generation (`window`)."""
    proposal = DesignProposal.model_validate(proposal)
    row = s.get(DesignRow, design_row, with_for_update=True)
    if row is None or row.attempt != attempt or row.status != DesignStatus.PENDING:
        return []  # a duplicate or stale delivery: one effect only
    run = get_run(s, row.run_id)
    config = run_config(run)
    tasks = _store_proposal(s, run, config, row, proposal, now=now, timers=timers)
    return send_proposals(s, run, config, row.generation, timers=timers, now=now) + tasks


def _store_proposal(
    s: Session, run: Run, config: RunConfig, row: DesignRow, proposal: DesignProposal, *,
    now: datetime, timers: Timers,
) -> list[Task]:  # fmt: skip
    row.llm_reserved_usd = None  # what it spent is added to the run's cost below, at once
    row.raw_reply = clip(proposal.raw_reply, 200_000)
    row.reasoning = clip(proposal.reasoning, 50_000)
    row.prompt = proposal.prompt
    row.updated_at = now
    if proposal.usage is not None:
        _record_llm_call(s, run, row, proposal.usage, now=now)
    checked = evolution_state.check_proposal(proposal, config)
    row.text = checked.text
    if checked.ok and proposal.picture_b64:
        row.picture = decode_picture(proposal.picture_b64)
    if not checked.ok:
        row.status = DesignStatus.INVALID
        row.error_code, row.error_message = checked.error_code, clip(checked.error_message, 5000)
        return maybe_advance(s, run, row.generation, now=now, timers=timers)
    row.design_id, row.plan = checked.design_id, checked.plan
    row.topology = topology_key(proposal.topology)
    planned = evolution_state.remeasure(run.engine_state, config, row.slot)
    remeasure = planned is not None and planned["design_id"] == checked.design_id
    if not config.evolution.reevaluate_duplicates and not remeasure:
        # The same design evaluated earlier, or being evaluated now (a repeat within the
        # generation): reuse it. A repeat of one in flight gets its fitness (or failure)
        # when that evaluation ends (`_settle_repeats`); the barrier waits for it anyway.
        earlier = s.scalars(
            select(DesignRow)
            .where(
                DesignRow.run_id == run.id,
                DesignRow.design_id == checked.design_id,
                DesignRow.status.in_((DesignStatus.EVALUATED, DesignStatus.EVALUATING)),
                DesignRow.id != row.id,
            )
            .order_by(DesignRow.status != DesignStatus.EVALUATED, DesignRow.id)
        ).first()
        if earlier is not None:
            row.status = DesignStatus.REUSED
            # the engine's fitness for it (a mean, where it was drawn again), as the engine
            # will tell this record at the barrier; a repeat of one in flight has none yet
            remembered = evolution_state.remembered_fitness(run.engine_state, checked.design_id)
            row.fitness = earlier.fitness if remembered is None else remembered
            row.reused_from = earlier.id
            return maybe_advance(s, run, row.generation, now=now, timers=timers)
    row.status = DesignStatus.EVALUATING
    s.add(
        Evaluation(
            design_row=row.id,
            run_id=run.id,
            generation=row.generation,
            status=EvalStatus.QUEUED,
            attempt=0,
            max_attempts=config.max_attempts,
            history=[],
            created_at=now,
        )  # fmt: skip
    )
    s.flush()
    return dispatch_evaluations(s, now=now, timers=timers)


def _record_llm_call(s: Session, run: Run, row: DesignRow, usage: Usage, *, now: datetime) -> None:
    call = LLMCall(
        run_id=run.id, design_row=row.id, model=usage.model,
        prompt_tokens=usage.prompt_tokens or 0, completion_tokens=usage.completion_tokens or 0,
        cost_usd=usage.cost_usd, latency_s=usage.latency_s, attempts=usage.attempts or 1,
        error_code=usage.error_code, created_at=now,
    )  # fmt: skip
    s.add(call)
    # In SQL, not read-modify-write: proposals of one run are recorded concurrently, and
    # on Postgres two such transactions would otherwise lose one's tokens and cost (the
    # budget cap reads cost_usd).
    s.execute(
        update(Run)
        .where(Run.id == run.id)
        .values(
            prompt_tokens=Run.prompt_tokens + call.prompt_tokens,
            completion_tokens=Run.completion_tokens + call.completion_tokens,
            cost_usd=Run.cost_usd + (call.cost_usd or 0.0),
        )
        .execution_options(synchronize_session=False)
    )
    s.expire(run, ["prompt_tokens", "completion_tokens", "cost_usd"])
