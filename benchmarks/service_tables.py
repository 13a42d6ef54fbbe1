"""The service's tables of docs/benchmarks.md, built from their data files.

- `evolution-fast`: a short evolution through the service, per generation
  (`benchmarks/generation.py`'s output, `2026-12-13-evolution-h100.json`);
- `evolution-episode`: the `paper` evolution scored per episode, per device call, from
  its output and each call's `nvidia-smi` samples (`…-call<N>-util-h200.csv`);
- `load`: the coordinator under load (`benchmarks/load.py`'s outputs);
- `proposals`: a generation of LLM proposals in flight (`benchmarks/proposals.py`'s).

    python benchmarks/service_tables.py                             # the tables, on stdout
    python benchmarks/service_tables.py --write docs/benchmarks.md  # between their markers

tests/benchmarks checks that the tables in docs/benchmarks.md are this script's output.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.tables import (  # noqa: E402
    Block,
    TableError,
    busy_counts,
    cli,
    generated_by,
    marked,
    num,
    read_json,
    table,
)

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/service_tables.py --write docs/benchmarks.md"
GENERATION = "a generation.py output"


def _row(path: Path) -> dict:
    """A generation.py output's one row (one card count)."""
    data = read_json(path, GENERATION)
    rows = data.get("rows")
    if not isinstance(rows, list) or len(rows) != 1 or not isinstance(rows[0], dict):
        raise TableError(f"{path}: not {GENERATION} of one row")
    return rows[0]


def utilisation(path: Path) -> dict:
    """A call's `nvidia-smi` samples (time, GPU %, memory MiB a line): how many, how many
    busy and idle (`benchmarks.tables.busy_counts`), and the peak memory."""
    try:
        samples = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
        busy = [int(s[1].split("%")[0]) for s in samples]
        memory = [int(s[2].split("MiB")[0]) for s in samples]
    except (OSError, IndexError, ValueError) as e:
        raise TableError(f"{path}: not nvidia-smi samples ({type(e).__name__}: {e})") from e
    if not samples:
        raise TableError(f"{path}: no samples")
    return {**busy_counts(busy), "peak_mib": max(memory)}


# --- a short evolution at `fast` (H100, 2026-12-13) ---------------------------------------

EVOLUTION_FAST = "2026-12-13-evolution-h100.json"


def evolution_fast() -> str:
    """Per generation: its wall time, designs evaluated and fitness (the run's best bold);
    then the run."""
    path = RESULTS / EVOLUTION_FAST
    run = _row(path)
    try:
        rows = []
        for g in run["generations"]:
            best = num(g["max_fitness"], 4)
            if g["max_fitness"] == run["best_fitness"]:
                best = f"**{best}**"
            rows.append([str(g["number"]), f"{g['wall_s']:.1f} s", str(g["evaluated"]), best,
                         num(g["mean_fitness"], 4), num(g["median_fitness"], 4)])  # fmt: skip
        rows.append(["run", f"{run['wall_s']:.1f} s",
                     f"{run['evaluations']} of {run['designs']}", "", "", ""])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not {GENERATION} ({type(e).__name__}: {e})") from e
    header = ["generation", "wall", "evaluated (the rest: repeats reused)", "best", "mean",
              "median"]  # fmt: skip
    return generated_by(COMMAND, [EVOLUTION_FAST]) + table(header, rows)


# --- the `paper` evolution scored per episode (H200, 2026-12-21) --------------------------

EVOLUTION_EPISODE = "2026-12-21-evolution-paper-episode-h200.json"
EPISODE_UTIL = "2026-12-21-evolution-paper-flat-seed0-episode-call{n}-util-h200.csv"
# what each call ran, in order
EPISODE_CALLS = (
    "generation 1 (10 designs, cold cache), drained at 120 s",
    "generation 2, drained at 120 s",
    "generation 3, the run completed",
)


def evolution_episode() -> str:
    """Per call: wall, evaluations finished, GPU-s per design, the card's busy samples and
    peak memory; then the run."""
    path = RESULTS / EVOLUTION_EPISODE
    run = _row(path)
    try:
        calls, gpus = run["calls"], int(run["gpus"])
        if len(calls) != len(EPISODE_CALLS):
            raise ValueError(f"{len(calls)} calls, not {len(EPISODE_CALLS)}")
        rows = []
        for n, (call, what) in enumerate(zip(calls, EPISODE_CALLS, strict=True), 1):
            util = utilisation(RESULTS / EPISODE_UTIL.format(n=n))
            wall, done = float(call["wall_s"]), int(call["finished"])
            rows.append([str(n), what, f"{wall:.1f} s", str(done), f"{wall * gpus / done:.1f}",
                         f"{util['busy']} / {util['idle']} of {util['samples']}",
                         f"{util['peak_mib']:,} MiB"])  # fmt: skip
        total = sum(float(c["wall_s"]) for c in calls)
        rows.append([f"1–{len(calls)}", "the whole run", f"{total:,.1f} s",
                     str(run["evaluations"]),
                     f"**{run['gpu_s_per_design']:.1f}** ({run['designs_per_hour']:.0f} designs/h)",
                     "", ""])  # fmt: skip
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as e:
        raise TableError(f"{path}: not {GENERATION} over calls ({type(e).__name__}: {e})") from e
    header = ["call", "what ran", "wall", "evaluations finished", "GPU-s/design",
              "GPU ≥ 90 % / < 10 % busy (5 s samples)", "peak card memory"]  # fmt: skip
    utils = [EPISODE_UTIL.format(n=n) for n in range(1, len(EPISODE_CALLS) + 1)]
    return generated_by(COMMAND, [EVOLUTION_EPISODE, *utils]) + table(header, rows)


