"""The torque-era SAC tables of docs/results.md, built from their data files in
`benchmarks/results/`:

- `robogrammar`: RoboGrammar's four designs, eight `paper` trainings each (`RG_PAPER`);
- `evolved`: the MPC evolutions' best designs trained with SAC (`EVOLVED`)
(the RL evolutions' tables, which read these trainings too, are `benchmarks/evolution_tables.py`).

    python benchmarks/rl_tables.py                          # every table, on stdout
    python benchmarks/rl_tables.py --write docs/results.md  # each between its markers

A training is a job of a `benchmarks/gpu_design.py` file, whatever its shape: one batch
report, or calls that are reports, hold one (`report`) or several processes' reports
(`processes`). `FILE#N` takes only the jobs of the file's variant N. tests/benchmarks
checks that the tables in docs/results.md are this script's output.
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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
COMMAND = "python benchmarks/rl_tables.py --write docs/results.md"
BATCH = "a gpu_design.py file"

# RoboGrammar's designs at `paper`, eq. 2: per design (table order), its trainings as
# groups of files, each group's jobs in file order and by seed within a file
RG_PAPER: dict[str, tuple[tuple[str, ...], ...]] = {
    "ridged": (("2026-12-12-batch8-h100.json", "2026-12-12-batch32-h100.json"),
               ("2026-12-13-robogrammar-seeds-h100.json",)),
    "flat": (("2026-12-12-variants-h100.json#2", "2026-12-12-batch8-h100.json",
              "2026-12-12-slot1-h100.json", "2026-12-12-batch32-h100.json"),
             ("2026-12-12-spread-h100.json#1",),
             ("2026-12-13-release-fix-paper-trainings-h100.json",)),
    "gap": (("2026-12-12-batch8-h100.json", "2026-12-12-batch32-h100.json"),
            ("2026-12-13-robogrammar-seeds-h100.json",)),
    "frozen": (("2026-12-12-batch8-h100.json", "2026-12-12-batch32-h100.json"),
               ("2026-12-13-robogrammar-seeds-h100.json",)),
}  # fmt: skip
FAST32 = "2026-12-13-fast32-h100.json"  # the panel and RoboGrammar's seeds 0–2 at `fast`
EVOLVED_CPU = "2026-12-13-rl-evolved-cpu.json"  # the MPC winners, `paper` 0–1, `fast` 0–2
EVOLVED_H100 = ("2026-12-13-evolved-h100.json", "2026-12-13-release-fix-paper-trainings-h100.json")
# the MPC winners: (design, terrain, the row's label)
EVOLVED = (
    ("evolved-mpc-flat", "flat", "evolved, flat (5 segments, 1 leg pair)"),
    ("evolved-mpc-ridged", "ridged", "evolved, ridged (5 segments, 2 leg pairs)"),
    ("evolved-mpc-frozen", "frozen", "evolved, frozen (5 segments, 1 leg pair)"),
)  # fmt: skip


def jobs(name: str) -> list[dict]:
    """The ok jobs of a `gpu_design.py` file (`FILE#N`: of its variant N only)."""
    file, _, variant = name.partition("#")
    path = RESULTS / file
    data = read_json(path, BATCH)

    def of(report: dict) -> list[dict]:
        if "results" in report:
            return list(report["results"])
        found = []
        for call in report["calls"]:
            if "processes" in call:
                found += [j for p in call["processes"] for j in of(p["report"])]
            else:
                found += of(call.get("report", call))
        return found

    try:
        found = [j for j in of(data) if j["status"] == "ok"]
        if variant:
            found = [j for j in found if j["variant"] == int(variant)]
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not {BATCH} ({type(e).__name__}: {e})") from e
    if not found:
        raise TableError(f"{path}: no ok jobs{f' of variant {variant}' if variant else ''}")
    return found


def fitness(names: Sequence[str], design: str, preset: str = "paper") -> list[float]:
    """A design's trainings at `preset` in the files `names`: file by file, by seed."""
    found = []
    for name in names:
        mine = [j for j in jobs(name) if j["design"] == design and j["preset"] == preset]
        found += [float(j["fitness"]) for j in sorted(mine, key=lambda j: j["seed"])]
    if not found:
        raise TableError(f"{', '.join(names)}: no {preset} training of {design}")
    return found


