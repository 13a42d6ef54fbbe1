"""The whole service on one host, as processes, for benchmarks: optionally a Redis server,
the coordinator (uvicorn), one generate worker and GPU workers (one per card, pinned with
`--device`), all through the real `robomorph` commands.

    with Stack(database_url, redis_url, log_dir) as stack:
        stack.start_generate(concurrency=4)
        stack.start_gpu("gpu0", device=0, slots=4)
        stack.wait_workers(2)
        run_id = stack.submit({...})
        stack.wait_run(run_id, time_limit=900)

Requests only go to 127.0.0.1. Everything started is stopped on exit (SIGTERM, then
SIGKILL), also after an error.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
API_TOKEN = "bench-api-token-0123456789"
WORKER_TOKEN = "bench-worker-token-0123456789"
TERMINAL = ("completed", "failed", "cancelled")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stack:
    def __init__(
        self, database_url: str, redis_url: str | None, log_dir: Path, *,
        redis_server: str | None = None, env: dict[str, str] | None = None,
    ) -> None:  # fmt: skip
        """`redis_url` None with `redis_server` (a redis-server binary): start one on a
        free port for this stack."""
        self.log_dir = Path(log_dir)
        self.procs: dict[str, subprocess.Popen] = {}  # by name, in start order
        self.database_url = database_url
        self._redis_server = redis_server
        self.redis_url = redis_url
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.extra_env = dict(env or {})
        # the API token reads too, should the environment close reads (ROBOMORPH_READ_ACCESS)
        self.http = httpx.Client(
            base_url=self.url, timeout=30, headers={"Authorization": f"Bearer {API_TOKEN}"}
        )

    # -- lifecycle --------------------------------------------------------------------

    def __enter__(self) -> Stack:
        try:
            if self.redis_url is None:
                self._start_redis()
            import redis

            redis.Redis.from_url(self.redis_url).flushdb()
            self._spawn(
                "coordinator",
                [sys.executable, "-m", "robomorph.shared.cli", "serve", "--port", str(self.port)],
            )
            self._wait(lambda: self.http.get("/healthz").status_code == 200, 90, "coordinator up")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.http.close()
        for p in reversed(self.procs.values()):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in reversed(self.procs.values()):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        self.procs.clear()

    def _start_redis(self) -> None:
        if not self._redis_server:
            raise ValueError("no redis_url and no redis_server binary to start")
        port = free_port()
        self._spawn("redis", [self._redis_server, "--port", str(port), "--bind", "127.0.0.1",
                              "--save", "", "--appendonly", "no"], env=os.environ.copy())  # fmt: skip
        self.redis_url = f"redis://127.0.0.1:{port}/0"
        import redis

        client = redis.Redis.from_url(self.redis_url)
        self._wait(lambda: client.ping(), 30, "redis up")

    @property
    def env(self) -> dict[str, str]:
        return {
            **os.environ, "DATABASE_URL": self.database_url, "REDIS_URL": self.redis_url or "",
            "ROBOMORPH_API_TOKEN": API_TOKEN, "ROBOMORPH_WORKER_TOKEN": WORKER_TOKEN,
            "ROBOMORPH_COORDINATOR_URL": self.url, "ROBOMORPH_HEARTBEAT_S": "2",
            "ROBOMORPH_SWEEP_S": "1", "PYTHONUNBUFFERED": "1", **self.extra_env,
        }  # fmt: skip

    def _spawn(self, name: str, cmd: list[str], env: dict[str, str] | None = None) -> None:
        if name in self.procs:
            raise ValueError(f"this stack already started a process named {name!r}")
        log = open(self.log_dir / f"{name}.log", "ab")
        self.procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env or self.env, stdout=log,
                                            stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip

    @staticmethod
    def _wait(check, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if check():
                    return
            except Exception:  # not up yet
                pass
            time.sleep(0.3)
        raise TimeoutError(f"timed out waiting for {what}")

    # -- workers and runs -------------------------------------------------------------

    def start_generate(self, concurrency: int = 4, pool: str = "threads") -> None:
        self._spawn("generate", [sys.executable, "-m", "robomorph.shared.cli", "worker", "generate",
                                 "--concurrency", str(concurrency), "--pool", pool, "--name", "gen"])  # fmt: skip

    def start_gpu(
        self,
        name: str,
        *,
        device: int = 0,
        slots: int = 1,
        env: dict | None = None,
        options: tuple[str, ...] = (),
    ) -> None:
        """A GPU worker; `options` are more `robomorph worker gpu` flags (`--batch 8`)."""
        self._spawn(name, [sys.executable, "-m", "robomorph.shared.cli", "worker", "gpu", "--device", str(device),
                           "--slots", str(slots), "--name", name, *options], env={**self.env, **(env or {})})  # fmt: skip

    def drain(self, names: list[str], timeout: float) -> list[str]:
        """SIGTERM to each named worker's main process: Celery's warm shutdown, so the
        evaluations it runs finish and are reported while the coordinator is still up, and
        it takes nothing new (it heartbeats `draining`). Waits up to `timeout` seconds in
        all; returns the names that had not exited by then (stopped with the stack)."""
        for name in names:
            self.procs[name].send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        left = []
        for name in names:
            try:
                self.procs[name].wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                left.append(name)
        return left

    def wait_workers(self, count: int, timeout: float = 120) -> None:
        self._wait(
            lambda: len(self.http.get("/v1/workers").json()) >= count, timeout, f"{count} workers"
        )

    def submit(self, body: dict) -> str:
        r = self.http.post("/v1/runs", json=body, headers={"Authorization": f"Bearer {API_TOKEN}"})
        r.raise_for_status()
        return r.json()["id"]

    def wait_run(self, run_id: str, time_limit: float) -> str:
        """The run's status once terminal, or its status when `time_limit` ran out."""
        deadline = time.monotonic() + time_limit
        status = "running"
        while time.monotonic() < deadline:
            status = self.http.get(f"/v1/runs/{run_id}").json()["status"]
            if status in TERMINAL:
                break
            time.sleep(0.5)
        return status
