"""The panel's tables of docs/results.md under SAC, built from their data files in
`benchmarks/results/`:

- `fast`: the panel at the `fast` budget (`FAST32`) beside its `paper` trainings.
- `sampled`: the sampled designs at `paper` through 10 slots (`BATCH32`) and in the slot
  sweep's 8- and 4-slot passes (`PASSES`), with their bodies from `benchmarks/panel.json`.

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
from robomorph.shared.sim.result import mostly_fell  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/panel_tables.py --write docs/results.md"
BATCH32 = "2026-12-12-batch32-h100.json"  # the panel at `paper`, seed 0, through 10 slots
# a sampled design has its own row where its `fast` or `paper` fitness is this far out
OWN_ROW_FAST, OWN_ROW_PAPER = 0.01, 0.04
PANEL = ROOT / "benchmarks" / "panel.json"
# the slot sweep's `paper` passes with rollout lengths: (column, file)
PASSES = (("8-slot pass", "2026-12-13-slot-sweep-paper-s8-h100.json"),
          ("4-slot pass", "2026-12-14-slot-sweep-paper-s4-h100.json"))  # fmt: skip
# `sampled`: a design's own row where |10-slot fitness| ≥ OWN_ROW_PAPER or a pass ≥ this
OWN_ROW_PASS = 0.1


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


def _bodies() -> dict[str, tuple[str, str]]:
    """Each sampled design's (design id, body): its text's `reason:` line, "2 segments,
    1 leg pair, body joints lift"."""
    try:
        found = {}
        for d in read_json(PANEL, "the panel file")["designs"]:
            reason = d["text"].splitlines()[1]
            if d["name"].startswith("sampled-") and reason.startswith("reason: Sampled"):
                body = reason.partition(": ")[2].partition(": ")[2].rstrip(".")
                body = body.replace(" body segment", " segment").replace("; ", ", ")
                found[d["name"]] = (d["design_id"], body)
    except (KeyError, TypeError, IndexError) as e:
        raise TableError(f"{PANEL}: not the panel file ({type(e).__name__}: {e})") from e
    return found


def _pass_job(name: str, design: str) -> tuple[float, int, int, float]:
    """A design's seed-0 `paper` training in a pass file: (fitness, rollouts to the end,
    rollouts, median length)."""
    mine = [
        j for j in jobs(name) if j["design"] == design and j["preset"] == "paper" and j["seed"] == 0
    ]
    try:
        (j,) = mine
        n = j["lengths"]
        return (
            float(j["fitness"]),
            int(n["full_length"]),
            int(n["rollouts"]),
            float(n["median_length"]),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{RESULTS / name}: not one seed-0 paper training of {design} "
                         f"with lengths ({type(e).__name__}: {e})") from e  # fmt: skip


def _length(x: float) -> str:
    return f"{x:,.0f}" if x == int(x) else f"{x:,.1f}"


def sampled() -> str:
    """The sampled designs (a duplicate design id joins the first's row) at `paper`, seed 0:
    through 10 slots (fitness ± its rollouts' spread) and in each pass (fitness; rollouts
    to the end; median length; "(dive)" where most ended early, `mostly_fell`). Own rows,
    first those with 10-slot fitness ≥ 0.04 (highest first), then those a pass puts at
    ≥ 0.1 (by their best pass), then the rest in one row of positive and one of negative
    10-slot fitness, and last those at ≤ −0.04; bold: a column's highest fitness unless it
    dives."""
    bodies = _bodies()
    ten = {j["design"]: j for j in jobs(BATCH32) if j["design"] in bodies and j["seed"] == 0}
    first: dict[str, str] = {}
    same: dict[str, list[str]] = {}
    for d in sorted(bodies, key=lambda d: int(d.removeprefix("sampled-"))):
        if d not in ten:
            raise TableError(f"{RESULTS / BATCH32}: no seed-0 paper training of {d}")
        same.setdefault(first.setdefault(bodies[d][0], d), []).append(d)
    designs = list(same)
    try:
        f10 = {d: float(ten[d]["fitness"]) for d in designs}
        spread = {d: float(ten[d]["spread"]) for d in designs}
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{RESULTS / BATCH32}: not {e} of every sampled design") from e
    runs = {d: [_pass_job(n, d) for _, n in PASSES] for d in designs}
    dive = {d: [mostly_fell(full, n, None) for _, full, n, _ in runs[d]] for d in designs}
    best10 = max(designs, key=f10.get)
    best = [max(designs, key=lambda d: runs[d][i][0]) for i in range(len(PASSES))]

    def label(d: str) -> str:
        return d + "".join(f" (= {o.removeprefix('sampled-')})" for o in same[d][1:])

    def pass_cell(d: str, i: int) -> str:
        f, full, _, median = runs[d][i]
        cell = f"{num(f, 4)}; {full}; {_length(median)}"
        if dive[d][i]:
            return cell + " (dive)"
        return f"**{cell}**" if d == best[i] else cell

    def own(d: str) -> list[str]:
        cell = f"**{num(f10[d], 3)}**" if d == best10 else num(f10[d], 3)
        return [label(d), bodies[d][1], f"{cell} ± {num(spread[d], 3)}",
                *(pass_cell(d, i) for i in range(len(PASSES)))]  # fmt: skip

    def group(ds: list[str]) -> list[str]:
        cells = []
        for i in range(len(PASSES)):
            fs = [runs[d][i][0] for d in ds]
            dives = [d.removeprefix("sampled-") for d in ds if dive[d][i]]
            cells.append(f"{num(min(fs), 4)} … {num(max(fs), 4)}; "
                         + (f"dive: {', '.join(dives)}" if dives else "none dives"))  # fmt: skip
        names = "sampled-" + ", ".join(label(d).removeprefix("sampled-") for d in ds)
        return [names, "mixed (see the panel)", ", ".join(num(f10[d], 3) for d in ds), *cells]

    by10 = sorted(designs, key=lambda d: -f10[d])
    high = [d for d in by10 if f10[d] >= OWN_ROW_PAPER]
    low = [d for d in by10 if f10[d] <= -OWN_ROW_PAPER]
    lifted = sorted((d for d in by10 if d not in high + low
                     and max(r[0] for r in runs[d]) >= OWN_ROW_PASS),
                    key=lambda d: -max(r[0] for r in runs[d]))  # fmt: skip
    rest = [d for d in by10 if d not in high + low + lifted]
    rows = [own(d) for d in high + lifted]
    rows += [
        group(g) for g in ([d for d in rest if f10[d] >= 0], [d for d in rest if f10[d] < 0]) if g
    ]
    rows += [own(d) for d in low]
    header = ("design", "body", "10 slots, no lengths", *(c for c, _ in PASSES))
    return generated_by(COMMAND, [BATCH32, *(n for _, n in PASSES)]) + table(header, rows)


TABLES = {"fast": fast, "sampled": sampled}


def blocks() -> list[Block]:
    """Every table, between its `<!-- panel-NAME:begin/end -->` markers."""
    return marked("panel", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
