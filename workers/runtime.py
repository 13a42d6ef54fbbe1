"""Per-process state of a worker: settings, the coordinator client, its name, and the
warm evaluator process (created lazily in the pool child, never in the parent)."""

from __future__ import annotations

import os
import threading
from functools import cache

from shared.settings import get_settings
from workers.client import CoordinatorClient

_busy = 0
_lock = threading.Lock()


def settings():
    return get_settings()


@cache
def client() -> CoordinatorClient:
    s = settings()
    return CoordinatorClient(s.coordinator_url, s.worker_token.get_secret_value())


def worker_name() -> str:
    return os.environ.get("ROBOMORPH_WORKER_NAME", "worker")


@cache
def evaluator():
    from workers.evaluator import EvaluatorProcess

    return EvaluatorProcess()


def set_busy(delta: int) -> None:
    global _busy
    with _lock:
        _busy += delta


def busy() -> int:
    return _busy
