"""The worker's side of the coordinator's internal API (httpx, worker token).

A result that cannot be delivered is retried until it is (exponential backoff, capped),
never dropped: the coordinator may be restarting, and every endpoint is idempotent.
"""

from __future__ import annotations

import logging
import random
import time
from typing import Any

import httpx

log = logging.getLogger(__name__)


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
        self, method: str, path: str, *, json: Any = None, params: Any = None, retry: bool = True
    ) -> dict:
        delay, start = 0.5, time.monotonic()
        while True:
            try:
                resp = self._http.request(method, path, json=json, params=params)
                if resp.status_code < 500 and resp.status_code != 429:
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

    # workers
    def register(
        self, *, name: str, kind: str, slots: int, host: str | None, device: str | None
    ) -> dict:
        return self._call("POST", "/v1/internal/workers/register",
                          json={"name": name, "kind": kind, "slots": slots, "host": host, "device": device})  # fmt: skip

    def worker_heartbeat(self, name: str, *, draining: bool = False) -> dict:
        return self._call(
            "POST",
            f"/v1/internal/workers/{name}/heartbeat",
            json={"draining": draining},
            retry=False,
        )

    def deregister(self, name: str) -> dict:
        return self._call("POST", f"/v1/internal/workers/{name}/deregister", json={}, retry=False)

    # generation
    def generate_task(self, row: int, attempt: int) -> dict | None:
        out = self._call("GET", f"/v1/internal/designs/{row}/task", params={"attempt": attempt})
        return None if out.get("stale") else out["task"]

    def proposal(self, row: int, attempt: int, proposal: dict) -> None:
        self._call(
            "POST",
            f"/v1/internal/designs/{row}/proposal",
            json={"attempt": attempt, "proposal": proposal},
        )

    # videos
    def video_task(self, row: int) -> dict | None:
        out = self._call("GET", f"/v1/internal/designs/{row}/video-task")
        return None if out.get("stale") else out["task"]

    def video(self, row: int, video_b64: str, fmt: str) -> None:
        self._call(
            "POST",
            f"/v1/internal/designs/{row}/video",
            json={"video_b64": video_b64, "format": fmt},
        )

    # evaluation
    def claim(self, evaluation: int, attempt: int, worker: str, claim_id: str) -> dict | None:
        out = self._call("POST", f"/v1/internal/evaluations/{evaluation}/claim",
                         json={"attempt": attempt, "worker": worker, "claim_id": claim_id})  # fmt: skip
        return None if out.get("stale") else out["task"]

    def heartbeat(self, evaluation: int, attempt: int, worker: str, progress: dict | None) -> dict:
        return self._call("POST", f"/v1/internal/evaluations/{evaluation}/heartbeat",
                          json={"attempt": attempt, "worker": worker, "progress": progress}, retry=False)  # fmt: skip

    def complete(self, evaluation: int, attempt: int, worker: str, result: dict) -> None:
        self._call("POST", f"/v1/internal/evaluations/{evaluation}/complete",
                   json={"attempt": attempt, "worker": worker, "result": result})  # fmt: skip
