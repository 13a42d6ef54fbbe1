"""The table of docs/results.md "Longer MPC searches on frozen (48 designs, on a CPU)":
per run, its date, host and wall time, its best fitness so far by generation, its best
design, and that design's per-episode figures on fresh seeds where the run's file or a
re-evaluation file (`RECHECKS`) has them, built from the runs' files in `benchmarks/results/`.

    python benchmarks/frozen_runs_table.py                          # the table, on stdout
    python benchmarks/frozen_runs_table.py --write docs/results.md  # between its markers

A run's file has its generations' summaries (`generations`, each with `best_fitness` or
`best_so_far`) or its designs (`designs`, each with `generation` and `fitness`).
tests/benchmarks checks that the table in docs/results.md is this script's output.
"""

from __future__ import annotations

import statistics
import sys
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.tables import (  # noqa: E402
    PAPER_STEPS,
    Block,
    TableError,
    cli,
    generated_by,
    marked,
    num,
    read_json,
    table,
)

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/frozen_runs_table.py --write docs/results.md"
RUNS = (
    ("(eq. 2)", "2026-12-18-mpc-evolution-frozen48-cpu.json"),
    ("`--fitness episode`", "2026-12-21-mpc-evolution-frozen48-episode-cpu.json"),
    ("`--fitness episode --sim mppi.episodes=2`",
     "2026-12-21-mpc-evolution-frozen48-episode2-cpu.json"),
    ("`--fitness episode --sim mppi.episodes=4`, old planner",
     "2026-12-22-mpc-evolution-frozen48-episode4-cpu.json"),
    ("`--fitness episode --sim mppi.episodes=4`, fixed-order planner",
     "2026-12-22-mpc-evolution-frozen48-episode4-exact-cpu.json"),
    ("`--fitness survival --sim mppi.episodes=4`",
     "2026-12-22-mpc-evolution-frozen48-survival-cpu.json"),
)  # fmt: skip
WHAT = "an MPC run's file"
# runs whose winner was re-evaluated in a file of its own: run file -> that file
RECHECKS = {
    "2026-12-22-mpc-evolution-frozen48-episode4-exact-cpu.json":
        "2026-12-22-mpc-frozen-winner-vs-robogrammar-cpu.json",
    "2026-12-22-mpc-evolution-frozen48-survival-cpu.json":
        "2026-12-22-mpc-frozen-survival-recheck-cpu.json",
}  # fmt: skip
RECHECK = "a file of MPPI re-evaluations"


def recheck(name: str, design: str) -> str:
    """The design's per-episode figures in a re-evaluation file (its seeds, each the mean
    of its episodes' per-episode scores): mean (median); episodes whole of all."""
    path = RESULTS / name
    data = read_json(path, RECHECK)
    try:
        seeds = data["designs"][design]
        seeds = seeds["seeds"] if isinstance(seeds, dict) else seeds
        per = [statistics.fmean(float(e) for e in s["episodes"]) for s in seeds]
        lengths = [int(n) for s in seeds for n in s["lengths"]]
    except (KeyError, TypeError, ValueError, statistics.StatisticsError) as e:
        raise TableError(f"{path}: not {RECHECK} of {design} ({type(e).__name__}: {e})") from e
    whole = sum(n >= PAPER_STEPS for n in lengths)
    return f"{num(statistics.fmean(per), 4)} ({num(statistics.median(per), 4)}); {whole} of {len(lengths)}"


def _minutes(data: dict) -> int:
    """The run's wall time in minutes: `run_wall_s`, or its start and end times."""
    if "run_wall_s" in data:
        return round(float(data["run_wall_s"]) / 60)
    start, end = (data["run_started"], data["run_finished"]) if "run_started" in data else (
        data["started"], data["stopped"])  # fmt: skip

    def at(s: str) -> datetime:
        return datetime.fromisoformat(s.split(" UTC")[0])

    return round((at(end) - at(start)).total_seconds() / 60)


def curve(data: dict) -> tuple[list[float], str]:
    """Best fitness so far after each generation, and the best design's id."""
    if "generations" in data:
        best = [float(g.get("best_fitness", g.get("best_so_far"))) for g in data["generations"]]
        return best, data["best"]["design_id"]
    scored = [d for d in data["designs"] if d["fitness"] is not None]
    best, top = [], None
    for number in sorted({d["generation"] for d in data["designs"]}):
        for d in (d for d in scored if d["generation"] == number):
            top = d if top is None or d["fitness"] > top["fitness"] else top
        best.append(float(top["fitness"]))
    return best, top["design_id"]


def frozen_runs() -> str:
    """Per run: its flags, date, host, minutes, best so far by generation (bold: the
    generation that reached the run's best), its best design, and where the
    file re-evaluated that design, its per-episode mean (median) and whole episodes."""
    rows = []
    for flags, name in RUNS:
        path = RESULTS / name
        data = read_json(path, WHAT)
        try:
            best, design = curve(data)
            cells = [num(b, 4) for b in best]
            first = best.index(best[-1])
            cells[first] = f"**{cells[first]}**"
            summary = data.get("summary")
            fresh = "—" if not summary else (
                f"{num(summary['per_episode_mean'], 4)} ({num(summary['per_episode_median'], 4)}); "
                f"{summary['full_length']} of {len(data['reevaluated'])}")  # fmt: skip
            when = f"{data['date']}, {data['host']}, {_minutes(data)} min"
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise TableError(f"{path}: not {WHAT} ({type(e).__name__}: {e})") from e
        if name in RECHECKS:
            fresh = recheck(RECHECKS[name], design)
        rows.append([flags, when, ", ".join(cells), f"`{design}`", fresh])
    header = ("flags", "date, host, wall time", "best so far, generations 1 → 6 (m/s, its own score)",
              "its best design", "on fresh seeds 0–7, per episode: mean (median); episodes whole")  # fmt: skip
    names = [n for _, n in RUNS] + list(RECHECKS.values())
    return generated_by(COMMAND, names) + table(header, rows)


def blocks() -> list[Block]:
    """The table, between its `<!-- mpc-frozen-runs:begin/end -->` markers."""
    return marked("mpc", {"frozen-runs": frozen_runs})


if __name__ == "__main__":
    cli(__doc__, blocks)
