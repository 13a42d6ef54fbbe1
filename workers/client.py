"""The worker's side of the coordinator's internal API (httpx, worker token).

A result that cannot be delivered is retried until it is (exponential backoff, capped),
never dropped: the coordinator may be restarting, and every endpoint is idempotent.
Requests and replies are the protocol's models (`robomorph.shared.protocol.messages`): a reply of
another protocol version, or a 422 `protocol_mismatch`, is a `ProtocolError`.
"""

from __future__ import annotations

import logging
import random
import time
from typing import Any, TypeVar

import httpx

from robomorph.shared.errors import ProtocolError
from robomorph.shared.protocol.messages import (
    PROTOCOL,
    Ack,
    BatchClaimed,
    BatchClaimIn,
    BatchPeek,
    BatchPeekIn,
    ClaimIn,
    CompleteIn,
    DesignProposal,
    EvaluatePayload,
    GeneratePayload,
    HeartbeatIn,
    HeartbeatReply,
    Message,
    Progress,
    ProposalIn,
    Registered,
    TaskReply,
    VideoIn,
    VideoPayload,
    VideoStored,
    WorkerBeat,
    WorkerRegister,
    WorkerState,
    read,
)
from robomorph.shared.protocol.result import EvaluationResult

log = logging.getLogger(__name__)

R = TypeVar("R", bound=Message)


