"""The torque-era MPPI tables of docs/results.md ("Under MPC"), built from their data files
in `benchmarks/results/` (the RL searches' best designs planned with MPPI, `RL_WINNERS`,
are `benchmarks/winners_table.py`'s table).

- `robogrammar`: RoboGrammar's four designs, seeds 0–2, eq. 2 (`robomorph evaluate` runs);
- `evolved`: the short MPC evolutions' best so far and their winners re-evaluated;
- `frozen-winner`: the four-episode frozen run's winner against RoboGrammar's frozen
  design, four episodes a seed, seeds 0–7;
- `elite-draws`: `--elite-draws 1` against `3`, four short runs each.

    python benchmarks/mpc_tables.py                          # every table, on stdout
    python benchmarks/mpc_tables.py --write docs/results.md  # each between its markers

tests/benchmarks checks that the tables in docs/results.md are this script's output.
"""

from __future__ import annotations

import math
import statistics
import sys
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
COMMAND = "python benchmarks/mpc_tables.py --write docs/results.md"
ROBOGRAMMAR = "2026-12-12-mpc-robogrammar-cpu.json"
EVOLVED = "2026-12-12-mpc-evolution-cpu.json"
FROZEN_WINNER = "2026-12-22-mpc-frozen-winner-vs-robogrammar-cpu.json"
ELITE_DRAWS = "2026-12-22-elite-draws-frozen-smoke-cpu.json"
RL_WINNERS = "2026-12-13-mpc-rl-winners-cpu.json"
DESIGNS = ("ridged", "flat", "gap", "frozen")  # RoboGrammar's, in the table's order
TERRAINS = ("flat", "ridged", "frozen")  # the short MPC evolutions', in the table's order


def _mean_std(values: list[float], std=statistics.stdev) -> str:
    """Mean ± standard deviation (the sample's unless `std` says), 4 decimals below 0.1
    and 3 from it."""
    mean = statistics.fmean(values)
    digits = 3 if abs(mean) >= 0.1 else 4
    return f"{num(mean, digits)} ± {num(std(values), digits)}"


def robogrammar_runs() -> dict[str, list[float]]:
    """RoboGrammar's design → its fitness per seed (0, 1, 2), each on its own terrain."""
    path = RESULTS / ROBOGRAMMAR
    data = read_json(path, "a file of MPPI evaluations")
    try:
        runs = {d: sorted((r for r in data["runs"] if r["design"] == f"robogrammar-{d}"),
                          key=lambda r: r["seed"]) for d in DESIGNS}  # fmt: skip
        fitness = {d: [float(r["fitness"]) for r in rs] for d, rs in runs.items()}
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a file of MPPI evaluations ({type(e).__name__}: {e})") from e
    for design, rs in runs.items():
        if [r["seed"] for r in rs] != [0, 1, 2] or any(r["terrain"] != design for r in rs):
            raise TableError(f"{path}: robogrammar-{design} is not seeds 0, 1, 2 on {design}")
    return fitness


def robogrammar() -> str:
    rows = [[f"RoboGrammar {d} ({d})", *(num(f, 4) for f in values), _mean_std(values)]
            for d, values in robogrammar_runs().items()]  # fmt: skip
    header = ("design (terrain)", "seed 0", "seed 1", "seed 2", "mean ± std")
    return generated_by(COMMAND, [ROBOGRAMMAR]) + table(header, rows)


def _body(text: str, path: Path) -> str:
    """A mutated design's body from its reason line: "5 body segments; 1 leg pair; body
    joints roll, lift" → "5 segments, 1 leg pair, body joints roll, lift"."""
    reason = next((x for x in text.splitlines() if x.startswith("reason: ")), "")
    if "of a parent: " not in reason:
        raise TableError(f"{path}: a best design's text has no body summary")
    body = reason.partition("of a parent: ")[2].rstrip(".")
    return body.replace(" body segments", " segments").replace("; ", ", ")


def evolved() -> str:
    """Per terrain: best so far per generation, the winner's body and its re-evaluation
    beside RoboGrammar's design (the higher mean bold)."""
    path = RESULTS / EVOLVED
    data = read_json(path, "a file of MPC evolutions")
    theirs = robogrammar_runs()
    rows = []
    try:
        for terrain in TERRAINS:
            run = data["runs"][terrain]
            curve = ", ".join(num(g["best_fitness"], 4) for g in run["generations"])
            again = [float(f) for f in run["reevaluation"]["fitness"]]
            if run["reevaluation"]["seeds"] != [0, 1, 2]:
                raise TableError(f"{path}: {terrain}'s winner is not re-evaluated on seeds 0–2")
            ours = f"{num(statistics.fmean(again), 3)} ± {num(statistics.stdev(again), 3)}"
            if statistics.fmean(again) > statistics.fmean(theirs[terrain]):
                ours = f"**{ours}**"
            rows.append([terrain, curve, _body(run["best"]["text"], path),
                         " / ".join(num(f, 4) for f in again), ours, _mean_std(theirs[terrain])])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a file of MPC evolutions ({type(e).__name__}: {e})") from e
    header = ("terrain", "best so far, generations 1 → 4", "its best design",
              "re-evaluated, seeds 0 / 1 / 2", "mean ± std",
              "RoboGrammar's design, same controller")  # fmt: skip
    return generated_by(COMMAND, [EVOLVED, ROBOGRAMMAR]) + table(header, rows)


