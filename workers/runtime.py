"""Per-process state of a worker: settings, the coordinator client, its name, the
warm evaluator process (created lazily in the pool child, never in the parent) and the
thread that renders pictures and videos."""

from __future__ import annotations

import os
import threading

from robomorph.shared.settings import get_settings
from robomorph.workers.client import CoordinatorClient

_busy = 0
_lock = threading.Lock()


def settings():
    return get_settings()


_clients: dict[int, CoordinatorClient] = {}


def client() -> CoordinatorClient:
    """This process's client. Per process id: a client (its lock, its connection pool)
    must never cross a fork into a pool child; one for all of a thread pool's tasks."""
    pid = os.getpid()
    with _lock:
        if pid not in _clients:
            s = settings()
            _clients[pid] = CoordinatorClient(s.coordinator_url, s.worker_token.get_secret_value())
    return _clients[pid]


def worker_name() -> str:
    return os.environ.get("ROBOMORPH_WORKER_NAME", "worker")


BATCH_ENV = "ROBOMORPH_WORKER_BATCH"  # `robomorph worker gpu --batch`, to the pool children


def batch_size() -> int:
    """Designs one evaluate task trains together (`robomorph.shared.runconfig.Batch`; 1: alone)."""
    from pydantic import TypeAdapter

    from robomorph.shared.runconfig import Batch

    return TypeAdapter(Batch).validate_python(os.environ.get(BATCH_ENV, 1))


BATCH_FIT_ENV = "ROBOMORPH_WORKER_BATCH_FIT"  # `--batch-fit`: "1" on
COMPILE_AHEAD_ENV = "ROBOMORPH_WORKER_COMPILE_AHEAD"  # `--compile-ahead`: "1" on
SLOTS_ENV = "ROBOMORPH_WORKER_SLOTS"  # the worker's slots (processes sharing its device)


def batch_fit() -> bool:
    """Whether a batch's size comes from its programs' memory (`robomorph.shared.runconfig.BatchFit`)."""
    return os.environ.get(BATCH_FIT_ENV, "0") == "1"


def compile_ahead() -> bool:
    """Whether the next batches' programs compile while one trains (`CompileAhead`)."""
    return os.environ.get(COMPILE_AHEAD_ENV, "0") == "1"


def slots() -> int:
    return max(1, int(os.environ.get(SLOTS_ENV, "1") or 1))


def slot_index() -> int:
    """This pool child's index among the worker's slots (0 outside a prefork pool)."""
    from billiard.process import current_process

    return int(getattr(current_process(), "index", 0) or 0)


_evaluators: dict[int, object] = {}


def evaluator():
    from robomorph.shared.coordination.evaluator_process import EvaluatorProcess

    pid = os.getpid()
    if pid not in _evaluators:
        _evaluators[pid] = EvaluatorProcess()
    return _evaluators[pid]


_render_threads: dict[int, object] = {}


def render_thread():
    """This process's one rendering thread (GL contexts belong to a thread); per process
    id, as a thread does not cross a fork."""
    from robomorph.shared.coordination.rendering import RenderThread

    pid = os.getpid()
    with _lock:
        if pid not in _render_threads:
            _render_threads[pid] = RenderThread()
    return _render_threads[pid]


def set_busy(delta: int) -> None:
    global _busy
    with _lock:
        _busy += delta


def busy() -> int:
    return _busy
