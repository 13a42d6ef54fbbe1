"""The attempts one evaluate task holds: the one it was sent and, with `--batch N`, up to
N - 1 more it claimed to train in the same batch (issue 41). Each keeps its own lease:
one thread heartbeats every attempt still held, each with its own progress; the
coordinator's `cancel` drops that attempt alone (it is neither reported nor waited
for), and once every attempt is dropped the evaluator is stopped."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from pydantic import ValidationError

from robomorph.shared.protocol.messages import EvaluatePayload, Progress
from robomorph.workers.client import CoordinatorClient

log = logging.getLogger(__name__)


class HeldAttempts:
    """Heartbeats for `payloads`' attempts while a `with` block runs them.

    `progress(i)` is attempt i's progress sink; `dropped(i)` says whether the
    coordinator cancelled it; `on_all_dropped` runs (from the heartbeat thread) once
    every attempt is dropped: it stops the evaluation."""

    def __init__(
        self,
        client: CoordinatorClient,
        worker: str,
        payloads: list[EvaluatePayload],
        *,
        interval_s: float,
        on_all_dropped: Callable[[], None],
    ) -> None:
        self._client, self._worker, self._interval = client, worker, interval_s
        self.payloads = payloads
        self._latest: list[dict] = [{} for _ in payloads]
        self._dropped = [False] * len(payloads)
        self._on_all_dropped = on_all_dropped
        self._stop = threading.Event()
        name = "heartbeat-" + ",".join(str(p.evaluation) for p in payloads)
        self._thread = threading.Thread(target=self._beat, name=name[:60], daemon=True)

    def __enter__(self) -> HeldAttempts:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def progress(self, i: int) -> Callable[[dict], None]:
        return self._latest[i].update

    def on_progress(self, i: int, event: dict) -> None:
        self._latest[i].update(event)

    def dropped(self, i: int) -> bool:
        return self._dropped[i]

    def _beat(self) -> None:
        while not self._stop.wait(self._interval):
            for i, p in enumerate(self.payloads):
                if self._dropped[i] or self._stop.is_set():
                    continue
                try:
                    latest = dict(self._latest[i])
                    progress = Progress.model_validate(latest) if latest else None
                except ValidationError:  # a report the protocol lacks: renew the lease anyway
                    progress = None
                try:
                    reply = self._client.heartbeat(p.evaluation, p.attempt, self._worker, progress)
                except Exception as exc:  # the coordinator may be restarting
                    log.warning("heartbeat of evaluation %s failed: %s", p.evaluation, exc)
                    continue
                if reply.cancel:
                    log.info("evaluation %s/%s cancelled by the coordinator", p.evaluation,
                             p.attempt)  # fmt: skip
                    self._dropped[i] = True
            if all(self._dropped):
                self._on_all_dropped()
                return
