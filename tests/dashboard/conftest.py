"""A real coordinator (uvicorn in a thread, SQLite file) and a real browser (Debian's
Chromium, headless, driven by Playwright), plus helpers that drive runs through the
scheduler the way the workers would, so a test can change a run while a page shows it.

Needs the `playwright` Python package and a Chromium binary (`apt-get install chromium`;
`ROBOMORPH_CHROMIUM` overrides /usr/bin/chromium). No browser is downloaded.
"""

from __future__ import annotations

import base64
import os
import shutil
import socket
import struct
import threading
import time
import zlib
from datetime import UTC, datetime
from pathlib import Path

import pytest

from robomorph.shared.coordination import (
    attempts,
    lifecycle,
    outbox,
    proposals,
    runs,
    worker_registry,
)
from robomorph.shared.coordination.evaluation import evaluate_payload
from robomorph.shared.coordination.generation import generate_proposal
from robomorph.shared.db.engine import make_engine, make_session_factory, migrate
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.runconfig import RunConfig

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
CHROMIUM = os.environ.get("ROBOMORPH_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
TIMERS = outbox.Timers(lease_s=600, dispatch_timeout_s=600, generate_timeout_s=600, worker_offline_s=600)  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def png(width: int = 240, height: int = 180) -> bytes:
    """A small real PNG: a sky-to-ground gradient with a blocky 'robot' on it."""

    def pixel(x: int, y: int) -> tuple[int, int, int]:
        body = 70 <= x < 170 and 80 <= y < 110
        legs = any(lx <= x < lx + 10 for lx in (80, 110, 140)) and 110 <= y < 140
        if body or legs:
            return (47, 111, 223)
        if y >= 140:
            return (150, 160, 150)
        return (230 - y // 4, 236 - y // 6, 245)

    raw = b"".join(
        b"\x00" + b"".join(bytes(pixel(x, y)) for x in range(width)) for y in range(height)
    )

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")  # fmt: skip


def run_config(**evolution) -> RunConfig:
    top = {k: evolution.pop(k) for k in ("name", "experiment") if k in evolution}
    evo = dict(generator="mutation", generations=2, population=3) | evolution
    return RunConfig(evaluator="synthetic", controller="mppi", preset="smoke", pictures=False, evolution=EvolutionConfig(**evo), **top)  # fmt: skip


class Recorder:
    def __init__(self) -> None:
        self.sent: list = []

    def send(self, tasks) -> None:
        self.sent.extend(tasks)


class Bench:
    """Drive runs transaction by transaction, like the workers would through the API."""

    def __init__(self, sessions) -> None:
        self.sessions = sessions

    def tx(self, fn):
        with self.sessions() as s:
            out = fn(s)
            s.commit()
            return out

    @staticmethod
    def now() -> datetime:
        return datetime.now(UTC)

    def worker(self, name: str = "gpu-a", slots: int = 2) -> str:
        return self.tx(lambda s: worker_registry.register_worker(
            s, name=name, kind="gpu", queue=f"gpu.{name}", slots=slots, host="node-1",
            device="NVIDIA H100", now=self.now(),
        ).name)  # fmt: skip

    def start(self, config: RunConfig) -> tuple[str, list]:
        def go(s):
            run = runs.create_run(s, config, now=self.now())
            return run.id, lifecycle.start_run(s, run, now=self.now(), timers=TIMERS)

        return self.tx(go)

    def generate(self, task, tamper=None) -> list:
        payload = self.tx(lambda s: proposals.generate_payload(s, task.design_row, task.attempt, now=self.now()))  # fmt: skip
        if payload is None:
            return []
        proposal = generate_proposal(payload).model_dump(mode="json")
        if tamper is not None:
            proposal = tamper(payload.slot, proposal) or proposal
        return self.tx(lambda s: proposals.record_proposal(s, task.design_row, task.attempt, proposal, now=self.now(), timers=TIMERS))  # fmt: skip

    def claim(self, task) -> dict | None:
        return self.tx(lambda s: attempts.claim_evaluation(
            s, task.evaluation, task.attempt, task.worker, claim_id="c", now=self.now(), timers=TIMERS,
        ))  # fmt: skip

    def heartbeat(self, task, progress: dict) -> dict:
        return self.tx(lambda s: attempts.heartbeat_evaluation(
            s, task.evaluation, task.attempt, task.worker, progress, now=self.now(), timers=TIMERS,
        ))  # fmt: skip

    def complete(self, task, payload: dict, extra: dict | None = None) -> list:
        result = evaluate_payload(payload).model_dump(mode="json") | (extra or {})
        return self.tx(lambda s: attempts.complete_evaluation(s, task.evaluation, task.attempt, result, now=self.now(), timers=TIMERS))  # fmt: skip

    def evaluate(self, task, extra: dict | None = None) -> list:
        payload = self.claim(task)
        return [] if payload is None else self.complete(task, payload, extra)

    def drive(self, tasks) -> None:
        """Run every task to quiescence, like a perfect transport."""
        tasks = list(tasks)
        while tasks:
            t = tasks.pop(0)
            if isinstance(t, outbox.VideoTask):
                continue  # no recorded rollout with the synthetic evaluator
            tasks += self.generate(t) if isinstance(t, outbox.GenerateTask) else self.evaluate(t)


def picture_b64() -> str:
    return base64.b64encode(png()).decode()


class Coordinator:
    def __init__(self, url: str, sessions, recorder: Recorder) -> None:
        self.url = url
        self.sessions = sessions
        self.recorder = recorder
        self.bench = Bench(sessions)


@pytest.fixture
def coordinator_env() -> dict:
    """Settings of the coordinator beyond its database (a test parametrizes it)."""
    return {}


@pytest.fixture
def coordinator(tmp_path, coordinator_env):
    import uvicorn

    from robomorph.services.main import create_app
    from robomorph.shared.settings import Settings

    url = f"sqlite:///{tmp_path / 'dashboard.db'}"
    migrate(url)
    recorder = Recorder()
    settings = Settings(DATABASE_URL=url, **coordinator_env)
    app = create_app(settings, dispatcher=recorder, sweeper=False)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))  # fmt: skip
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the coordinator did not start")
        time.sleep(0.02)
    engine = make_engine(url)
    try:
        yield Coordinator(f"http://127.0.0.1:{port}", make_session_factory(engine), recorder)
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        engine.dispose()


