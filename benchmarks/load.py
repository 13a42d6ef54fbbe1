"""Load test of the coordinator on loopback (issue: faults and bad input, "Load").

Starts the real pieces as processes — coordinator (uvicorn), one generate worker, GPU
workers on the CPU — runs a `population × generations` evolution with the synthetic
evaluator (no physics: the machinery is what is measured) while `pollers` threads poll
the run like dashboards do, and reports:

- p50/p99 latency of `GET /v1/runs/{id}` under that load,
- for each generation boundary, the time from the last result of generation g (its last
  evaluation, or a later proposal that needed none) to the first generate task of
  generation g+1 being picked up by a worker (target < 1 s),
- designs per second through the whole loop.

Bounded: every loop stops at `--time-limit`; requests only go to 127.0.0.1.

    python benchmarks/load.py --population 32 --generations 50 --pollers 16 --out benchmarks/results/<date>-load-postgres-cpu.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.stack import Stack  # noqa: E402


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    values = sorted(values)
    k = min(len(values) - 1, max(0, int(round(q * (len(values) - 1)))))
    return values[k]


def run_load(
    *, database_url: str, redis_url: str, population: int, generations: int, pollers: int,
    gpu_workers: int, slots: int, time_limit: float, log_dir: Path,
) -> dict:  # fmt: skip
    with Stack(database_url, redis_url, log_dir) as stack:
        stack.start_generate(concurrency=4)
        for i in range(gpu_workers):
            stack.start_gpu(f"load{i}", device=0, slots=slots)
        stack.wait_workers(gpu_workers + 1)
        url = stack.url
        body = {
            "terrain": "flat", "controller": "mppi", "preset": "smoke", "evaluator": "synthetic",
            "evolution": {"generator": "mutation", "population": population, "generations": generations, "k": 3, "seed": 0},
        }  # fmt: skip
        started = time.monotonic()
        run_id = stack.submit(body)
        latencies: list[float] = []
        stop = threading.Event()
        errors = [0]

        def poll() -> None:
            with httpx.Client(base_url=url, timeout=30) as c:
                n = 0
                while not stop.is_set():
                    t0 = time.perf_counter()
                    try:
                        r = c.get(f"/v1/runs/{run_id}")
                        r.raise_for_status()
                        latencies.append(time.perf_counter() - t0)
                        if n % 5 == 0:  # a dashboard also lists the generation's designs
                            c.get(
                                f"/v1/runs/{run_id}/designs",
                                params={"generation": r.json()["current_generation"]},
                            )
                    except httpx.HTTPError:
                        errors[0] += 1
                    n += 1
                    stop.wait(0.05)

        threads = [threading.Thread(target=poll, daemon=True) for _ in range(pollers)]
        for t in threads:
            t.start()
        status = stack.wait_run(run_id, time_limit)
        elapsed = time.monotonic() - started
        stop.set()
        for t in threads:
            t.join(timeout=10)
        barrier = _barrier_latencies(database_url, run_id)
        designs = population * generations
        return {
            "status": status,
            "population": population, "generations": generations, "pollers": pollers,
            "gpu_workers": gpu_workers, "slots": slots, "database": database_url.split(":")[0],
            "elapsed_s": round(elapsed, 2), "designs_per_s": round(designs / elapsed, 2),
            "status_requests": len(latencies), "poll_errors": errors[0],
            "status_p50_ms": round(1000 * _percentile(latencies, 0.5), 2) if latencies else None,
            "status_p99_ms": round(1000 * _percentile(latencies, 0.99), 2) if latencies else None,
            "barrier_to_next_task_s": {
                "median": round(statistics.median(barrier), 3) if barrier else None,
                "max": round(max(barrier), 3) if barrier else None, "n": len(barrier),
            },
        }  # fmt: skip


def _barrier_latencies(database_url: str, run_id: str) -> list[float]:
    """Per boundary: the first generate task of g+1 taken − the last result of g.

    A generation's last result is its last evaluation finishing or, when later, its last
    proposal that needed no evaluation (invalid, or a reused design): the barrier waits for
    every row, so those count too (an evaluation-only clock would charge the generate
    worker's time on that late proposal to the barrier)."""
    from sqlalchemy import func, select

    from robomorph.shared.db.engine import make_engine, make_session_factory
    from robomorph.shared.db.models import DesignRow, DesignStatus, Evaluation

    engine = make_engine(database_url)
    out = []
    with make_session_factory(engine)() as s:
        evaluated = dict(s.execute(select(Evaluation.generation, func.max(Evaluation.finished_at))
                                   .where(Evaluation.run_id == run_id).group_by(Evaluation.generation)).all())  # fmt: skip
        unevaluated = dict(s.execute(
            select(DesignRow.generation, func.max(DesignRow.updated_at))
            .where(DesignRow.run_id == run_id,
                   DesignRow.status.in_((DesignStatus.INVALID, DesignStatus.REUSED)))
            .group_by(DesignRow.generation)).all())  # fmt: skip
        first = dict(s.execute(select(DesignRow.generation, func.min(DesignRow.taken_at))
                               .where(DesignRow.run_id == run_id).group_by(DesignRow.generation)).all())  # fmt: skip
    engine.dispose()
    for g in sorted(set(evaluated) | set(unevaluated)):
        ends = [t for t in (evaluated.get(g), unevaluated.get(g)) if t is not None]
        nxt = first.get(g + 1)
        if ends and nxt is not None:
            out.append((nxt - max(ends)).total_seconds())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database-url", default=None, help="default: a fresh SQLite file")
    ap.add_argument("--redis-url", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--generations", type=int, default=50)
    ap.add_argument("--pollers", type=int, default=16)
    ap.add_argument("--gpu-workers", type=int, default=2)
    ap.add_argument("--slots", type=int, default=4)
    ap.add_argument("--time-limit", type=float, default=900)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        url = args.database_url or f"sqlite:///{Path(tmp) / 'load.db'}"
        result = run_load(
            database_url=url, redis_url=args.redis_url, population=args.population,
            generations=args.generations, pollers=args.pollers, gpu_workers=args.gpu_workers,
            slots=args.slots, time_limit=args.time_limit, log_dir=Path(tmp),
        )  # fmt: skip
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
