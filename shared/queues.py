"""Queue and task names, and the Celery configuration every process shares.

The coordinator enqueues by task *name* (it never imports worker code); workers and
Flower load the same configuration, so the visibility timeout and queue names agree
everywhere (CELERY_OPS.md §1.3: the shortest visibility timeout wins).
"""

from __future__ import annotations

import re
from typing import Any

GENERATE_QUEUE = "generate"
GPU_QUEUE_PREFIX = "gpu."
TASK_GENERATE = "robomorph.generate_design"
TASK_EVALUATE = "robomorph.evaluate_design"
TASK_VIDEO = "robomorph.render_video"

_QUEUE_NAME = re.compile(r"^gpu\.[A-Za-z0-9][A-Za-z0-9_.@-]{0,120}$")
_WORKER_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,120}$")


def gpu_queue(worker_name: str) -> str:
    if not _WORKER_NAME.match(worker_name):
        raise ValueError(
            f"worker name {worker_name!r} must be 1-121 letters, digits, '_', '.', '@' or '-'"
        )
    return GPU_QUEUE_PREFIX + worker_name


def validate_queue(name: str) -> str:
    """Only `generate` and `gpu.<worker>` exist; anything else is a typo, not a new queue."""
    if name == GENERATE_QUEUE or _QUEUE_NAME.match(name):
        return name
    raise ValueError(
        f"unknown queue {name!r}: queues are '{GENERATE_QUEUE}' and 'gpu.<worker-name>'"
    )


def celery_config(settings: Any) -> dict[str, Any]:
    vt = settings.visibility_timeout_s
    return {
        "broker_url": settings.redis_url,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,  # attempts are capped in the database
        "task_acks_on_failure_or_timeout": True,
        "worker_prefetch_multiplier": 1,
        "task_ignore_result": True,  # results live in the database; no chords
        "task_create_missing_queues": False,
        "broker_transport_options": {"visibility_timeout": vt},
        "visibility_timeout": vt,
        "broker_connection_retry_on_startup": True,
        "worker_cancel_long_running_tasks_on_connection_loss": True,
        "worker_send_task_events": True,
        "task_send_sent_event": True,
        "worker_hijack_root_logger": False,
    }