@pytest.fixture(scope="session")
def browser():
    from playwright import sync_api  # a test dependency: scripts/test installs it

    assert Path(CHROMIUM).exists() or shutil.which(CHROMIUM), (
        f"no Chromium at {CHROMIUM} (scripts/test installs Debian's chromium; or set ROBOMORPH_CHROMIUM)"
    )
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


class Watch:
    """Everything a page asked for and complained about."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.requests: list[tuple[float, str]] = []
        self.external: list[str] = []
        self.errors: list[str] = []

    def paths(self, prefix: str, since: float = 0.0) -> list[str]:
        return [
            u
            for t, u in self.requests
            if t >= since and u.removeprefix(self.base).startswith(prefix)
        ]


@pytest.fixture
def open_page(browser, coordinator):
    """open_page(path) -> (page, watch): a fresh context that may reach only the
    coordinator (anything else is aborted and recorded)."""
    contexts = []

    def _open(path: str, width: int = 1280, height: int = 900):
        context = browser.new_context(
            viewport={"width": width, "height": height}, service_workers="block"
        )
        contexts.append(context)
        watch = Watch(coordinator.url)

        def route(r):
            if r.request.url.startswith(coordinator.url + "/") or r.request.url.startswith("data:"):
                r.continue_()
            else:
                watch.external.append(r.request.url)
                r.abort()

        context.route("**/*", route)
        page = context.new_page()
        page.on("request", lambda req: watch.requests.append((time.monotonic(), req.url)))
        page.on("pageerror", lambda exc: watch.errors.append(f"pageerror: {exc}"))
        page.on(
            "console",
            lambda msg: msg.type == "error" and watch.errors.append(f"console: {msg.text}"),
        )
        page.set_default_timeout(10_000)
        page.goto(coordinator.url + path)
        return page, watch

    yield _open
    for c in contexts:
        c.close()


@pytest.fixture
def artifacts():
    """Screenshots land in tests/dashboard/artifacts/ (printed by the tests)."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


_STARTED = time.time()


def pytest_terminal_summary(terminalreporter) -> None:
    """Name the screenshots this session wrote, so they can be looked at."""
    shots = sorted(p for p in ARTIFACTS.glob("*.png") if p.stat().st_mtime >= _STARTED)
    if shots:
        terminalreporter.write_sep("-", "dashboard screenshots")
        for p in shots:
            terminalreporter.write_line(str(p))
