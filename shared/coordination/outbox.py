"""What a scheduler transaction returns: the tasks to send once the caller commits.

Every transaction of the scheduler (`runs`, `lifecycle`, `proposals`, `attempts`,
`barrier`, `sweeper`, `worker_registry`) takes an open `Session`, changes rows, and
returns these; the caller sends them *after* it commits (the outbox rule: never enqueue
inside a transaction), to Celery queues (the coordinator) or to in-process executors
(the embedded runner). `Timers` are the leases, timeouts and limits those transactions
apply.
The principles they keep: ARCHITECTURE.md, CELERY_OPS.md §2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from robomorph.shared.protocol.messages import EvaluateMessage, GenerateMessage, VideoMessage


@dataclass(frozen=True)
class GenerateTask:
    design_row: int
    attempt: int

    def message(self) -> GenerateMessage:
        """What the generate queue carries to a worker."""
        return GenerateMessage.build(design_row=self.design_row, attempt=self.attempt)


@dataclass(frozen=True)
class EvaluateTask:
    evaluation: int
    attempt: int
    queue: str
    worker: str

    def message(self) -> EvaluateMessage:
        """What the worker's GPU queue carries to it."""
        return EvaluateMessage.build(evaluation=self.evaluation, attempt=self.attempt)


@dataclass(frozen=True)
class VideoTask:
    """Render the trained policy's recorded rollout of a design (best-effort)."""

    design_row: int

    def message(self) -> VideoMessage:
        return VideoMessage.build(design_row=self.design_row)


Task = GenerateTask | EvaluateTask | VideoTask


@dataclass(frozen=True)
class Timers:
    lease_s: float = 120.0
    dispatch_timeout_s: float = 600.0
    generate_timeout_s: float = 900.0
    worker_offline_s: float = 60.0
    # the operator's cap on a run's proposals in flight (`window.in_flight_limit`)
    proposals_in_flight_max: int = 64

    @classmethod
    def from_settings(cls, settings: Any) -> Timers:
        return cls(
            lease_s=settings.lease_s,
            dispatch_timeout_s=settings.dispatch_timeout_s,
            generate_timeout_s=settings.generate_time_limit_s,
            worker_offline_s=settings.worker_offline_s,
            proposals_in_flight_max=settings.proposals_in_flight_max,
        )
