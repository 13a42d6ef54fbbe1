"""The warm evaluator: a spawned process that runs evaluations one after another.

A GPU worker's slot (its Celery pool child) and `robomorph run --slots S` with S > 1
each own one. JAX never meets fork (CELERY_OPS.md §1.5): the owner starts this program
with `subprocess` (a fresh interpreter, not a fork of one that imported JAX), keeps it
alive between designs so JAX stays initialised and its compilation cache warm, and
talks to it with JSON lines over pipes. Cancelling kills it (its process group, so its
threads and children go too); the next evaluation starts a new one. It dies with its
parent (PR_SET_PDEATHSIG), so a killed worker leaves no orphan on the GPU.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from shared.protocol.messages import EvaluatePayload
from shared.protocol.result import EvaluationResult

PROTOCOL = 1  # of the pipe between the owner and this program (not the worker protocol's)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class EvaluatorProcess:
    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()

    def _ensure(self) -> subprocess.Popen:
        if self._proc is None or self._proc.poll() is not None:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "shared.coordination.evaluator_process"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
                text=True, bufsize=1, start_new_session=True, preexec_fn=_die_with_parent,
            )  # fmt: skip
        return self._proc

    def run(
        self,
        payload: EvaluatePayload | Mapping[str, Any],
        *,
        on_progress: Callable[[dict], None] | None = None,
    ) -> EvaluationResult:
        """Evaluate `payload` in the process; a result it sends that is not an
        `EvaluationResult` is a failed one (`invalid_result`), never passed on."""
        with self._lock:
            proc = self._ensure()
        try:
            data = payload.model_dump(mode="json") if isinstance(payload, BaseModel) else payload
            request = {"v": PROTOCOL, "payload": data}
            proc.stdin.write(json.dumps(request) + "\n")
            proc.stdin.flush()
            for line in proc.stdout:
                msg = json.loads(line)
                if "progress" in msg and on_progress is not None:
                    on_progress(msg["progress"])
                elif "result" in msg:
                    return _result(msg["result"])
        except (BrokenPipeError, ValueError, OSError):
            pass
        code = proc.poll()
        return EvaluationResult.failed(
            "evaluator_died", f"the evaluator process exited (code {code})"
        )

    def cancel(self) -> None:
        with self._lock:
            proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10)

    close = cancel


def _result(data: dict) -> EvaluationResult:
    try:
        return EvaluationResult.model_validate(data)
    except ValidationError as exc:
        return EvaluationResult.failed(
            "invalid_result", f"the evaluator's result is not an EvaluationResult: {exc}"
        )


def main() -> None:
    """The child: read requests, evaluate, answer. stdout carries only protocol lines."""
    out = sys.stdout
    sys.stdout = sys.stderr  # library prints go to stderr, never into the protocol
    from shared.coordination.evaluation import evaluate_payload

    for line in sys.stdin:
        request = json.loads(line)

        def progress(p: dict) -> None:
            out.write(json.dumps({"progress": p}, default=float) + "\n")
            out.flush()

        try:
            result = evaluate_payload(request["payload"], progress_fn=progress)
        except Exception as exc:  # evaluate_payload returns failures; this is a bug guard
            result = EvaluationResult.failed("internal", f"{type(exc).__name__}: {exc}")
        out.write('{"result": ' + result.model_dump_json() + "}\n")
        out.flush()


if __name__ == "__main__":
    main()
