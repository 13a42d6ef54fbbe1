"""The table of docs/results.md "Our RL runs' best designs under MPC (MPPI)", built from
its data files in `benchmarks/results/`: each design the RL searches found, planned with
MPPI on seeds 0–2 (`benchmarks/mpc_tables.py`'s `RL_WINNERS`), beside its `paper`
trainings under SAC that the sections above give (the `paper` evolution's own training,
read from its run database as `benchmarks/run_tables.py` reads it; the retrainings, read
as `benchmarks/evolution_tables.py` reads them).

    python benchmarks/winners_table.py                          # the table, on stdout
    python benchmarks/winners_table.py --write docs/results.md  # between its markers

tests/benchmarks checks that the table in docs/results.md is this script's output.
"""

from __future__ import annotations

import math
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import run_tables  # noqa: E402
from benchmarks.evolution_tables import RETRAIN_GAP, RETRAIN_PAPER  # noqa: E402
from benchmarks.mpc_tables import RL_WINNERS  # noqa: E402
from benchmarks.rl_tables import jobs  # noqa: E402
from benchmarks.tables import (  # noqa: E402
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
COMMAND = "python benchmarks/winners_table.py --write docs/results.md"
DESIGNS_FILE = ROOT / "benchmarks" / "evolved.json"  # the winners' names and design ids
RUN = "paper-eq2"  # the `paper` evolution's database (`run_tables.RUNS`)
PAPER_FLAT = "2026-12-13-rl-evolved-paper-flat-cpu.json"  # the dive, seeds 1 and 2
LENGTHS = "2026-12-13-rl-evolved-paper-flat-lengths-cpu.json"  # both, seed 1, with lengths
# (design, row label, where its `paper` trainings under SAC are: "run" for its training
# in the `paper` evolution, else gpu_design.py files)
DESIGNS = (
    ("evolved-rl-paper-flat-g3", "evolved-rl-paper-flat-g3 (flat)", ("run", LENGTHS)),
    ("evolved-rl-paper-flat", "evolved-rl-paper-flat, the dive (flat)",
     ("run", PAPER_FLAT, LENGTHS)),
    ("evolved-rl-ridged", "evolved-rl-ridged (ridged)", (RETRAIN_PAPER,)),
    ("evolved-rl-frozen", "evolved-rl-frozen (frozen)", (RETRAIN_PAPER,)),
    ("evolved-rl-gap", "evolved-rl-gap (gap)", (RETRAIN_GAP,)),
)  # fmt: skip
WORDS = {1: "one", 2: "two", 3: "three", 4: "four"}


def _figures(x: float) -> str:
    """Two significant figures: 0.040, 0.0074."""
    return num(x, max(0, 1 - math.floor(math.log10(abs(x))))) if x else num(x, 1)


def _lengths(full: int | None, rollouts: int | None) -> dict | None:
    """How many rollouts ran the whole episode, and whether most ended early (a dive
    under eq. 2, `robomorph.shared.sim.result.mostly_fell`)."""
    from robomorph.shared.sim.result import mostly_fell

    if full is None or not rollouts:
        return None
    return {"full": full, "rollouts": rollouts, "fell": mostly_fell(full, rollouts, None)}


def _run_training(design: str) -> tuple[float, dict | None]:
    """The design's training in the `paper` evolution: its evaluated row of the run."""
    ids = {d["name"]: d["design_id"] for d in read_json(DESIGNS_FILE, "a designs file")["designs"]}
    if design not in ids:
        raise TableError(f"{DESIGNS_FILE}: no design {design}")
    rows = [d for d in run_tables.load_run(RUN)["designs"]
            if d.design_id == ids[design] and d.status == "evaluated"]  # fmt: skip
    if len(rows) != 1:
        raise TableError(
            f"{RESULTS / run_tables.RUNS[RUN]}: {len(rows)} evaluated rows of {design}"
        )
    return float(rows[0].fitness), _lengths(rows[0].full_rollouts, rows[0].rollouts)


def trainings(design: str, sources: tuple[str, ...]) -> list[tuple[float, dict | None]]:
    """A design's `paper` trainings under SAC, (fitness, lengths or None) each, source by
    source and by seed; a job repeated to record its lengths (the same seed, the same
    fitness to every digit) is one training."""
    found: dict[tuple, dict | None] = {}
    for source in sources:
        if source == "run":
            fitness, lengths = _run_training(design)
            found[("run", fitness)] = lengths
            continue
        for j in sorted((j for j in jobs(source) if j["design"] == design and j["preset"] == "paper"),
                        key=lambda j: j["seed"]):  # fmt: skip
            n = j.get("lengths") or {}
            key = (j["seed"], float(j["fitness"]))
            found[key] = _lengths(n.get("full_length"), n.get("rollouts")) or found.get(key)
    if not found:
        raise TableError(f"{', '.join(sources)}: no paper training of {design}")
    return [(key[1], lengths) for key, lengths in found.items()]


def sac_cell(values: list[tuple[float, dict | None]]) -> str:
    """The trainings' mean (3 decimals), how many, and what their recorded lengths say."""
    mean, n = num(statistics.fmean(f for f, _ in values), 3), len(values)
    known = [lengths for _, lengths in values if lengths]
    if known and len(known) == n and all(x["full"] == x["rollouts"] for x in known):
        return f"{mean} ({n} trainings, every rollout to the end)"
    if known and all(x["fell"] for x in known):
        k = WORDS.get(len(known), str(len(known)))
        return f"{mean} ({n} trainings; the {k} with lengths recorded dive)"
    return f"{mean} ({n})"


def rl_mpc() -> str:
    """Per RL winner: each seed's MPPI episode (eq. 2, its length), the mean, the mean per
    episode (eq. 2 × length / episode length) and its `paper` trainings under SAC."""
    path = RESULTS / RL_WINNERS
    data = read_json(path, "a gpu_design.py file of MPPI episodes")
    rows, names = [], [RL_WINNERS]
    for design, label, sources in DESIGNS:
        try:
            runs = sorted((r for r in data["results"] if r["design"] == design
                           and r["status"] == "ok"), key=lambda r: r["seed"])  # fmt: skip
            values = [float(r["fitness"]) for r in runs]
            lengths = [int(r["lengths"]["median_length"]) for r in runs]
            episode = [f * n / int(r["lengths"]["episode_length"])
                       for f, n, r in zip(values, lengths, runs, strict=True)]  # fmt: skip
        except (KeyError, TypeError, ValueError, ZeroDivisionError) as e:
            raise TableError(
                f"{path}: not a gpu_design.py file of MPPI episodes ({type(e).__name__}: {e})"
            ) from e
        if [r["seed"] for r in runs] != [0, 1, 2]:
            raise TableError(f"{path}: {design} is not planned on seeds 0, 1, 2")
        each = " / ".join(f"{num(f, 4)} ({n})" for f, n in zip(values, lengths, strict=True))
        rows.append([label, each, _figures(statistics.fmean(values)),
                     _figures(statistics.fmean(episode)), sac_cell(trainings(design, sources))])  # fmt: skip
        names += [s for s in sources if s != "run" and s not in names]
    header = ("design (terrain)", "under MPPI, seeds 0 / 1 / 2 (episode length)", "mean",
              "per episode: mean", "under SAC, `paper` (above)")  # fmt: skip
    return generated_by(COMMAND, [*names, run_tables.RUNS[RUN]]) + table(header, rows)


def blocks() -> list[Block]:
    """The table, between its `<!-- winners-rl-mpc:begin/end -->` markers."""
    return marked("winners", {"rl-mpc": rl_mpc})


if __name__ == "__main__":
    cli(__doc__, blocks)
