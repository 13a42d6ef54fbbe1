"""One generation through the real service on one host, with 1..N GPU workers.

For each GPU count N in `--gpus` (and each slot count in `--slots`): start the stack
(coordinator on SQLite, one generate worker, N GPU workers pinned to cards 0..N-1 with S
slots each; Redis from `--redis-url` or a `--redis-server` binary started for it), submit
a one-generation run of `--population` designs, wait for it, and report designs per hour,
GPU-seconds per design, how many evaluations and busy seconds each worker had, and the
scaling efficiency against the one-GPU rate (N-card rate / (N × 1-card rate)).

    python benchmarks/generation.py --gpus 1,2 --slots 4 --preset fast --out gen.json
    python benchmarks/generation.py --gpus 1 --slots 1,2,4,8 --preset paper ...

`--generations G` runs G generations instead of one (a short evolution on the GPU host):
each generation's fitness statistics and wall time are kept with the row, and every
design (generation, slot, status, fitness, text, worker, seconds in a slot) under
`design_list`, so the best ones outlive the machine. `--sim-overrides JSON` is passed as the
run's `sim_overrides` (e.g. '{"model_in_state": false}').

A run longer than one device call: `--state DIR` keeps the run's database and a ledger
(`run.json`: the run id, its request, each call's figures) in DIR, and a later call given
the same DIR continues that run instead of submitting one — the coordinator resumes it
from the database, the sweeper re-sends what the old broker held. `--drain-at S` stops the
call at S seconds the way an operator takes a GPU worker away: SIGTERM, the worker's
evaluations finish and are recorded, it takes nothing new; what is left waits in the
database for the next call. Bring DIR back between calls (it is small; the JAX cache is
not in it: `--jax-cache` puts that where a warm machine keeps it). On the device:

    python benchmarks/generation.py --slots 10 --population 10 --generations 3 --preset paper \
        --state $OUT/state --drain-at 120 --jax-cache /tmp/jaxcache ...
    # copy the returned state/ into the tree as .state/, carry it, and in the next call:
    cp -r .state $OUT/state && python benchmarks/generation.py <the same arguments>

Every measurement gets a fresh stack, database and JAX compilation cache, so no count
profits from compiles an earlier one paid for (a `--state` run's later calls keep its
database, and with `--jax-cache` the cache). The designs are the same for every count
(generator and seed fixed). `--evaluator synthetic` runs the machinery without physics
(the test uses it on a CPU).
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.host import (  # noqa: E402
    CardSampler,
    add_deterministic_option,
    apply_deterministic_option,
    host_info,
)
from benchmarks.stack import TERMINAL, Stack  # noqa: E402
from robomorph.shared.sim.result import rollout_lengths  # noqa: E402


def _gpu_names() -> list[str]:
    """The cards of this host by name (none where there is no nvidia-smi)."""
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=30)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return []
    return (
        [line.strip() for line in out.stdout.splitlines() if line.strip()]
        if out.returncode == 0
        else []
    )


def worker_load(
    database_url: str, run_id: str, per_design: dict[int, float] | None = None
) -> dict[str, dict]:
    """Per worker: evaluations finished and busy seconds (dispatch to finish: a worker
    is sent an evaluation only when it has a free slot, so that is time in a slot).
    `per_design`, if given, is filled with each design row's seconds in a slot."""
    out: dict[str, dict] = {}
    rows = _evaluations(
        database_url, run_id, "worker", "status", "dispatched_at", "finished_at", "design_row"
    )
    for worker, status, dispatched, finished, design_row in rows:
        w = out.setdefault(worker or "-", {"evaluations": 0, "ok": 0, "busy_s": 0.0})
        w["evaluations"] += 1
        w["ok"] += status == "done"
        if dispatched is not None and finished is not None:
            seconds = (finished - dispatched).total_seconds()
            w["busy_s"] = round(w["busy_s"] + seconds, 1)
            if per_design is not None:
                per_design[design_row] = round(seconds, 1)
    return out


