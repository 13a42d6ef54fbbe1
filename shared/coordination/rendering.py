"""The render thread: where a process's GL rendering (design pictures, videos) runs.

A GL context belongs to the thread that made it, so renders asked for from many threads
(the embedded runner's generate pool, a worker's task threads) all go through one thread.
Its owner creates it and closes it: the embedded runner holds one for its lifetime, a
worker process one for its own (`robomorph.workers.runtime.render_thread`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any


class RenderThread:
    """One rendering thread, started on first use; `close` stops it."""

    def __init__(self) -> None:
        self._pool: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def run(self, fn: Callable[..., Any], *args: Any, timeout: float = 600, **kwargs: Any) -> Any:
        """`fn(*args, **kwargs)` on the rendering thread; waits at most `timeout` s."""
        with self._lock:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
            pool = self._pool
        return pool.submit(fn, *args, **kwargs).result(timeout=timeout)

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def __enter__(self) -> RenderThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
