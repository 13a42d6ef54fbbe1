"""The panel's tables of docs/results.md under SAC, built from their data files in
`benchmarks/results/`:

- `fast`: the panel at the `fast` budget (`FAST32`) beside its `paper` trainings.

    python benchmarks/panel_tables.py                          # every table, on stdout
    python benchmarks/panel_tables.py --write docs/results.md  # each between its markers

Trainings are read as `benchmarks/rl_tables.py` reads them. tests/benchmarks checks that
the tables in docs/results.md are this script's output.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.rl_tables import FAST32, RG_PAPER, fitness, jobs  # noqa: E402
from benchmarks.tables import Block, TableError, cli, generated_by, marked, num, table  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/panel_tables.py --write docs/results.md"
BATCH32 = "2026-12-12-batch32-h100.json"  # the panel at `paper`, seed 0, through 10 slots
# a sampled design has its own row where its `fast` or `paper` fitness is this far out
OWN_ROW_FAST, OWN_ROW_PAPER = 0.01, 0.04


def _seed0(design: str, names: tuple[str, ...] | list[str], preset: str) -> list[float]:
    """A design's seed-0 trainings at `preset` in the files `names`, file by file."""
    found = [float(j["fitness"]) for n in names for j in jobs(n)
             if j["design"] == design and j["preset"] == preset and j["seed"] == 0]  # fmt: skip
    if not found:
        raise TableError(f"{', '.join(names)}: no seed-0 {preset} training of {design}")
    return found


def fast() -> str:
    """RoboGrammar's designs at `fast` (seeds 0–2) beside their seed-0 `paper` trainings
    (its first group of `RG_PAPER`, every one listed); then the sampled designs by `fast`
    fitness, highest first, each its own row where |`fast`| ≥ 0.01 or `paper` ≥ 0.04, the
    rest in one row of ranges; bold: a `paper` figure among `paper`'s three best whose
    design is not among `fast`'s three best."""
    rows = []
    for design, groups in RG_PAPER.items():
        name = f"robogrammar-{design}"
        rows.append([f"RoboGrammar {design}",
                     " / ".join(num(f, 4) for f in fitness([FAST32], name, "fast")),
                     ", ".join(num(f, 4) for f in _seed0(name, groups[0], "paper"))])  # fmt: skip
    sampled = sorted({j["design"] for j in jobs(BATCH32) if j["design"].startswith("sampled-")},
                     key=lambda d: int(d.removeprefix("sampled-")))  # fmt: skip
    pairs = {d: (_seed0(d, [FAST32], "fast")[0], _seed0(d, [BATCH32], "paper")[0]) for d in sampled}
    order = sorted(pairs, key=lambda d: -pairs[d][0])
    top_fast = set(order[:3])
    top_paper = set(sorted(pairs, key=lambda d: -pairs[d][1])[:3])
    rest = []
    for d in order:
        f, p = pairs[d]
        if abs(f) < OWN_ROW_FAST and p < OWN_ROW_PAPER:
            rest.append(d)
            continue
        cell = num(p, 3)
        rows.append([d, num(f, 3), f"**{cell}**" if d in top_paper - top_fast else cell])
    if rest:
        fs, ps = [pairs[d][0] for d in rest], [pairs[d][1] for d in rest]
        rows.append([f"the other {len(rest)}", f"{num(min(fs), 3)} … {num(max(fs), 3)}",
                     f"{num(min(ps), 3)} … {num(max(ps), 3)}"])  # fmt: skip
    names = [FAST32, *dict.fromkeys(n.partition("#")[0] for g in RG_PAPER.values() for n in g[0])]
    header = ("design", "`fast`, seeds 0 / 1 / 2", "`paper`, seed 0 (above)")
    return generated_by(COMMAND, names) + table(header, rows)


TABLES = {"fast": fast}


def blocks() -> list[Block]:
    """Every table, between its `<!-- panel-NAME:begin/end -->` markers."""
    return marked("panel", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
