"""A generation's LLM proposals in flight: how long until all of them are queued for evaluation.

A loopback chat-completions server (`tests.llm.fake_openai.FakeOpenAI`, real HTTP) answers
every request after `--delay` seconds (default 9.5, the paper's mean call) with a design of
its own (`sample_design(i)` for the i-th request). One generation of `--population` LLM
proposals (default 32) runs, with the synthetic evaluator (the LLM stage is what is
measured), and the figure is the time from the generation's start (its row's `started_at`)
until every proposal is recorded: a valid one as an evaluation row queued (its
`created_at`), another as its design row's last change. Each `--in-flight` value N runs in
each `--modes`:

- `embedded`: `robomorph run`'s runner on a fresh SQLite file, the run's
  `proposals_in_flight` N.
- `service`: the real service (`benchmarks.stack`: coordinator under uvicorn, Redis, one
  generate worker with its default pool, threads at 32 at once), the run's
  `proposals_in_flight` N; no GPU worker (the evaluations stay queued; the run is
  cancelled after).

`--old` adds main's behaviour before the window: embedded with 4 proposals at once (its
thread pool), the service's generate worker as it started then (`--pool prefork
--concurrency 4`).

    python benchmarks/proposals.py --old --redis-url redis://127.0.0.1:6379/8 \
        --postgres postgresql+psycopg://postgres@127.0.0.1:5432/postgres --out FILE.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
import uuid
from datetime import UTC, date, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.host import host_info  # noqa: E402
from benchmarks.stack import Stack  # noqa: E402
from robomorph.shared.design import canonical_text, sample_design  # noqa: E402
from tests.llm.fake_openai import FakeOpenAI, Reply  # noqa: E402

ENDPOINT = "loopback"


def run_config(population: int, in_flight: int) -> dict:
    """One generation of LLM proposals from the loopback endpoint, evaluated synthetically."""
    return {
        "name": f"proposals in flight {in_flight}", "controller": "mppi", "preset": "smoke",
        "evaluator": "synthetic", "pictures": False, "videos": False,
        "evolution": {"generator": "llm", "llm_endpoint": ENDPOINT, "generations": 1,
                      "population": population, "k": 3, "seed": 0,
                      "proposals_in_flight": in_flight},
    }  # fmt: skip


def timeline(database_url: str, run_id: str) -> dict:
    """Seconds from generation 1's start until each proposal was recorded, from the rows."""
    from sqlalchemy import select

    from robomorph.shared.db.engine import make_engine, make_session_factory
    from robomorph.shared.db.models import DesignRow, Evaluation, Generation

    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as s:
            start = s.scalar(
                select(Generation.started_at).where(
                    Generation.run_id == run_id, Generation.number == 1
                )
            )
            rows = s.execute(
                select(DesignRow.status, DesignRow.updated_at, Evaluation.created_at)
                .outerjoin(Evaluation, Evaluation.design_row == DesignRow.id)
                .where(DesignRow.run_id == run_id, DesignRow.generation == 1)
            ).all()
    finally:
        engine.dispose()

    def since(t: datetime) -> float:
        aware = lambda x: x if x.tzinfo else x.replace(tzinfo=UTC)  # noqa: E731 (SQLite)
        return round((aware(t) - aware(start)).total_seconds(), 3)

    recorded = sorted(since(queued or updated) for _, updated, queued in rows)
    statuses: dict[str, int] = {}
    for status, _, _ in rows:
        statuses[status] = statuses.get(status, 0) + 1
    return {
        "all_recorded_s": recorded[-1] if recorded else None,
        "queued_for_evaluation": sum(1 for *_, queued in rows if queued is not None),
        "statuses": statuses,
        "recorded_s": recorded,
    }


def pending(database_url: str, run_id: str) -> int:
    from sqlalchemy import func, select

    from robomorph.shared.db.engine import make_engine
    from robomorph.shared.db.models import DesignRow

    engine = make_engine(database_url)
    try:
        with engine.connect() as conn:
            return conn.scalar(
                select(func.count())
                .select_from(DesignRow)
                .where(DesignRow.run_id == run_id, DesignRow.status == "pending")
            )
    finally:
        engine.dispose()


