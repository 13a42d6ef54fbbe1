"""Sending scheduler tasks: to Celery queues (the service) by task name, each task's one
argument a queue message of the worker protocol (`robomorph.shared.protocol.messages`).

Tasks are sent only after the transaction that produced them committed. A send that
fails (broker down) is not lost: the sweeper's `resend_undelivered` sends it again.
"""

from __future__ import annotations

import logging
from typing import Protocol

from kombu import Queue

from robomorph.shared.coordination.outbox import EvaluateTask, GenerateTask, Task, VideoTask
from robomorph.shared.queues import (
    GENERATE_QUEUE,
    TASK_EVALUATE,
    TASK_GENERATE,
    TASK_VIDEO,
    validate_queue,
)

log = logging.getLogger(__name__)


class Dispatcher(Protocol):
    def send(self, tasks: list[Task]) -> None: ...


class CeleryDispatcher:
    """Producer side only: a bare Celery app with the shared configuration."""

    def __init__(self, settings) -> None:
        from celery import Celery

        from robomorph.shared.queues import celery_config

        self.app = Celery("robomorph-coordinator")
        self.app.conf.update(celery_config(settings))

    def send(self, tasks: list[Task]) -> None:
        for task in tasks:
            try:
                if isinstance(task, GenerateTask):
                    self.app.send_task(
                        TASK_GENERATE,
                        args=[task.message().wire()],
                        queue=Queue(GENERATE_QUEUE, routing_key=GENERATE_QUEUE),
                        task_id=f"gen-{task.design_row}-{task.attempt}",
                    )  # fmt: skip
                elif isinstance(task, VideoTask):
                    self.app.send_task(
                        TASK_VIDEO, args=[task.message().wire()],
                        queue=Queue(GENERATE_QUEUE, routing_key=GENERATE_QUEUE),
                        task_id=f"video-{task.design_row}",
                    )  # fmt: skip
                elif isinstance(task, EvaluateTask):
                    name = validate_queue(task.queue)
                    self.app.send_task(
                        TASK_EVALUATE,
                        args=[task.message().wire()],
                        queue=Queue(name, routing_key=name),
                        task_id=f"eval-{task.evaluation}-{task.attempt}",
                    )  # fmt: skip
            except Exception as exc:  # the database keeps the task; the sweeper resends
                log.warning("could not send %s: %s", task, exc)

    def queue_lengths(self, names: list[str]) -> dict[str, int]:
        try:
            with self.app.connection_for_write() as conn:
                client = conn.default_channel.client
                return {n: int(client.llen(n)) for n in names}
        except Exception:
            return {}


class NullDispatcher:
    """For a coordinator that only serves (e.g. `serve --no-sweeper` over a finished run)."""

    def send(self, tasks: list[Task]) -> None:
        pass
