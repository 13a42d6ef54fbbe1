"""The relational schema: runs, generations, designs, evaluations, workers, LLM calls,
rechecks.

The database is the source of truth (ARCHITECTURE.md): the broker only carries ids.
Natural keys make every effect idempotent: a design is (run, generation, slot), an
evaluation belongs to exactly one design row, and an evaluation's `attempt` number is a
fencing token so a stale attempt cannot overwrite a newer one. Types are portable
(SQLite and Postgres); JSON columns hold frozen config and result records.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, column_property, mapped_column, relationship

# Named constraints: Alembic's batch mode on SQLite needs names to rebuild tables.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {dict: JSON, list: JSON}


class RunStatus:
    PENDING = "pending"
    RUNNING = "running"
    CANCELLING = "cancelling"
    CANCELLED = "cancelled"
    COMPLETED = "completed"
    FAILED = "failed"
    TERMINAL = (CANCELLED, COMPLETED, FAILED)


class GenerationStatus:
    GENERATING = "generating"
    EVALUATING = "evaluating"
    DONE = "done"


class DesignStatus:
    PENDING = "pending"  # waiting for its generate task
    INVALID = "invalid"  # the proposal did not parse, check or compile
    EVALUATING = "evaluating"
    EVALUATED = "evaluated"
    FAILED = "failed"  # its evaluation failed (no fitness)
    REUSED = "reused"  # same design id already evaluated in this run
    CANCELLED = "cancelled"
    TERMINAL = (INVALID, EVALUATED, FAILED, REUSED, CANCELLED)


class EvalStatus:
    QUEUED = "queued"  # in the database backlog
    DISPATCHED = "dispatched"  # sent to a worker queue
    RUNNING = "running"  # a worker claimed the attempt and holds its lease
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"
    OPEN = (QUEUED, DISPATCHED, RUNNING)
    TERMINAL = (DONE, FAILED, CANCELLED)


class Run(Base):
    __tablename__ = "runs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200))
    experiment: Mapped[str | None] = mapped_column(String(64), index=True)
    status: Mapped[str] = mapped_column(String(16), default=RunStatus.PENDING, index=True)
    config: Mapped[dict] = mapped_column(JSON)
    seed: Mapped[int] = mapped_column(Integer, default=0)
    generations_total: Mapped[int] = mapped_column(Integer)
    current_generation: Mapped[int] = mapped_column(Integer, default=0)
    best_fitness: Mapped[float | None] = mapped_column(Float)
    best_design: Mapped[int | None] = mapped_column(Integer)
    cost_usd: Mapped[float] = mapped_column(Float, default=0.0)
    prompt_tokens: Mapped[int] = mapped_column(Integer, default=0)
    completion_tokens: Mapped[int] = mapped_column(Integer, default=0)
    # the evolution engine's state after the last finished generation (resume point). It
    # grows with the run (~14 KB a generation of 32): deferred, so status polls never load it.
    engine_state: Mapped[dict | None] = mapped_column(JSON, deferred=True)
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))

    generations: Mapped[list[Generation]] = relationship(
        back_populates="run", order_by="Generation.number"
    )


class Generation(Base):
    __tablename__ = "generations"
    __table_args__ = (UniqueConstraint("run_id", "number"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    number: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default=GenerationStatus.GENERATING)
    fewshots: Mapped[list] = mapped_column(JSON, default=list)
    stats: Mapped[dict | None] = mapped_column(JSON)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))

    run: Mapped[Run] = relationship(back_populates="generations")


class DesignRow(Base):
    __tablename__ = "designs"
    __table_args__ = (
        UniqueConstraint("run_id", "generation", "slot"),
        Index("ix_designs_run_design_id", "run_id", "design_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    generation: Mapped[int] = mapped_column(Integer)
    slot: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default=DesignStatus.PENDING)
    attempt: Mapped[int] = mapped_column(Integer, default=0)  # generate-task fencing
    taken_at: Mapped[datetime | None] = mapped_column(
        DateTime(timezone=True)
    )  # a generate task started
    design_id: Mapped[str | None] = mapped_column(String(32))
    text: Mapped[str | None] = mapped_column(Text)
    reasoning: Mapped[str | None] = mapped_column(Text)
    prompt: Mapped[dict | None] = mapped_column(JSON, deferred=True)  # the whole chat request
    raw_reply: Mapped[str | None] = mapped_column(Text)
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_message: Mapped[str | None] = mapped_column(Text)
    plan: Mapped[dict | None] = mapped_column(JSON)
    # the compiled model's static structure (robomorph.shared.compiler.topology): the dispatcher
    # starts one design per topology first so the others find its programs cached
    topology: Mapped[str | None] = mapped_column(String(32))
    fitness: Mapped[float | None] = mapped_column(Float)
    # the most this pending row's LLM calls may still spend of the run's budget (`proposals`)
    llm_reserved_usd: Mapped[float | None] = mapped_column(Float)
    reused_from: Mapped[int | None] = mapped_column(Integer)
    parents: Mapped[list | None] = mapped_column(JSON)  # few-shot design rows shown
    # Media are loaded only when asked for; lists and the barrier read has_picture/has_video.
    picture: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    video: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    video_requested_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    video_attempts: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    has_picture: Mapped[bool] = column_property(picture.is_not(None))
    has_video: Mapped[bool] = column_property(video.is_not(None))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class Evaluation(Base):
    __tablename__ = "evaluations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    design_row: Mapped[int] = mapped_column(
        ForeignKey("designs.id", ondelete="CASCADE"), unique=True
    )
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    generation: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default=EvalStatus.QUEUED, index=True)
    attempt: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    worker: Mapped[str | None] = mapped_column(String(128), index=True)
    claim_id: Mapped[str | None] = mapped_column(String(64))  # the task execution holding the lease
    dispatched_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    progress: Mapped[dict | None] = mapped_column(JSON)
    fitness: Mapped[float | None] = mapped_column(Float)
    result: Mapped[dict | None] = mapped_column(
        JSON, deferred=True
    )  # with the recorded rollout: large
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_message: Mapped[str | None] = mapped_column(Text)
    device: Mapped[str | None] = mapped_column(String(128))
    history: Mapped[list] = mapped_column(JSON, default=list)  # past attempts: worker, outcome
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class Worker(Base):
    __tablename__ = "workers"

    name: Mapped[str] = mapped_column(String(128), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # "gpu" or "generate"
    queue: Mapped[str] = mapped_column(String(160))
    slots: Mapped[int] = mapped_column(Integer, default=1)
    host: Mapped[str | None] = mapped_column(String(200))
    device: Mapped[str | None] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), default="online")  # online|draining|offline
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_heartbeat: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class LLMCall(Base):
    __tablename__ = "llm_calls"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    design_row: Mapped[int | None] = mapped_column(ForeignKey("designs.id", ondelete="SET NULL"))
    model: Mapped[str] = mapped_column(String(128))
    prompt_tokens: Mapped[int] = mapped_column(Integer, default=0)
    completion_tokens: Mapped[int] = mapped_column(Integer, default=0)
    cost_usd: Mapped[float | None] = mapped_column(Float)
    latency_s: Mapped[float | None] = mapped_column(Float)
    attempts: Mapped[int] = mapped_column(Integer, default=1)
    error_code: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class RecheckStatus:
    OK = "ok"
    FAILED = "failed"  # the evaluation failed, or the recheck was interrupted during it


class Recheck(Base):
    """One seed of `robomorph recheck`: a design measured again, after (or during) a run,
    under the run's settings. A design comes from the run (`source` "run", with its
    search rank, fitness, generation and slot) or from a file (`source` "file", e.g.
    RoboGrammar's, named by `source_name`). Rows are only added: a run's own rows are
    never changed by a recheck, and a seed measured twice has two rows (the report takes
    the later)."""

    __tablename__ = "rechecks"
    __table_args__ = (Index("ix_rechecks_run_design_id", "run_id", "design_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    batch: Mapped[str] = mapped_column(String(32))  # one `recheck` command's rows
    design_id: Mapped[str] = mapped_column(String(32))
    label: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(8))  # "run" or "file"
    source_name: Mapped[str | None] = mapped_column(String(200))  # the file's name
    search_rank: Mapped[int | None] = mapped_column(Integer)
    search_fitness: Mapped[float | None] = mapped_column(Float)
    generation: Mapped[int | None] = mapped_column(Integer)
    slot: Mapped[int | None] = mapped_column(Integer)
    text: Mapped[str | None] = mapped_column(Text)  # the design measured
    terrain: Mapped[str] = mapped_column(String(32))
    controller: Mapped[str] = mapped_column(String(16))
    preset: Mapped[str] = mapped_column(String(32))
    fitness_per: Mapped[str] = mapped_column(String(16))
    settings: Mapped[dict] = mapped_column(JSON)  # SimConfig.model_dump(): every value used
    settings_hash: Mapped[str] = mapped_column(String(16))
    sim_changed: Mapped[dict] = mapped_column(JSON, default=dict)  # --sim on top of the run's
    seed: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16))  # RecheckStatus
    fitness: Mapped[float | None] = mapped_column(Float)
    rollouts: Mapped[int | None] = mapped_column(Integer)
    full_rollouts: Mapped[int | None] = mapped_column(Integer)  # ran the whole episode
    median_length: Mapped[float | None] = mapped_column(Float)
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_message: Mapped[str | None] = mapped_column(Text)
    device: Mapped[str | None] = mapped_column(String(128))
    # the EvaluationResult without its recorded trajectory
    result: Mapped[dict | None] = mapped_column(JSON, deferred=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