def design_lengths(database_url: str, run_id: str) -> dict[int, dict]:
    """Per design row: how long its fitness rollouts lasted (`rollout_lengths`), from
    its finished evaluation's stored result."""
    rows = _evaluations(database_url, run_id, "design_row", "result", "status")
    return {
        row: n
        for row, result, status in rows
        if status == "done" and (n := rollout_lengths(result or {}))
    }


def _evaluations(database_url: str, run_id: str, *columns: str) -> list[tuple]:
    """These columns of every evaluation of the run, read in one short session."""
    from sqlalchemy import select

    from robomorph.shared.db.engine import make_engine, make_session_factory
    from robomorph.shared.db.models import Evaluation

    engine = make_engine(database_url)
    with make_session_factory(engine)() as s:
        rows = s.execute(
            select(*(getattr(Evaluation, c) for c in columns)).where(Evaluation.run_id == run_id)
        ).all()
    engine.dispose()
    return [tuple(r) for r in rows]


def _generation(g: dict) -> dict:
    """One generation's figures from `GET /v1/runs/{id}/generations`."""
    from datetime import datetime

    stats = g.get("stats") or {}
    wall = None
    if g.get("finished_at"):
        t0, t1 = (datetime.fromisoformat(g[k]) for k in ("started_at", "finished_at"))
        wall = round((t1 - t0).total_seconds(), 1)
    keep = (
        "max_fitness",
        "mean_fitness",
        "median_fitness",
        "best_fitness",
        "evaluated",
        "invalid",
        "failed",
    )
    return {"number": g["number"], "status": g["status"], "wall_s": wall,
            **{k: stats[k] for k in keep if k in stats}}  # fmt: skip


def _design(d: dict, slot_seconds: dict[int, float], lengths: dict[int, dict]) -> dict:
    """One design from `GET /v1/runs/{id}/designs`: what it was, what it scored (and how
    long its rollouts lasted), where and how long it was evaluated."""
    ev = d.get("evaluation") or {}
    return {"generation": d["generation"], "slot": d["slot"], "status": d["status"], "fitness": d["fitness"],
            "lengths": lengths.get(d["id"]), "reused_from": d["reused_from"], "worker": ev.get("worker"),
            "slot_s": slot_seconds.get(d["id"]), "text": d["text"]}  # fmt: skip


def worker_options(args) -> tuple[str, ...]:
    """The `robomorph worker gpu` flags this benchmark passes on (`--batch`, ...)."""
    return (
        *(("--batch", str(args.batch)) if args.batch != 1 else ()),
        *(("--batch-fit",) if args.batch_fit else ()),
        *(("--compile-ahead",) if args.compile_ahead else ()),
    )


