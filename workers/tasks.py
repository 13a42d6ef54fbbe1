"""Celery tasks: load ids, call one domain function, report to the coordinator.

Like web views (Celery's guide): no logic lives here. `generate_design` runs the run's
design generator for one slot; `evaluate_design` claims an attempt (and, on a worker
started with `--batch N`, up to N - 1 queued ones that train in one batch with it; with
`--batch-fit` as many as the device's memory holds), runs it in the warm evaluator
process with heartbeats per attempt (which also carry cancellation, of that attempt
alone: `robomorph.workers.attempts`), and reports each. With `--compile-ahead` the evaluator
compiles the programs of a next queued batch meanwhile (seen, not claimed).

Each task's one argument is a queue message of the worker protocol
(`robomorph.shared.protocol.messages`); a message of another version (or none: positional ids)
fails the task with a `ProtocolError` before anything is asked of the coordinator.
"""

from __future__ import annotations

import logging
import os
import uuid

from celery import shared_task
from celery.exceptions import SoftTimeLimitExceeded

from robomorph.shared.protocol.messages import (
    EvaluateMessage,
    EvaluatePayload,
    GenerateMessage,
    VideoMessage,
    read_task,
)
from robomorph.shared.protocol.result import EvaluationResult
from robomorph.shared.queues import TASK_EVALUATE, TASK_GENERATE, TASK_VIDEO
from robomorph.workers import runtime
from robomorph.workers.attempts import HeldAttempts

log = logging.getLogger(__name__)


@shared_task(name=TASK_GENERATE, acks_late=True)
def generate_design(*args, **kwargs) -> None:
    from robomorph.shared.coordination.generation import generate_proposal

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
    from robomorph.shared.coordination.evaluation import render_design_video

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
    payloads = [payload]
    most = runtime.batch_size()
    batches = most > 1 and _batches(payload)
    evaluator = runtime.evaluator()
    if batches:  # one twin first: a design with none queued trains alone, nothing to fit
        payloads += client.claim_batch(evaluation, attempt, worker, claim_id, 1)
    size = most
    if len(payloads) > 1 and runtime.batch_fit():  # may compile: the leases are kept meanwhile
        with HeldAttempts(client, worker, payloads, interval_s=runtime.settings().heartbeat_s,
                          on_all_dropped=evaluator.cancel) as fitting:  # fmt: skip
            size = evaluator.fit_batch(payload, most=most, share=runtime.slots())
        for i, p in enumerate(payloads):
            if fitting.dropped(i):
                log.info("evaluation %s/%s cancelled by the coordinator", p.evaluation, p.attempt)
        if fitting.dropped(0):  # a claim of the cancelled attempt claims no more
            size = 1
        payloads = [p for i, p in enumerate(payloads) if not fitting.dropped(i)]
        if not payloads:
            return
        log.info("evaluation %s: batches of %d of its topology fit in memory", evaluation, size)
    if len(payloads) > 1 and size > len(payloads):  # topped up: what it holds, and more
        have = {p.evaluation for p in payloads}
        payloads += [p for p in client.claim_batch(evaluation, attempt, worker, claim_id, size - 1)
                     if p.evaluation not in have]  # fmt: skip
    ahead = _next_batches(client, payload, worker, claim_id, most) if batches else []
    fit_share = runtime.slots() if runtime.batch_fit() else None
    runtime.set_busy(+len(payloads))
    held = HeldAttempts(client, worker, payloads, interval_s=runtime.settings().heartbeat_s,
                        on_all_dropped=evaluator.cancel)  # fmt: skip
    try:
        with held:
            if len(payloads) == 1 or size < 2:  # alone, or a twin held that does not fit
                results = [evaluator.run(p, on_progress=held.progress(i), fit_share=fit_share,
                                         ahead=ahead if i == 0 else ())
                           for i, p in enumerate(payloads)]  # fmt: skip
            else:
                log.info("evaluations %s trained as one batch",
                         [p.evaluation for p in payloads])  # fmt: skip
                results = evaluator.run_batch(payloads, on_progress=held.on_progress,
                                              ahead=ahead, fit_share=fit_share)  # fmt: skip
    except SoftTimeLimitExceeded:
        evaluator.cancel()
        out = EvaluationResult.failed("time_limit", "the evaluation exceeded its time limit")
        results = [out] * len(payloads)
    finally:
        runtime.set_busy(-len(payloads))
    for i, (p, result) in enumerate(zip(payloads, results, strict=True)):
        if held.dropped(i):
            log.info("evaluation %s/%s cancelled by the coordinator", p.evaluation, p.attempt)
            continue
        provenance = {"worker": result.worker or worker, "pid": result.pid or os.getpid()}
        client.complete(p.evaluation, p.attempt, worker, result.model_copy(update=provenance))


def _next_batches(
    client, payload: EvaluatePayload, worker: str, claim_id: str, most: int
) -> list[list[EvaluatePayload]]:
    """What this slot compiles ahead while its evaluation runs (`--compile-ahead`): of
    the next queued batches the coordinator shows (read-only, one topology a slot), the
    one of this slot's index, where it holds two designs or more (one alone trains
    outside the batched programs). None where the peek fails: it is never worth a
    training."""
    if not runtime.compile_ahead():
        return []
    try:
        groups = client.peek_batches(payload.evaluation, payload.attempt, worker, claim_id,
                                     most=most, groups=min(runtime.slots(), 16))  # fmt: skip
    except Exception as exc:  # the coordinator may be restarting: train without it
        log.warning("no compile ahead for evaluation %s: %s", payload.evaluation, exc)
        return []
    groups = [g for g in groups if len(g) > 1]
    return [groups[runtime.slot_index() % len(groups)]] if groups else []


def _batches(payload: EvaluatePayload) -> bool:
    """Whether the payload's run trains in batches (`batch_key`); a config this worker
    cannot read trains alone, and its evaluation reports why."""
    from robomorph.shared.coordination.evaluation import batch_key
    from robomorph.shared.runconfig import RunConfig

    try:
        return batch_key(RunConfig.model_validate(payload.config)) is not None
    except Exception:
        return False
