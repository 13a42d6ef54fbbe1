"""Whole-system fixtures: the coordinator (uvicorn), Celery workers as separate processes,
real Redis (a private database index, flushed) and real Postgres (a fresh database)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest
import redis

from tests.conftest import redis_url
from tests.db.conftest import postgres_db_url  # noqa: F401  (fixture; used by the tests here)

ROOT = Path(__file__).resolve().parents[2]
REDIS_URL = redis_url(0)  # this xdist worker's own database (tests/conftest.py)
API_TOKEN = "e2e-api-token-0123456789"
WORKER_TOKEN = "e2e-worker-token-0123456789"
READ_TOKEN = "e2e-read-token-0123456789"  # set by the tests that close reads


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """Start and stop the pieces; every process in its own session so it can be killed
    with its children."""

    def __init__(self, db_url: str, tmp: Path) -> None:
        self.db_url = db_url
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.tmp = tmp
        self.env = {
            **os.environ,
            "DATABASE_URL": db_url,
            "REDIS_URL": REDIS_URL,
            "ROBOMORPH_API_TOKEN": API_TOKEN,
            "ROBOMORPH_WORKER_TOKEN": WORKER_TOKEN,
            "ROBOMORPH_COORDINATOR_URL": self.url,
            "ROBOMORPH_HEARTBEAT_S": "1",
            "ROBOMORPH_LEASE_S": "8",
            "ROBOMORPH_SWEEP_S": "0.5",
            "ROBOMORPH_RESEND_S": "4",
            "ROBOMORPH_WORKER_OFFLINE_S": "6",
            "ROBOMORPH_DISPATCH_TIMEOUT_S": "20",
            "ROBOMORPH_EVAL_SOFT_LIMIT_S": "240",
            "ROBOMORPH_EVAL_LIMIT_S": "300",
            "ROBOMORPH_GENERATE_LIMIT_S": "120",
            "PYTHONUNBUFFERED": "1",
            "JAX_PLATFORMS": "cpu",
        }
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "ab")
        proc = subprocess.Popen(
            [sys.executable, "-m", "robomorph.shared.cli", *args], cwd=ROOT, env=self.env,
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        self.procs[name] = proc
        return proc

    def coordinator(self) -> None:
        self.start("coordinator", "serve", "--host", "127.0.0.1", "--port", str(self.port))
        self.wait(
            lambda: httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200,
            60,
            "coordinator up",
        )

    def gpu_worker(self, name: str, slots: int | None = 1, *options: str) -> None:
        """`slots` None: the worker's own default; `options` more `worker gpu` options."""
        given = () if slots is None else ("--slots", str(slots))
        self.start(name, "worker", "gpu", "--device", "0", *given, *options, "--name", name)

    def generate_worker(self) -> None:
        self.start("generate", "worker", "generate", "--concurrency", "2", "--name", "gen")

    def signal(self, name: str, sig: int) -> None:
        """To the main process only, as `docker stop` (through init) does."""
        os.kill(self.procs[name].pid, sig)

    def stop(self, name: str, timeout: float = 30) -> None:
        proc = self.procs.pop(name, None)
        if proc is None or proc.poll() is not None:
            return
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()

    def kill(self, name: str) -> None:
        proc = self.procs.pop(name)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()

    def close(self) -> None:
        for name in list(self.procs):
            self.stop(name, timeout=10)

    def logs(self, tail: int | None = None, quiet: bool = False) -> str:
        """Every process's log; `quiet` drops the lines that only say a process is alive
        (heartbeats, the tests' own polling), which are most of a long run's log."""
        out = []
        for p in sorted(self.tmp.glob("*.log")):
            lines = p.read_text(errors="replace").splitlines()
            kept = [ln for ln in lines if not (quiet and any(n in ln for n in NOISE))]
            text = "\n".join(kept)
            dropped = (
                f" ({len(lines) - len(kept)} heartbeat and polling lines left out)" if quiet else ""
            )
            out.append(f"==== {p.name}{dropped}\n{text[-tail:] if tail else text}")
        return "\n".join(out)

    def state(self) -> str:
        """The database's view of every run, for a failed test's report: where a run that
        did not finish stands (which designs, evaluations, attempts, workers, leases), and
        what waits in the broker."""
        from sqlalchemy import select

        from robomorph.shared.db.engine import make_engine, make_session_factory
        from robomorph.shared.db.models import DesignRow, Evaluation, Generation, Run, Worker

        engine = make_engine(self.db_url)
        out = []
        try:
            with make_session_factory(engine)() as s:
                for w in s.scalars(select(Worker)).all():
                    out.append(
                        f"worker {w.name} {w.kind} {w.status} slots={w.slots} last_heartbeat={w.last_heartbeat}"
                    )
                for run in s.scalars(select(Run)).all():
                    out.append(f"run {run.id} {run.status} generation={run.current_generation}")
                    for g in s.scalars(
                        select(Generation)
                        .where(Generation.run_id == run.id)
                        .order_by(Generation.number)
                    ).all():
                        out.append(f"  generation {g.number} {g.status} started_at={g.started_at}")
                    for d in s.scalars(
                        select(DesignRow).where(DesignRow.run_id == run.id).order_by(DesignRow.id)
                    ).all():
                        out.append(
                            f"  design {d.id} gen={d.generation} {d.status} attempt={d.attempt} updated_at={d.updated_at}"
                        )
                    for e in s.scalars(
                        select(Evaluation)
                        .where(Evaluation.run_id == run.id)
                        .order_by(Evaluation.id)
                    ).all():
                        out.append(f"  evaluation {e.id} row={e.design_row} {e.status} attempt={e.attempt}/{e.max_attempts} "
                                   f"worker={e.worker} dispatched_at={e.dispatched_at} lease_expires_at={e.lease_expires_at} "
                                   f"history={e.history}")  # fmt: skip
        except Exception as e:  # the report must not hide the test's own failure
            out.append(f"(database state not read: {type(e).__name__}: {e})")
        finally:
            engine.dispose()
        try:  # the broker's side: messages waiting in each queue, and delivered but unacknowledged
            r = redis.Redis.from_url(REDIS_URL)
            lists = {k.decode(): r.llen(k) for k in r.scan_iter() if r.type(k) == b"list"}
            out.append(
                f"redis queues {lists}, unacked {r.hlen('unacked') if r.exists('unacked') else 0}"
            )
        except Exception as e:
            out.append(f"(broker state not read: {type(e).__name__}: {e})")
        return "\n".join(out)

    # API helpers
    def api(self, method: str, path: str, **kw) -> httpx.Response:
        """A request with the API token (which also reads), unless `headers` are given."""
        headers = kw.pop("headers", None)
        if headers is None:
            headers = {"Authorization": f"Bearer {API_TOKEN}"}
        return httpx.request(method, f"{self.url}{path}", headers=headers, timeout=30, **kw)

    @staticmethod
    def wait(pred, timeout: float, what: str, interval: float = 0.3):
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            try:
                last = pred()
                if last:
                    return last
            except (httpx.HTTPError, KeyError):
                pass
            time.sleep(interval)
        raise AssertionError(f"timed out after {timeout}s waiting for {what} (last: {last!r})")

    def wait_run(self, run_id: str, timeout: float = 240, statuses=("completed",)) -> dict:
        def done():
            r = self.api("GET", f"/v1/runs/{run_id}").json()
            return r if r["status"] in statuses else None

        return self.wait(done, timeout, f"run {run_id} to reach {statuses}")


# log lines that only say a process is alive: left out of a failed test's report
NOISE = ("/heartbeat ", "GET /v1/workers ", "GET /v1/runs/", "GET /healthz ")


def _failed(request) -> bool:
    rep = getattr(request.node, "rep_call", None)
    return rep is not None and rep.failed


@pytest.fixture
def service(request, postgres_db_url, tmp_path):  # noqa: F811
    r = redis.Redis.from_url(REDIS_URL)
    r.flushdb()
    svc = Service(postgres_db_url, tmp_path)
    try:
        yield svc
    finally:
        if _failed(request):  # before the database goes: what every piece saw and what it stored
            print(f"==== database\n{svc.state()}")
        svc.close()
        if _failed(request):
            print(svc.logs(quiet=True))
        r.flushdb()


@pytest.fixture(autouse=True)
def _print_logs_on_failure(request, tmp_path):
    yield
    if (
        _failed(request) and "service" not in request.fixturenames
    ):  # the service fixture reports its own
        for p in sorted(tmp_path.glob("*.log")):
            print(f"==== {p.name}\n{p.read_text(errors='replace')[-3000:]}")


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


def unique() -> str:
    return uuid.uuid4().hex[:8]
