"""The one Celery app. Queues are explicit: `generate`, and `gpu.<worker>` for each GPU
worker (declared by that worker at start); sending to any other name is an error."""

from __future__ import annotations

import os

from celery import Celery
from kombu import Queue

from robomorph.shared.queues import GENERATE_QUEUE, celery_config, validate_queue
from robomorph.shared.settings import get_settings


def make_app(queues: list[str] | None = None) -> Celery:
    settings = get_settings()
    app = Celery("robomorph")
    app.conf.update(celery_config(settings))
    names = [validate_queue(q) for q in (queues or [GENERATE_QUEUE])]
    app.conf.task_queues = [Queue(n, routing_key=n) for n in names]
    app.conf.task_default_queue = names[0]
    app.conf.task_soft_time_limit = settings.eval_soft_time_limit_s
    app.conf.task_time_limit = settings.eval_time_limit_s
    app.autodiscover_tasks(["robomorph.workers"], related_name="tasks", force=True)
    import robomorph.workers.tasks  # noqa: F401  (registers the tasks on this app)

    return app


# `celery -A robomorph.workers.celery_app worker -Q ...` (and Flower) load this module-level app;
# ROBOMORPH_QUEUES names the queues this process declares.
app = make_app([q for q in os.environ.get("ROBOMORPH_QUEUES", GENERATE_QUEUE).split(",") if q])