# --- the coordinator under load (PostgreSQL, 2026-12-12) ----------------------------------

# (file, date, machine, database, a note on its barrier figure)
LOAD = (
    ("2026-12-12-load-postgres-cpu.json", "2026-12-12",
     "this 2-core CI-class machine, shared with other test runs", "Postgres 15", "; old clock"),
    ("2026-12-12-load-postgres-repeat-cpu.json", "2026-12-12, after the fixes below",
     "the same kind of machine, quiet", "Postgres 15", ""),
)  # fmt: skip


def load() -> str:
    """Per run: designs/s, status latency, the barrier's delay to the next task (the
    lowest median bold) and the poll errors."""
    runs = []
    for name, date, machine, database, note in LOAD:
        path = RESULTS / name
        data = read_json(path, "a load.py output")
        try:
            barrier = data["barrier_to_next_task_s"]
            median, high = float(barrier["median"]), float(barrier["max"])
            designs = int(data["population"]) * int(data["generations"])
            cells = [
                date,
                machine,
                database,
                f"{float(data['designs_per_s']):.2f} ({designs:,} designs in "
                f"{float(data['elapsed_s']):,.0f} s)",
                f"{float(data['status_p50_ms']):.0f} ms",
                f"{float(data['status_p99_ms']):.0f} ms",
            ]
            tail = f" ({int(barrier['n'])} boundaries{note})"
            errors = f"{int(data['poll_errors'])} of {int(data['status_requests']):,}"
        except (KeyError, TypeError, ValueError) as e:
            raise TableError(f"{path}: not a load.py output ({type(e).__name__}: {e})") from e
        runs.append((median, cells, f"{median:.2f} s / {high:.2f} s", tail, errors))
    lowest = min(median for median, *_ in runs)
    rows = [
        [*cells, (f"**{barrier}**" if median == lowest else barrier) + tail, errors]
        for median, cells, barrier, tail, errors in runs
    ]
    header = ["date", "machine", "database", "designs/s", "status p50", "status p99",
              "barrier → next task (median / max)", "poll errors"]  # fmt: skip
    return generated_by(COMMAND, [name for name, *_ in LOAD]) + table(header, rows)


# --- proposals in flight (CPU, 2026-12-23) ------------------------------------------------

PROPOSALS = "2026-12-23-proposals-in-flight-cpu.json"
# (mode, behaviour, proposals in flight) → (where, what the in-flight cell adds), in order
PROPOSAL_ROWS = (
    (("embedded", "new", 32),
     ("embedded (`robomorph run`'s runner, SQLite)", " (`proposals_in_flight`, the default)")),
    (("embedded", "new", 16), ("embedded", "")),
    (("embedded", "old", 4), ("embedded, before (a pool of 4 threads)", "")),
    (("service", "new", 32),
     ("service (uvicorn, Redis, Postgres, a generate worker: threads, 32)", "")),
    (("service", "new", 16), ("service", "")),
    (("service", "old", 32),
     ("service, before (generate worker `--pool prefork --concurrency 4`)", " asked, 4 run")),
)  # fmt: skip


def proposals() -> str:
    """Per way of running: first and last proposal recorded, and the most requests at once;
    the default's (new, all of a generation in flight) last recorded bold."""
    path = RESULTS / PROPOSALS
    data = read_json(path, "a proposals.py output")
    try:
        population = int(data["population"])
        by_key = {(r["mode"], r["behaviour"], int(r["proposals_in_flight"])): r
                  for r in data["rows"]}  # fmt: skip
        rows = []
        for key, (where, note) in PROPOSAL_ROWS:
            r = by_key[key]
            last = f"{float(r['all_recorded_s']):.1f} s"
            if key[1] == "new" and key[2] == population:
                last = f"**{last}**"
            rows.append([where, f"{key[2]}{note}", f"{min(r['recorded_s']):.1f} s", last,
                         str(r["max_requests_in_flight"])])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a proposals.py output ({type(e).__name__}: {e})") from e
    header = ["where", "in flight", "first recorded", f"all {population} recorded",
              "most requests at once"]  # fmt: skip
    return generated_by(COMMAND, [PROPOSALS]) + table(header, rows)


TABLES: dict[str, Callable[[], str]] = {
    "evolution-fast": evolution_fast,
    "evolution-episode": evolution_episode,
    "load": load,
    "proposals": proposals,
}


def blocks() -> list[Block]:
    return marked("service", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
