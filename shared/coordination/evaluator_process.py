"""The warm evaluator: a spawned process that runs evaluations one after another.

A GPU worker's slot (its Celery pool child) and `robomorph run --slots S` with S > 1
each own one. JAX never meets fork (CELERY_OPS.md §1.5): the owner starts this program
with `subprocess` (a fresh interpreter, not a fork of one that imported JAX), keeps it
alive between designs so JAX stays initialised and its compilation cache warm, and
talks to it with JSON lines over pipes. Cancelling kills it (its process group, so its
threads and children go too); the next evaluation starts a new one. It dies with its
parent (PR_SET_PDEATHSIG), so a killed worker leaves no orphan on the GPU.

`run_batch` evaluates several designs of one topology in one request (issue 41: one
batched SAC training, `evaluate_payloads`), each answered with its own result. A batch
whose launch fails as a whole (out of memory) or whose process dies is split in halves
and each half tried again, down to single designs, so a design that cannot train (or
kills its process) fails alone. The compiled batched programs belong to the process:
a `ProgramCache` it keeps for its lifetime, so the next batch of a topology compiles
nothing.

Compile ahead: a request may name groups of payloads (`ahead`: designs that may train
in one batch next). The process then compiles their batched programs into its
`ProgramCache` on another thread while it answers the request (the card trains, the
host's cores compile), so that batch, when it comes, compiles nothing; the persistent
compilation cache keeps them too, for the other slots of the host. The next request
waits for that thread to end (it is most often that request's programs it compiles).
What fails there is logged and forgotten. `fit_batch` asks how many designs of a
topology fit in one batch, from the memory of its compiled programs.

This module is the owner's side; the program the child runs is `evaluator_child`.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ValidationError

from robomorph.shared.protocol.messages import EvaluatePayload
from robomorph.shared.protocol.result import EvaluationResult

log = logging.getLogger(__name__)

PROTOCOL = 3  # of the pipe between the owner and this program (not the worker protocol's)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class EvaluatorProcess:
    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self._cancels = 0  # cancel() calls so far: a batch cut short by one is not retried

    def _ensure(self) -> subprocess.Popen:
        if self._proc is None or self._proc.poll() is not None:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "robomorph.shared.coordination.evaluator_child"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
                text=True, bufsize=1, start_new_session=True, preexec_fn=_die_with_parent,
            )  # fmt: skip
        return self._proc

    def run(
        self,
        payload: EvaluatePayload | Mapping[str, Any],
        *,
        on_progress: Callable[[dict], None] | None = None,
        ahead: Sequence[Sequence[EvaluatePayload | Mapping[str, Any]]] = (),
        fit_share: int | None = None,
    ) -> EvaluationResult:
        """Evaluate `payload` in the process; a result it sends that is not an
        `EvaluationResult` is a failed one (`invalid_result`), never passed on.
        `ahead`: groups of payloads (designs that may train in one batch next) whose
        batched programs the process compiles meanwhile, on another thread, into its
        `ProgramCache` (`compile_payloads_ahead`; `fit_share`: the processes sharing the
        device, for sizing those batches by memory, as `fit_batch`; None: at their
        size); what fails there is logged, never this evaluation's."""
        request = {"payload": _jsonable(payload), **_ahead_request(ahead, fit_share)}
        answer = self._ask(request,
                           lambda msg: on_progress and on_progress(msg["progress"]))  # fmt: skip
        if isinstance(answer, EvaluationResult):
            return answer
        return _result(answer.get("result"))

    def run_batch(
        self,
        payloads: Sequence[EvaluatePayload | Mapping[str, Any]],
        *,
        on_progress: Callable[[int, dict], None] | None = None,
        ahead: Sequence[Sequence[EvaluatePayload | Mapping[str, Any]]] = (),
        fit_share: int | None = None,
    ) -> list[EvaluationResult]:
        """Evaluate `payloads` as one batch (`evaluate_payloads`): per payload, in order,
        its result. `on_progress(i, event)`: payload i's progress. A launch that fails
        as a whole, or a process that dies, splits the batch in halves, tried one after
        the other, down to single designs, which fail alone with that failure; after a
        `cancel` nothing is tried again. `ahead`, `fit_share`: as `run`'s (sent with the
        first request only)."""
        data = [_jsonable(p) for p in payloads]
        extra = _ahead_request(ahead, fit_share)
        return self._batch(list(range(len(data))), data, on_progress, self._cancels, extra)

    def fit_batch(
        self, payload: EvaluatePayload | Mapping[str, Any], *, most: int, share: int = 1
    ) -> int:
        """How many designs of the payload's topology and settings (`most` at most) one
        batch may train within this process's share of its device's free memory (one of
        `share` processes on it), from the memory of their compiled programs (the
        process compiles them at B = 2 unless it holds them already; `fit_payload`). 1
        where that fails (logged by the process) or the process dies."""
        answer = self._ask({"fit": _jsonable(payload), "most": most, "share": share},
                           lambda _msg: None)  # fmt: skip
        if isinstance(answer, EvaluationResult):
            return 1
        try:
            return max(1, min(most, int(answer.get("batch", 1))))
        except (TypeError, ValueError):
            return 1

    def _batch(self, index, data, on_progress, cancels, extra=None) -> list[EvaluationResult]:
        def progress(msg: dict) -> None:
            if on_progress is not None and msg.get("design") in range(len(index)):
                on_progress(index[msg["design"]], msg["progress"])

        answer = self._ask({"payloads": [data[i] for i in index], **(extra or {})}, progress)
        if not isinstance(answer, EvaluationResult) and "results" in answer:
            results = [_result(r) for r in answer["results"]]
            if len(results) == len(index):
                return results
            answer = EvaluationResult.failed(
                "invalid_result", f"the evaluator answered {len(results)} results for a "
                f"batch of {len(index)}",
            )  # fmt: skip
        if not isinstance(answer, EvaluationResult):  # the launch failed as a whole
            failure = answer.get("launch_failed") or {}
            answer = EvaluationResult.failed(
                str(failure.get("code", "internal_error")),
                str(failure.get("message", "the batch's launch failed")),
                phase="train",
            )  # fmt: skip
        if len(index) == 1 or self._cancels != cancels:
            return [answer] * len(index)
        half = len(index) // 2
        return self._batch(index[:half], data, on_progress, cancels) + self._batch(
            index[half:], data, on_progress, cancels
        )

    def _ask(self, request: dict, on_progress: Callable[[dict], None]) -> dict | EvaluationResult:
        """Send one request; its answer (the first line that is no progress), or the
        failed result of a process that died before answering."""
        with self._lock:
            proc = self._ensure()
        try:
            proc.stdin.write(json.dumps({"v": PROTOCOL, **request}) + "\n")
            proc.stdin.flush()
            for line in proc.stdout:
                msg = json.loads(line)
                if "progress" in msg:
                    on_progress(msg)
                else:
                    return msg
        except (BrokenPipeError, ValueError, OSError):
            pass
        # its pipe closed without an answer: make sure it is gone (and reaped), so the
        # next request starts a new one rather than write to a dying one
        with self._lock:
            if self._proc is proc:
                self._proc = None
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            code = None
        return EvaluationResult.failed(
            "evaluator_died", f"the evaluator process exited (code {code})"
        )

    def cancel(self) -> None:
        """Kill the process (and what it runs); the next evaluation starts a new one."""
        with self._lock:
            self._cancels += 1
            proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10)

    close = cancel


def _ahead_request(ahead: Sequence[Sequence[Any]], fit_share: int | None) -> dict:
    if not ahead:
        return {}
    groups = [[_jsonable(p) for p in group] for group in ahead]
    return {"ahead": groups, **({"fit_share": fit_share} if fit_share is not None else {})}


def _jsonable(payload: EvaluatePayload | Mapping[str, Any]) -> Any:
    return payload.model_dump(mode="json") if isinstance(payload, BaseModel) else payload


def _result(data: dict) -> EvaluationResult:
    try:
        return EvaluationResult.model_validate(data)
    except ValidationError as exc:
        return EvaluationResult.failed(
            "invalid_result", f"the evaluator's result is not an EvaluationResult: {exc}"
        )