def measure_embedded(server: FakeOpenAI, *, population: int, in_flight: int, work: Path) -> dict:
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.llm.endpoints import LLMEndpoint
    from robomorph.shared.runconfig import RunConfig

    url = f"sqlite:///{work / f'embedded-{in_flight}.db'}"
    endpoints = {ENDPOINT: LLMEndpoint(base_url=server.base_url, key_env=None)}
    runner = EmbeddedRunner(url, endpoints=endpoints)
    try:
        (run_id,) = runner.create([RunConfig.model_validate(run_config(population, in_flight))])
        runner.run([run_id])
    finally:
        runner.close()
    return timeline(url, run_id)


def measure_service(
    server: FakeOpenAI, *, population: int, in_flight: int, work: Path, database_url: str,
    redis_url: str, pool: str, concurrency: int,
) -> dict:  # fmt: skip
    endpoints = {ENDPOINT: {"base_url": server.base_url, "key_env": None}}
    log_dir = work / f"service-{in_flight}-{pool}-{concurrency}"
    log_dir.mkdir()
    env = {"ROBOMORPH_LLM_ENDPOINTS": json.dumps(endpoints)}
    with Stack(database_url, redis_url, log_dir, env=env) as stack:
        stack.start_generate(concurrency=concurrency, pool=pool)
        stack.wait_workers(1)
        run_id = stack.submit(run_config(population, in_flight))
        deadline = time.monotonic() + 600
        while pending(database_url, run_id) and time.monotonic() < deadline:
            time.sleep(0.5)
        out = timeline(database_url, run_id)
        stack.http.post(f"/v1/runs/{run_id}/cancel")
    return out


def fresh_postgres(admin_url: str) -> tuple[str, callable]:
    """A new database on the server of `admin_url`, and the function that drops it."""
    from sqlalchemy import create_engine, text

    name = f"robomorph_bench_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))

    def drop() -> None:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

    return admin_url.rsplit("/", 1)[0] + f"/{name}", drop


def measure(args, mode: str, in_flight: int, work: Path, *, old: bool = False) -> dict:
    replies = [Reply(canonical_text(sample_design(i)), delay_s=args.delay) for i in range(args.population)]  # fmt: skip
    with FakeOpenAI(default=replies[0]) as server:
        server.script(*replies)
        started = time.monotonic()
        if mode == "embedded":
            figures = measure_embedded(server, population=args.population, in_flight=in_flight, work=work)  # fmt: skip
            worker = None
        else:
            pool, concurrency = ("prefork", 4) if old else ("threads", 32)
            worker = {"pool": pool, "concurrency": concurrency}
            if args.postgres:
                url, drop = fresh_postgres(args.postgres)
            else:
                url, drop = f"sqlite:///{work / f'service-{in_flight}-{pool}.db'}", lambda: None
            try:
                figures = measure_service(
                    server, population=args.population, in_flight=in_flight, work=work,
                    database_url=url, redis_url=args.redis_url, pool=pool, concurrency=concurrency,
                )  # fmt: skip
            finally:
                drop()
        wall = time.monotonic() - started
    return {
        "mode": mode, "behaviour": "old" if old else "new", "proposals_in_flight": in_flight,
        "generate_worker": worker, "database": "postgres" if mode == "service" and args.postgres else "sqlite",
        "requests": len(server.requests), "max_requests_in_flight": server.max_in_flight,
        **figures, "wall_s": round(wall, 2),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--delay", type=float, default=9.5, help="seconds before each reply")
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--in-flight", default="32", help="comma-separated proposals_in_flight")
    ap.add_argument("--modes", default="embedded,service")
    ap.add_argument("--old", action="store_true", help="also main's behaviour before (4 at once)")
    ap.add_argument("--redis-url", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--postgres", default=None, help="admin URL: the service on a fresh database there (default: SQLite)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    modes = args.modes.split(",")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for mode in modes:
            for n in (int(v) for v in args.in_flight.split(",")):
                rows.append(measure(args, mode, n, Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
            if args.old:
                rows.append(
                    measure(args, mode, 4 if mode == "embedded" else 32, Path(tmp), old=True)
                )
                print(json.dumps(rows[-1]), flush=True)
    report = {
        "date": date.today().isoformat(),
        "command": shlex.join(["python", "benchmarks/proposals.py", *sys.argv[1:]]),
        "what": "time from a generation's start until all its LLM proposals are recorded "
        "(valid ones queued for evaluation), loopback chat server answering after "
        f"{args.delay} s",
        "host": host_info(), "delay_s": args.delay, "population": args.population, "rows": rows,
    }  # fmt: skip
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