# the frozen-winner table's designs: (key in the file, row label)
FROZEN_DESIGNS = (
    ("d77cfe7b7e51454b7", "`d77cfe7b7e51454b7` (the run's best)"),
    ("robogrammar-frozen", "RoboGrammar frozen"),
)


def frozen_winner() -> str:
    """Per design: each seed's per-episode fitness (the mean of its four episodes), mean ±
    std (of the eight seeds as a population, as the section has always given it), median, episodes to the end and the mean by survival (each episode's score times
    the share of the episode it lasted)."""
    path = RESULTS / FROZEN_WINNER
    data = read_json(path, "a file of MPPI re-evaluations")
    rows = []
    try:
        for key, label in FROZEN_DESIGNS:
            seeds = sorted(data["designs"][key], key=lambda s: s["seed"])
            values = [float(s["fitness"]) for s in seeds]
            lengths = [int(n) for s in seeds for n in s["lengths"]]
            survival = [math.fsum(e * n / PAPER_STEPS for e, n in zip(s["episodes"], s["lengths"],
                                                                       strict=True))
                        / len(s["episodes"]) for s in seeds]  # fmt: skip
            rows.append([label, ", ".join(num(v, 4) for v in values),
                         _mean_std(values, statistics.pstdev),
                         num(statistics.median(values), 4),
                         f"{sum(n >= PAPER_STEPS for n in lengths)} of {len(lengths)}",
                         num(statistics.fmean(survival), 4)])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(
            f"{path}: not a file of MPPI re-evaluations ({type(e).__name__}: {e})"
        ) from e
    header = ("design", "per seed, seeds 0–7", "mean ± std", "median", "episodes to step 1,000",
              "by survival: mean")  # fmt: skip
    return generated_by(COMMAND, [FROZEN_WINNER]) + table(header, rows)


def elite_draws() -> str:
    """`--elite-draws 1` against `3`, a column each: evaluations, #1's search and fresh
    fitness, their mean and overstatement, the best fresh mean of each top three."""
    path = RESULTS / ELITE_DRAWS
    data = read_json(path, "an elite-draws comparison")
    columns = []
    try:
        for n in (1, 3):
            config = data["configs"][f"elite_draws={n}"]
            runs = sorted(config["runs"], key=lambda r: r["seed"])
            evaluations = ", ".join(str(r["evaluations"]) for r in runs)
            if n > 1:
                evaluations += (", of them " + ", ".join(str(r["remeasured"]) for r in runs)
                                + " re-measures")  # fmt: skip
            firsts = []
            for i, r in enumerate(runs):
                first = r["top3"][0]
                cell = f"{num(first['search_fitness'], 3)} → {num(first['fresh_mean'], 3)}"
                if n > 1:
                    draws = first["draws_in_search"]
                    cell += f" ({draws} draw{'s' * (draws != 1)})" if i == 0 else f" ({draws})"
                firsts.append(cell)
            best = [max(d["fresh_mean"] for d in r["top3"]) for r in runs]
            columns.append([
                evaluations, ", ".join(firsts),
                f"{num(config['mean_first_fresh'], 3)}; {num(config['mean_first_gap'], 3)}",
                ", ".join(num(b, 3) for b in best) + f" ({num(statistics.fmean(best), 3)})",
            ])  # fmt: skip
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise TableError(f"{path}: not an elite-draws comparison ({type(e).__name__}: {e})") from e
    labels = ("evaluations per run (seeds 0, 1, 2, 3)",
              "the search's #1: its search fitness → fresh mean over 8 seeds",
              "mean of #1's fresh means; mean overstatement",
              "best fresh mean among each run's top three (mean)")  # fmt: skip
    rows = [[label, *(c[i] for c in columns)] for i, label in enumerate(labels)]
    return generated_by(COMMAND, [ELITE_DRAWS]) + table(("", "N = 1 (the paper)", "N = 3"), rows)


TABLES = {
    "robogrammar": robogrammar,
    "evolved": evolved,
    "frozen-winner": frozen_winner,
    "elite-draws": elite_draws,
}


def blocks() -> list[Block]:
    """Every table, between its `<!-- mpc-NAME:begin/end -->` markers."""
    return marked("mpc", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