def measure(args, gpus: int, slots: int, work: Path) -> dict:
    home = args.state or work  # --state: the database and the ledger outlive the call
    db = f"sqlite:///{home / 'run.db'}"
    cache = args.jax_cache or work / "jax-cache"  # `robomorph serve` migrates a fresh database
    body = {
        "terrain": args.terrain, "controller": args.controller, "preset": args.preset,
        "evaluator": args.evaluator, "pictures": False, "videos": False,
        "evolution": {"generator": args.generator, "population": args.population,
                      "generations": args.generations, "k": min(3, args.population),
                      "seed": args.seed},
    }  # fmt: skip
    overrides = dict(args.sim_overrides)
    if args.evaluator == "synthetic" and args.synthetic_seconds:
        overrides["synthetic_seconds"] = args.synthetic_seconds
    if overrides:
        body["sim_overrides"] = overrides
    ledger_file = home / "run.json"
    ledger = json.loads(ledger_file.read_text()) if ledger_file.exists() else None
    if ledger is not None and (ledger["body"], ledger["gpus"], ledger["slots"]) != (
        body,
        gpus,
        slots,
    ):
        sys.exit(f"--state: {home} holds a run made with other arguments: {ledger['body']}, "
                 f"{ledger['gpus']} GPU(s) × {ledger['slots']} slot(s)")  # fmt: skip
    with Stack(db, args.redis_url, work, redis_server=args.redis_server,
               env={"ROBOMORPH_JAX_CACHE": str(cache)}) as stack:  # fmt: skip
        stack.start_generate(concurrency=4)
        gpu_names = [f"gpu{i}" for i in range(gpus)]
        for i, name in enumerate(gpu_names):
            stack.start_gpu(name, device=i, slots=slots, options=worker_options(args))
        stack.wait_workers(gpus + 1)
        t0 = time.monotonic()
        if ledger is None:
            ledger = {
                "run_id": stack.submit(body),
                "body": body,
                "gpus": gpus,
                "slots": slots,
                "calls": [],
            }
        run_id = ledger["run_id"]  # a continued run: the coordinator resumed it at start-up
        with CardSampler() as cards:  # the cards' busy share while the run is waited on
            status = stack.wait_run(run_id, args.drain_at or args.time_limit)
            drained = None
            if args.drain_at and status not in TERMINAL:
                left = stack.drain(gpu_names, max(0.0, args.time_limit - (time.monotonic() - t0)))
                drained = {"at_s": round(time.monotonic() - t0, 1), "not_exited": left}
            wall = time.monotonic() - t0
        run = stack.http.get(f"/v1/runs/{run_id}").json()
        status = run["status"]  # after a drain: still running, in the database
        generations = [
            _generation(g) for g in stack.http.get(f"/v1/runs/{run_id}/generations").json()
        ]
        listed = stack.http.get(f"/v1/runs/{run_id}/designs").json()["items"]
    slot_seconds: dict[int, float] = {}
    workers = worker_load(db, run_id, slot_seconds)
    lengths = design_lengths(db, run_id)
    designs = [_design(d, slot_seconds, lengths) for d in listed]
    evaluated = sum(w["evaluations"] for w in workers.values())
    busy = [w["busy_s"] for w in workers.values()]
    finished_before = sum(c["finished"] for c in ledger["calls"])
    # the machine too: one run's calls may land on different cards and hosts
    call = {"wall_s": round(wall, 1), "finished": len(slot_seconds) - finished_before,
            "status": status, "drained": drained, "cards": args.card_names, "host": host_info(),
            "worker_options": list(worker_options(args)), "gpu_utilization": cards.summary()}  # fmt: skip
    ledger["calls"].append(call)
    if args.state:
        ledger_file.write_text(json.dumps(ledger, indent=2))
    row = {
        "gpus": gpus, "slots": slots, "status": status, "wall_s": round(wall, 1),
        "evaluations": evaluated, "designs": len(designs), "generations": generations,
        "designs_per_hour": round(3600 * len(designs) / wall, 1),
        "gpu_s_per_design": round(wall * gpus / max(1, evaluated), 1),
        "best_fitness": run.get("best_fitness"), "workers": workers,
        "load_balance": round(min(busy) / max(busy), 3) if busy and max(busy) > 0 else None,
        "worker_options": call["worker_options"], "gpu_utilization": call["gpu_utilization"],
        "design_list": designs,
    }  # fmt: skip
    if len(ledger["calls"]) > 1 or drained:  # one run over several calls: count per call
        walls = sum(c["wall_s"] for c in ledger["calls"])
        finished = sum(c["finished"] for c in ledger["calls"])
        row.update(designs_per_hour=round(3600 * finished / walls, 1),
                   gpu_s_per_design=round(walls * gpus / max(1, finished), 1),
                   run_id=run_id, calls=ledger["calls"])  # fmt: skip
    print(f"  {gpus} GPU(s) × {slots} slot(s): {status} in {wall:.1f}s (call {len(ledger['calls'])}, "
          f"{call['finished']} evaluations finished), {row['designs_per_hour']} designs/h, "
          f"{row['gpu_s_per_design']} GPU-s/design, balance {row['load_balance']}, "
          f"per worker {[(k, v['evaluations'], v['busy_s']) for k, v in workers.items()]}", flush=True)  # fmt: skip
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--gpus", default="1", help="GPU counts, e.g. 1,2,4,8 (capped at the cards present)"
    )
    ap.add_argument("--slots", default="1", help="slot counts per GPU worker, e.g. 1,2,4,8")
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--generations", type=int, default=1)
    ap.add_argument("--terrain", default="flat")
    ap.add_argument("--controller", default="sac")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--generator", default="mutation")
    ap.add_argument("--evaluator", default="simulation", choices=["simulation", "synthetic"])
    ap.add_argument(
        "--synthetic-seconds", type=float, default=0.0, help="synthetic: seconds per design"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--sim-overrides", type=json.loads, default={}, help="JSON: the run's sim_overrides"
    )
    ap.add_argument("--redis-url", default=None, help="default: start --redis-server")
    ap.add_argument(
        "--redis-server", default="redis-server", help="binary started when no --redis-url"
    )
    ap.add_argument("--time-limit", type=float, default=540)
    ap.add_argument(
        "--state",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep the run's database and ledger in DIR; continue the run DIR holds",
    )
    ap.add_argument(
        "--drain-at",
        type=float,
        default=0.0,
        metavar="S",
        help="at S seconds drain the GPU workers (running evaluations finish) and stop",
    )
    ap.add_argument(
        "--jax-cache",
        type=Path,
        default=None,
        metavar="DIR",
        help="JAX compilation cache (default: a fresh one per measurement)",
    )
    ap.add_argument(
        "--logs", type=Path, default=None, help="a .tar.gz to keep every stack's logs in"
    )
    ap.add_argument(
        "--batch", type=int, default=1, metavar="B",
        help="each GPU worker trains up to B queued designs of one topology at once",
    )  # fmt: skip
    ap.add_argument("--batch-fit", action="store_true", help="GPU workers size B from memory")
    ap.add_argument(
        "--compile-ahead", action="store_true",
        help="GPU workers compile the next queued batch's programs while one trains",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=None)
    add_deterministic_option(ap)
    args = ap.parse_args()
    apply_deterministic_option(args)

    args.card_names = _gpu_names()
    cards = len(args.card_names)
    wanted = [int(g) for g in args.gpus.split(",") if g]
    counts = [g for g in wanted if cards == 0 or g <= cards]  # no cards: CPU workers, any count
    if args.state is not None:
        if len(counts) != 1 or "," in args.slots:
            sys.exit("--state keeps one run: give one GPU count and one slot count")
        args.state.mkdir(parents=True, exist_ok=True)
    given = {k: str(v) for k, v in vars(args).items() if k != "card_names"}
    report = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": shlex.join(["python", "benchmarks/generation.py", *sys.argv[1:]]),
        "cards": cards,
        "card_names": args.card_names,
        "host": host_info(),
        "args": given,
        "rows": [],
    }
    print(f"{cards} card(s); measuring GPU counts {counts}", flush=True)
    logs = tarfile.open(args.logs, "w:gz") if args.logs else None  # one file: $OUT takes few
    try:
        for slots in [int(s) for s in args.slots.split(",") if s]:
            for gpus in counts:
                with tempfile.TemporaryDirectory() as tmp:
                    try:
                        report["rows"].append(measure(args, gpus, slots, Path(tmp)))
                    finally:
                        for log in sorted(Path(tmp).glob("*.log")) if logs else ():
                            logs.add(log, arcname=f"g{gpus}-s{slots}/{log.name}")
                if args.out:
                    args.out.write_text(json.dumps(report, indent=2))
    finally:
        if logs:
            logs.close()
    for slots in {r["slots"] for r in report["rows"]}:
        rows = {
            r["gpus"]: r
            for r in report["rows"]
            if r["slots"] == slots and r["status"] == "completed"
        }
        if 1 in rows:
            for n, r in rows.items():
                r["scaling_efficiency"] = round(
                    r["designs_per_hour"] / (n * rows[1]["designs_per_hour"]), 3
                )
    if args.out:
        args.out.write_text(json.dumps(report, indent=2))
    print(
        json.dumps(
            [{k: v for k, v in r.items() if k != "workers"} for r in report["rows"]], indent=1
        )
    )


if __name__ == "__main__":
    main()
