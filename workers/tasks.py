"""Celery tasks: load ids, call one domain function, report to the coordinator.

Like web views (Celery's guide): no logic lives here. `generate_design` runs the run's
design generator for one slot; `evaluate_design` claims an attempt, runs it in the warm
evaluator process with heartbeats (which also carry cancellation), and reports.

Each task's one argument is a queue message of the worker protocol
(`shared.protocol.messages`); a message of another version (or none: positional ids)
fails the task with a `ProtocolError` before anything is asked of the coordinator.
"""

from __future__ import annotations

import logging
import os
import threading
import uuid

from celery import shared_task
from celery.exceptions import SoftTimeLimitExceeded
from pydantic import ValidationError

from shared.protocol.messages import (
    EvaluateMessage,
    GenerateMessage,
    Progress,
    VideoMessage,
    read_task,
)
from shared.protocol.result import EvaluationResult
from shared.queues import TASK_EVALUATE, TASK_GENERATE, TASK_VIDEO
from workers import runtime

log = logging.getLogger(__name__)


@shared_task(name=TASK_GENERATE, acks_late=True)
def generate_design(*args, **kwargs) -> None:
    from shared.coordination.generation import generate_proposal

    message = read_task(GenerateMessage, args, kwargs)
    design_row, attempt = message.design_row, message.attempt
    client = runtime.client()
    payload = client.generate_task(design_row, attempt)
    if payload is None:
        log.info("generate %s/%s is stale; skipped", design_row, attempt)
        return
    # the run's LLM endpoint is checked again here, against this worker's settings
    proposal = generate_proposal(
        payload, endpoints=runtime.settings().llm_endpoints, renderer=runtime.render_thread()
    )
    client.proposal(design_row, attempt, proposal)


@shared_task(name=TASK_VIDEO, acks_late=True)
def render_video(*args, **kwargs) -> None:
    """A video of a design's trained policy, from the rollout its evaluation recorded."""
    from shared.coordination.evaluation import render_design_video

    design_row = read_task(VideoMessage, args, kwargs).design_row
    client = runtime.client()
    payload = client.video_task(design_row)
    if payload is None:
        return
    out = runtime.render_thread().run(render_design_video, payload)
    if "video_b64" in out:
        client.video(design_row, out["video_b64"], out["format"])
    else:
        log.warning("no video for design %s: %s", design_row, out.get("error"))


@shared_task(name=TASK_EVALUATE, acks_late=True)
def evaluate_design(*args, **kwargs) -> None:
    message = read_task(EvaluateMessage, args, kwargs)
    evaluation, attempt = message.evaluation, message.attempt
    client = runtime.client()
    worker = runtime.worker_name()
    claim_id = uuid.uuid4().hex
    payload = client.claim(evaluation, attempt, worker, claim_id)
    if payload is None:
        log.info("evaluation %s/%s is stale or already claimed; skipped", evaluation, attempt)
        return
    runtime.set_busy(+1)
    stop = threading.Event()
    latest: dict = {}
    cancelled = threading.Event()

    def beat() -> None:
        interval = runtime.settings().heartbeat_s
        while not stop.wait(interval):
            try:
                progress = Progress.model_validate(dict(latest)) if latest else None
            except ValidationError:  # a report the protocol lacks: renew the lease anyway
                progress = None
            try:
                reply = client.heartbeat(evaluation, attempt, worker, progress)
            except Exception as exc:  # the coordinator may be restarting
                log.warning("heartbeat failed: %s", exc)
                continue
            if reply.cancel:
                cancelled.set()
                runtime.evaluator().cancel()
                return

    thread = threading.Thread(target=beat, name=f"heartbeat-{evaluation}", daemon=True)
    thread.start()
    try:
        result = runtime.evaluator().run(payload, on_progress=latest.update)
    except SoftTimeLimitExceeded:
        runtime.evaluator().cancel()
        result = EvaluationResult.failed("time_limit", "the evaluation exceeded its time limit")
    finally:
        stop.set()
        thread.join(timeout=5)
        runtime.set_busy(-1)
    if cancelled.is_set():
        log.info("evaluation %s/%s cancelled by the coordinator", evaluation, attempt)
        return
    provenance = {"worker": result.worker or worker, "pid": result.pid or os.getpid()}
    client.complete(evaluation, attempt, worker, result.model_copy(update=provenance))