def _seeds(names: Sequence[str], design: str) -> str:
    """A group's seeds: "seed 0", "seeds 1–3", "seeds 0, 0, 1"."""
    seeds = [j["seed"] for n in names for j in sorted(
        (j for j in jobs(n) if j["design"] == design and j["preset"] == "paper"),
        key=lambda j: j["seed"])]  # fmt: skip
    if len(set(seeds)) == 1:
        return f"seed {seeds[0]}"
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds {seeds[0]}–{seeds[-1]}"
    return "seeds " + ", ".join(map(str, seeds))


def _range(values: list[float], digits: int) -> str:  # "min–max"
    return f"{num(min(values), digits)}–{num(max(values), digits)}"


def rg_paper(design: str) -> list[float]:
    """RoboGrammar's design's `paper` trainings (`RG_PAPER`)."""
    return [f for group in RG_PAPER[design] for f in fitness(group, f"robogrammar-{design}")]


def rg_summary(design: str) -> str:
    """RoboGrammar's `paper` trainings: mean ± std (range)."""
    values = rg_paper(design)
    return (f"{num(statistics.fmean(values), 4)} ± {num(statistics.stdev(values), 4)} "
            f"({_range(values, 4)})")  # fmt: skip


def rg_fast(design: str) -> str:
    """RoboGrammar's design at `fast`, seeds 0 / 1 / 2."""
    return " / ".join(num(f, 4) for f in fitness([FAST32], f"robogrammar-{design}", "fast"))


def robogrammar() -> str:
    rows = []
    for design, groups in RG_PAPER.items():
        each = ", ".join(", ".join(num(f, 4) for f in fitness(g, f"robogrammar-{design}"))
                         + f" ({_seeds(g, f'robogrammar-{design}')})" for g in groups)  # fmt: skip
        values = rg_paper(design)
        rows.append([design, str(len(values)), each,
                     f"{num(statistics.fmean(values), 4)} ± {num(statistics.stdev(values), 4)}",
                     num(statistics.median(values), 4), _range(values, 4)])  # fmt: skip
    names = list(
        dict.fromkeys(n.partition("#")[0] for gs in RG_PAPER.values() for g in gs for n in g)
    )
    header = ("design", "trainings", "fitness of each", "mean ± std", "median", "range")
    return generated_by(COMMAND, names) + table(header, rows)


def evolved() -> str:
    """Per MPC winner: its `paper` trainings (CPU, H100), all six's mean ± std (range;
    bold above RoboGrammar's mean), its `fast` ones, and RoboGrammar's design's."""
    rows = []
    for design, terrain, label in EVOLVED:
        cpu, h100 = fitness([EVOLVED_CPU], design), fitness(EVOLVED_H100, design)
        both = cpu + h100
        mean = statistics.fmean(both)
        summary = f"{num(mean, 3)} ± {num(statistics.stdev(both), 3)}"
        if mean > statistics.fmean(rg_paper(terrain)):
            summary = f"**{summary}**"
        rows.append([label, " / ".join(num(f, 4) for f in cpu),
                     " / ".join(num(f, 4) for f in h100), f"{summary} ({_range(both, 3)})",
                     " / ".join(num(f, 4) for f in fitness([EVOLVED_CPU], design, "fast")),
                     rg_summary(terrain), rg_fast(terrain)])  # fmt: skip
    header = ("design (terrain)", "`paper`, CPU, seeds 0 / 1", "`paper`, H100, seeds 0 / 1 / 2 / 3",
              "all six `paper`: mean ± std (range)", "`fast`, CPU, seeds 0 / 1 / 2",
              "RoboGrammar's design, `paper` (H100): mean ± std (range), 8 trainings",
              "its `fast`, seeds 0 / 1 / 2")  # fmt: skip
    names = [EVOLVED_CPU, *EVOLVED_H100, FAST32]
    return generated_by(COMMAND, names) + table(header, rows)


TABLES = {"robogrammar": robogrammar, "evolved": evolved}


def blocks() -> list[Block]:
    """Every table, between its `<!-- rl-NAME:begin/end -->` markers."""
    return marked("rl", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
