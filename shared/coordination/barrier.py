"""The generation barrier: a generation opens with its few-shots and one design row per
slot, and closes exactly once, when every design of it is terminal.

Completions of one generation serialise on its row (`FOR UPDATE` on Postgres,
`BEGIN IMMEDIATE` on SQLite) and the advance is one conditional update that exactly one
transaction wins; the winner tells the engine the generation (`evolution_state.select`)
and opens the next, or ends the run.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.outbox import Task, Timers
from robomorph.shared.coordination.runs import run_config
from robomorph.shared.coordination.videos import final_videos, video_tasks
from robomorph.shared.coordination.window import send_proposals
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    Generation,
    GenerationStatus,
    LLMCall,
    Run,
    RunStatus,
)
from robomorph.shared.runconfig import RunConfig


def lock_generation(s: Session, run_id: str, number: int) -> Generation | None:
    return s.scalars(
        select(Generation)
        .where(Generation.run_id == run_id, Generation.number == number)
        .with_for_update()
    ).first()


def open_generation(
    s: Session, run: Run, config: RunConfig, number: int, *, now: datetime, timers: Timers
) -> list[Task]:
    """Generation `number` opens: its few-shots, one row per slot (unsent, attempt 0),
    and the generate tasks of as many as the run's window holds (`window`)."""
    fewshots = evolution_state.fewshots(run.engine_state, config)
    s.add(
        Generation(
            run_id=run.id,
            number=number,
            status=GenerationStatus.GENERATING,
            fewshots=fewshots,
            started_at=now,
        )  # fmt: skip
    )
    run.current_generation = number
    parents = _fewshot_rows(s, run.id, number, fewshots)
    for slot in range(config.evolution.population):
        s.add(
            DesignRow(
                run_id=run.id,
                generation=number,
                slot=slot,
                status=DesignStatus.PENDING,
                attempt=0,
                parents=parents,
                created_at=now,
                updated_at=now,
            )  # fmt: skip
        )
    s.flush()
    return send_proposals(s, run, config, number, timers=timers, now=now)


def _fewshot_rows(s: Session, run_id: str, number: int, fewshots: list[dict]) -> list[int]:
    """The design rows behind a generation's few-shots, in few-shot order: for each elite
    (a design id told at an earlier barrier) the first row of the run that evaluated it.
    The initial random few-shots were never evaluated and have no row."""
    wanted = [f["design_id"] for f in fewshots if f.get("design_id")]
    if not wanted:
        return []
    first: dict[str, int] = {}
    rows = s.execute(
        select(DesignRow.design_id, DesignRow.id)
        .where(
            DesignRow.run_id == run_id,
            DesignRow.generation < number,
            DesignRow.design_id.in_(wanted),
            DesignRow.status == DesignStatus.EVALUATED,
        )
        .order_by(DesignRow.generation, DesignRow.slot)
    )
    for design_id, row_id in rows:
        first.setdefault(design_id, row_id)
    return [first[d] for d in dict.fromkeys(wanted) if d in first]


def maybe_advance(
    s: Session, run: Run, number: int, *, now: datetime, timers: Timers
) -> list[Task]:
    """If every design of generation `number` is terminal, advance exactly once."""
    gen = lock_generation(s, run.id, number)
    if gen is None or gen.status == GenerationStatus.DONE or run.status != RunStatus.RUNNING:
        return []
    rows = s.scalars(
        select(DesignRow)
        .where(DesignRow.run_id == run.id, DesignRow.generation == number)
        .order_by(DesignRow.slot)
    ).all()
    if any(r.status not in DesignStatus.TERMINAL for r in rows):
        if gen.status == GenerationStatus.GENERATING and all(
            r.status != DesignStatus.PENDING for r in rows
        ):
            gen.status = GenerationStatus.EVALUATING
        return []
    won = s.execute(
        update(Generation)
        .where(Generation.id == gen.id, Generation.status != GenerationStatus.DONE)
        .values(status=GenerationStatus.DONE, finished_at=now)
        .execution_options(synchronize_session=False)
    ).rowcount
    if won != 1:
        return []
    s.refresh(gen)
    config = run_config(run)
    usage = {  # a call without a price (unknown model) leaves its design's cost unknown
        design_row: (int(p or 0), int(c or 0), float(cost or 0.0) if priced == calls else None)
        for design_row, p, c, cost, priced, calls in s.execute(
            select(LLMCall.design_row, func.sum(LLMCall.prompt_tokens),
                   func.sum(LLMCall.completion_tokens), func.sum(LLMCall.cost_usd),
                   func.count(LLMCall.cost_usd), func.count())
            .where(LLMCall.design_row.in_([r.id for r in rows]))
            .group_by(LLMCall.design_row)
        )
    }  # fmt: skip
    state, stats = evolution_state.select(run.engine_state, config, number, rows, usage=usage)
    run.engine_state = state
    run.best_fitness = stats.get("best_fitness")
    if stats.get("best_generation") is not None:
        run.best_design = s.scalar(
            select(DesignRow.id).where(
                DesignRow.run_id == run.id,
                DesignRow.generation == stats["best_generation"],
                DesignRow.slot == stats["best_slot"],
            )
        )
    stats["best_design_row"] = run.best_design
    gen.stats = stats
    run.updated_at = now
    videos = video_tasks(s, run, config, rows, stats, now=now)
    budget = config.evolution.budget_usd
    over_budget = budget is not None and run.cost_usd >= budget
    if state.get("phase") == "done" or number >= config.evolution.generations or over_budget:
        run.status = RunStatus.COMPLETED
        run.finished_at = now
        if over_budget or state.get("stop_reason"):
            run.error = f"stopped early: LLM budget of {budget} USD spent"
        return videos + final_videos(s, run, config, state, now=now)
    # the next generation's tasks go first: they are on the critical path, videos are not
    return open_generation(s, run, config, number + 1, now=now, timers=timers) + videos
