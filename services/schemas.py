"""The API's response models, one family per entity (RunPublic, RunsPublic, ...).

The workers' request and reply models are the protocol's: `robomorph.shared.protocol.messages`."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field


class ErrorBody(BaseModel):
    code: str
    message: str


class Progress(BaseModel):
    designs: int = 0
    pending: int = 0
    invalid: int = 0
    evaluating: int = 0
    evaluated: int = 0
    failed: int = 0
    reused: int = 0
    evaluations_running: int = 0
    evaluations_queued: int = 0


class RunPublic(BaseModel):
    id: str
    name: str | None
    experiment: str | None
    status: str
    terrain: str
    generator: str
    controller: str
    preset: str
    seed: int
    current_generation: int
    generations_total: int
    best_fitness: float | None
    best_design: int | None
    cost_usd: float
    prompt_tokens: int
    completion_tokens: int
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    elapsed_s: float | None = None
    progress: Progress | None = None
    config: dict[str, Any] | None = None


class RunsPublic(BaseModel):
    items: list[RunPublic]
    total: int
    limit: int
    offset: int


class GenerationPublic(BaseModel):
    number: int
    status: str
    fewshots: list[dict[str, Any]]
    stats: dict[str, Any] | None
    started_at: datetime
    finished_at: datetime | None


class EvaluationPublic(BaseModel):
    id: int
    status: str
    attempt: int
    max_attempts: int
    worker: str | None
    fitness: float | None
    error_code: str | None
    error_message: str | None
    progress: dict[str, Any] | None
    device: str | None
    history: list[dict[str, Any]]
    result: dict[str, Any] | None = None


class DesignPublic(BaseModel):
    id: int
    run_id: str
    generation: int
    slot: int
    status: str
    design_id: str | None
    text: str | None
    reasoning: str | None
    error_code: str | None
    error_message: str | None
    fitness: float | None
    reused_from: int | None
    plan: dict[str, Any] | None
    parents: list[int] | None
    has_picture: bool = False
    has_video: bool = False
    evaluation: EvaluationPublic | None = None


class DesignDetail(DesignPublic):
    prompt: dict[str, Any] | None = None
    raw_reply: str | None = None
    xml_url: str | None = None


class DesignsPublic(BaseModel):
    items: list[DesignPublic]
    total: int


class WorkerPublic(BaseModel):
    name: str
    kind: str
    queue: str
    slots: int
    host: str | None
    device: str | None
    status: str
    last_heartbeat: datetime
    heartbeat_age_s: float
    current_tasks: list[dict[str, Any]] = Field(default_factory=list)