class CoordinatorClient:
    def __init__(
        self,
        base_url: str,
        token: str,
        *,
        timeout_s: float = 30.0,
        give_up_after_s: float | None = None,
    ):
        self._base = base_url.rstrip("/")
        self._http = httpx.Client(
            base_url=self._base, timeout=timeout_s, headers={"Authorization": f"Bearer {token}"}
        )
        self._give_up = give_up_after_s
        # no lock: an httpx.Client may be shared between threads, and a thread-pool
        # generate worker's tasks each fetch a payload and deliver a proposal at once

    def close(self) -> None:
        self._http.close()

    def __repr__(self) -> str:  # never the token
        return f"CoordinatorClient({self._base!r})"

    def _call(
        self, method: str, path: str, *, body: Message | None = None, params: Any = None,
        retry: bool = True,
    ) -> Any:  # fmt: skip
        delay, start = 0.5, time.monotonic()
        content = None if body is None else body.model_dump_json()
        headers = None if body is None else {"Content-Type": "application/json"}
        while True:
            try:
                resp = self._http.request(
                    method, path, content=content, headers=headers, params=params
                )
                if resp.status_code < 500 and resp.status_code != 429:
                    _refused(resp, method, path)
                    resp.raise_for_status()
                    return resp.json()
                reason = f"HTTP {resp.status_code}"
            except httpx.HTTPStatusError:
                raise
            except httpx.HTTPError as exc:
                reason = type(exc).__name__
            if not retry or (
                self._give_up is not None and time.monotonic() - start > self._give_up
            ):
                raise ConnectionError(f"coordinator unreachable for {method} {path}: {reason}")
            log.warning(
                "coordinator %s %s failed (%s); retrying in %.1fs", method, path, reason, delay
            )
            time.sleep(delay * (0.5 + random.random()))
            delay = min(delay * 2, 15.0)

    def _send(
        self, reply: type[R], method: str, path: str, *, body: Message | None = None,
        params: Any = None, retry: bool = True,
    ) -> R:  # fmt: skip
        """A request; its reply read as `reply` (a `ProtocolError` if it is not one)."""
        params = None if body is not None else {**(params or {}), "protocol": PROTOCOL}
        out = self._call(method, path, body=body, params=params, retry=retry)
        return read(reply, out, what=f"the coordinator's reply to {method} {path}")

    # workers
    def register(
        self, *, name: str, kind: str, slots: int, host: str | None, device: str | None
    ) -> Registered:
        body = WorkerRegister.build(name=name, kind=kind, slots=slots, host=host, device=device)
        return self._send(Registered, "POST", "/v1/internal/workers/register", body=body)

    def worker_heartbeat(self, name: str, *, draining: bool = False) -> WorkerState:
        return self._send(WorkerState, "POST", f"/v1/internal/workers/{name}/heartbeat",
                          body=WorkerBeat.build(draining=draining), retry=False)  # fmt: skip

    def deregister(self, name: str) -> WorkerState:
        return self._send(WorkerState, "POST", f"/v1/internal/workers/{name}/deregister",
                          body=Message.build(), retry=False)  # fmt: skip

    # generation
    def generate_task(self, row: int, attempt: int) -> GeneratePayload | None:
        out = self._send(TaskReply[GeneratePayload], "GET", f"/v1/internal/designs/{row}/task",
                         params={"attempt": attempt})  # fmt: skip
        return None if out.stale else out.task

    def proposal(self, row: int, attempt: int, proposal: DesignProposal) -> None:
        self._send(Ack, "POST", f"/v1/internal/designs/{row}/proposal",
                   body=ProposalIn.build(attempt=attempt, proposal=proposal))  # fmt: skip

    # videos
    def video_task(self, row: int) -> VideoPayload | None:
        out = self._send(TaskReply[VideoPayload], "GET", f"/v1/internal/designs/{row}/video-task")
        return None if out.stale else out.task

    def video(self, row: int, video_b64: str, fmt: str) -> None:
        self._send(VideoStored, "POST", f"/v1/internal/designs/{row}/video",
                   body=VideoIn.build(video_b64=video_b64, format=fmt))  # fmt: skip

    # evaluation
    def claim(
        self, evaluation: int, attempt: int, worker: str, claim_id: str
    ) -> EvaluatePayload | None:
        body = ClaimIn.build(attempt=attempt, worker=worker, claim_id=claim_id)
        out = self._send(TaskReply[EvaluatePayload], "POST",
                         f"/v1/internal/evaluations/{evaluation}/claim", body=body)  # fmt: skip
        return None if out.stale else out.task

    def claim_batch(
        self, evaluation: int, attempt: int, worker: str, claim_id: str, more: int
    ) -> list[EvaluatePayload]:
        """Up to `more` queued evaluations that train in one batch with the attempt
        `claim_id` holds; none from a coordinator without batch claims (a 404)."""
        body = BatchClaimIn.build(attempt=attempt, worker=worker, claim_id=claim_id, more=more)
        path = f"/v1/internal/evaluations/{evaluation}/claim-batch"
        try:
            return self._send(BatchClaimed, "POST", path, body=body).tasks
        except httpx.HTTPStatusError as exc:
            if exc.response.status_code != 404:
                raise
            log.warning("the coordinator has no batch claims (POST %s: 404): one design", path)
            return []

    def peek_batches(
        self, evaluation: int, attempt: int, worker: str, claim_id: str, *, most: int,
        groups: int,
    ) -> list[list[EvaluatePayload]]:  # fmt: skip
        """Read-only: up to `groups` topologies of queued evaluations that may train in
        the next batches (up to `most` payloads each), for compiling their programs
        ahead; none from a coordinator without it (a 404). Tried once: a compile ahead
        is never worth waiting for."""
        body = BatchPeekIn.build(attempt=attempt, worker=worker, claim_id=claim_id,
                                 most=most, groups=groups)  # fmt: skip
        path = f"/v1/internal/evaluations/{evaluation}/peek-batches"
        try:
            return self._send(BatchPeek, "POST", path, body=body, retry=False).groups
        except httpx.HTTPStatusError as exc:
            if exc.response.status_code != 404:
                raise
            log.warning("the coordinator has no batch peeks (POST %s: 404): no compile ahead", path)
            return []

    def heartbeat(
        self, evaluation: int, attempt: int, worker: str, progress: Progress | None
    ) -> HeartbeatReply:
        body = HeartbeatIn.build(attempt=attempt, worker=worker, progress=progress)
        return self._send(HeartbeatReply, "POST",
                          f"/v1/internal/evaluations/{evaluation}/heartbeat", body=body,
                          retry=False)  # fmt: skip

    def complete(
        self, evaluation: int, attempt: int, worker: str, result: EvaluationResult
    ) -> None:
        body = CompleteIn.build(attempt=attempt, worker=worker, result=result)
        self._send(Ack, "POST", f"/v1/internal/evaluations/{evaluation}/complete", body=body)


def _refused(resp: httpx.Response, method: str, path: str) -> None:
    """A 422 that says the coordinator does not read this message: a `ProtocolError`."""
    if resp.status_code != 422:
        return
    try:
        detail = resp.json().get("detail") or {}
    except ValueError:
        return
    if isinstance(detail, dict) and detail.get("code") in ("protocol_mismatch", "validation_error"):
        raise ProtocolError(f"the coordinator refused {method} {path}: {detail.get('message')}")
