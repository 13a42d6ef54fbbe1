"""The warm evaluator's child program (`evaluator_process` starts it and says what the
pipe carries): read JSON-line requests from stdin, evaluate, answer on stdout. A request
is one payload, a batch (`payloads`), or a fit question (`fit`); one may name groups to
compile ahead (`ahead`), which a second thread compiles while the request is answered."""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from robomorph.shared.protocol.result import EvaluationResult

log = logging.getLogger(__name__)


def main() -> None:
    """The child: read requests, evaluate, answer. stdout carries only protocol lines."""
    out = sys.stdout
    sys.stdout = sys.stderr  # library prints go to stderr, never into the protocol
    from robomorph.shared.coordination.evaluation import evaluate_payload

    programs = _one_program_cache()

    def send(msg: dict) -> None:
        out.write(json.dumps(msg, default=float) + "\n")
        out.flush()

    ahead: threading.Thread | None = None
    for line in sys.stdin:
        request = json.loads(line)
        if ahead is not None:  # what it compiles is most often this request's programs
            ahead.join()
            ahead = None
        if "fit" in request:
            send(_fit_answer(request, programs))
            continue
        if request.get("ahead"):
            ahead = threading.Thread(
                target=_compile_ahead, args=(request["ahead"], request.get("fit_share"), programs),
                name="compile-ahead", daemon=True,
            )  # fmt: skip
            ahead.start()
        if "payloads" in request:
            send(_batch_answer(request["payloads"], send, programs))
            continue
        try:
            result = evaluate_payload(
                request["payload"], progress_fn=lambda p: send({"progress": p})
            )
        except Exception as exc:  # evaluate_payload returns failures; this is a bug guard
            result = EvaluationResult.failed("internal", f"{type(exc).__name__}: {exc}")
        out.write('{"result": ' + result.model_dump_json() + "}\n")
        out.flush()


def _one_program_cache() -> Callable[[], Any]:
    """This process's batched programs (a `ProgramCache`, made on first use: JAX loads
    then), kept while it lives. Made under a lock: the compile-ahead thread and the
    request it runs beside may ask first at once, and two caches would each compile
    what the other holds (`functools.cache` does not hold a call's concurrent twins off)."""
    lock, made = threading.Lock(), []

    def programs() -> Any:
        with lock:
            if not made:
                from robomorph.shared.sim.controllers._batched_sac import ProgramCache

                made.append(ProgramCache())
            return made[0]

    return programs


def _compile_ahead(groups: list, share: int | None, programs) -> None:
    """The compile-ahead thread: each group's batched programs compiled into the
    process's `ProgramCache`, counted apart from the evaluations' compile time
    (`runtime.compiling_ahead`). A failure is logged (stderr) and the next group goes
    on: a compile ahead never fails an evaluation."""
    from robomorph.shared.coordination.evaluation import compile_payloads_ahead
    from robomorph.shared.sim import runtime

    for group in groups:
        started = time.monotonic()
        try:
            with runtime.compiling_ahead():
                free = None if share is None else runtime.free_device_bytes(share)
                b = compile_payloads_ahead(group, programs=programs, free_bytes=free)
        except Exception as exc:
            log.warning("compile ahead of %d design(s) failed: %s: %s", len(group),
                        type(exc).__name__, exc)  # fmt: skip
            continue
        if b:
            log.info("compiled ahead: a batch of %d in %.1f s", b, time.monotonic() - started)


def _fit_answer(request: dict, programs) -> dict:
    """A fit request's answer: the batch size (1 where the fit failed, logged)."""
    from robomorph.shared.coordination.evaluation import fit_payload
    from robomorph.shared.sim import runtime

    most = int(request.get("most", 1))
    try:
        free = runtime.free_device_bytes(int(request.get("share", 1)))
        return {"batch": fit_payload(request["fit"], programs=programs, free_bytes=free,
                                     most=most)}  # fmt: skip
    except Exception as exc:
        log.warning("no batch size from memory: %s: %s", type(exc).__name__, exc)
        return {"batch": 1, "error": f"{type(exc).__name__}: {exc}"}


def _batch_answer(payloads: list, send: Callable[[dict], None], programs) -> dict:
    """A batch request's answer: every design's result, or why its launch failed."""
    from robomorph.shared.coordination.evaluation import evaluate_payloads
    from robomorph.shared.errors import RoboMorphError

    def progress(i: int, p: dict) -> None:
        send({"progress": p, "design": i})

    try:
        results = evaluate_payloads(payloads, progress_fn=progress, programs=programs)
    except RoboMorphError as exc:  # BatchLaunchError: the caller splits the batch
        return {"launch_failed": {"code": exc.code, "message": exc.message}}
    except Exception as exc:  # a bug guard, as for one design: split, too
        return {"launch_failed": {"code": "internal", "message": f"{type(exc).__name__}: {exc}"}}
    return {"results": [r.model_dump(mode="json") for r in results]}


if __name__ == "__main__":
    main()
