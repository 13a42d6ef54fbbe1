"""The joint-actuation table of docs/results.md, built from its data files.

RoboGrammar's four designs, each on its own terrain, under each controller, actuation and
set of learning settings measured: the trainings' (or MPPI episodes') mean fitness per
episode with its 95 % interval (Student's t over the seeds), every value, and how many
evaluation rollouts ran the whole episode.

    python benchmarks/actuation_table.py                          # the table, on stdout
    python benchmarks/actuation_table.py --write docs/results.md  # between its markers

`--write` also writes the headline table (design × controller × actuation, `HEADLINE`)
between its own markers at the top of the file.

Each source is one or more results files under `benchmarks/results/` (`SOURCES` says
what each measured; a row of several files pools their seeds): a `benchmarks/gpu_design.py`
batch file (SAC on a GPU), a file of the same shape written from `robomorph evaluate`
results (MPPI on a CPU), or a `benchmarks/batched.py --copies` file (one design's seeds
trained in one batch). `FILE#N` takes only the
jobs of the file's `--variant` number N (from 0), for a file that measured several;
`FILE@gap+ridged` only those of RoboGrammar's gap and ridged designs.

`--write` also writes the sampled-designs table (`SAMPLED`: freshly sampled designs, each
trained once under each of the files' variants) between its markers. tests/benchmarks
checks that the tables in docs/results.md are this script's output.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.sweep import write_marked  # noqa: E402
from benchmarks.tables import Block, TableError, cli  # noqa: E402
from robomorph.shared.evolution.metrics import mean_confidence_interval  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
BEGIN, END = "<!-- actuation-table:begin -->", "<!-- actuation-table:end -->"
HEAD_BEGIN, HEAD_END = "<!-- actuation-headline:begin -->", "<!-- actuation-headline:end -->"
SHARE_BEGIN, SHARE_END = "<!-- sampled-share:begin -->", "<!-- sampled-share:end -->"
MOVES = 0.05  # m/s per episode: the sampled-designs table counts the designs at or above it
WHOLE = 0.9  # ... and of those, the ones with at least this share of rollouts run to the end
DESIGNS = ("flat", "gap", "ridged", "frozen")  # robogrammar-NAME, on terrain NAME

# (file or files, controller, actuation, settings): what each measured, in table order.
SOURCES = (
    ("2026-12-23-actuation-torque-mppi-paper-cpu.json", "MPPI", "torque", "—"),
    ("2026-12-23-actuation-position-mppi-paper-cpu.json", "MPPI", "position", "kp 5, kv 0.2, ±1 rad"),
    ("2026-12-23-actuation-position-avoid-falls-mppi-paper-cpu.json", "MPPI", "position",
     "as above + plans that fall get no weight (64 samples a replan)"),
    ("2026-12-23-mppi-samples128-paper-cpu.json", "MPPI", "position",
     "as above + 128 samples a replan (the default until 2026-12-24)"),
    ("2026-12-23-mppi-samples256-paper-cpu.json", "MPPI", "position",
     "as the 128-sample row, 256 samples a replan"),
    ("2026-12-23-mppi-ridged-horizon-range-paper-cpu.json#0", "MPPI", "position",
     "as the 128-sample row, a 24-step horizon (ridged)"),
    ("2026-12-23-mppi-ridged-horizon-range-paper-cpu.json#1", "MPPI", "position",
     "as the 128-sample row, servo range ±1.5 rad (ridged)"),
    ("2026-12-24-mppi-ridged-kp-paper-cpu.json#0", "MPPI", "position",
     "as the 128-sample row, servo kp 10 (ridged)"),
    ("2026-12-24-mppi-ridged-kp-paper-cpu.json#1", "MPPI", "position",
     "as the 128-sample row, servo kp 2.5 (ridged)"),
    ("2026-12-24-mppi-ridged-kappa-paper-cpu.json#0", "MPPI", "position",
     "as the 128-sample row, kappa 0.2 (1 by default; ridged)"),
    ("2026-12-24-mppi-ridged-kappa-paper-cpu.json#1", "MPPI", "position",
     "as the 128-sample row, kappa 5 (ridged)"),
    ("2026-12-24-mppi-ridged-noise-paper-cpu.json#0", "MPPI", "position",
     "as the 128-sample row, warm-start noise 0.5 (0.25 by default; ridged)"),
    ("2026-12-24-mppi-ridged-noise-paper-cpu.json#1", "MPPI", "position",
     "as the 128-sample row, warm-start noise 0.125 (ridged)"),
    (("2026-12-24-mppi-ridged-hold-paper-cpu.json",
      "2026-12-24-mppi-hold-flat-gap-frozen-paper-cpu.json"), "MPPI", "position",
     "as the 128-sample row, 25 Hz plans: inputs held 2 control steps, horizon 24"),
    (("2026-12-24-mppi-samples256-hold-ridged-gap-paper-cpu.json@gap",
      "2026-12-24-mppi-default-gap-seeds345-paper-cpu.json"), "MPPI", "position",
     "as the default below, the health rule measured from z = 0 (before 2026-12-24: "
     "gap's last platform, from x = 9.8 m, read as a fall; gap seeds 0–5)"),
    (("2026-12-24-mppi-samples256-hold-ridged-gap-paper-cpu.json@ridged",
      "2026-12-24-mppi-samples256-hold-flat-frozen-paper-cpu.json",
      "2026-12-24-mppi-gap-ground-fix-paper-cpu.json"), "MPPI", "position",
     "**256 samples a replan and 25 Hz plans (the `paper` default; gap: seeds 0–2, the "
     "health rule above the ground under the head)**"),
    ("2026-12-24-mppi-gap-horizon32-paper-cpu.json", "MPPI", "position",
     "as the default, a 32-step horizon (1.28 s ahead, 0.96 by default; gap; the health "
     "rule from z = 0)"),
    ("2026-12-23-actuation-position-sac-paper-h200.json", "SAC", "position",
     "lr 3e-4, γ 0.99, reward ×10"),
    ("2026-12-23-actuation-position-alive-sac-paper-h200.json", "SAC", "position",
     "as above + alive bonus 0.1"),
    (("2026-12-23-actuation-position-lr-discount-scaling-sac-paper-h200.json",
      "2026-12-23-actuation-default-seeds23-sac-paper-h100.json",
      "2026-12-23-actuation-default-seeds45-sac-paper-h100.json",
      "2026-12-23-actuation-default-seeds67-sac-paper-h100.json"), "SAC", "position",
     "**lr 6e-4, γ 0.997, reward ×30 (default; last policy scored)**"),
    ("2026-12-23-actuation-lr3e-4-seeds2367-sac-paper-h100.json", "SAC", "position",
     "lr 3e-4, γ 0.997, reward ×30 (flat, ridged; seeds 2, 3, 6, 7)"),
    (("2026-12-23-keep-policy-best-flat-sac-paper-h200.json",
      "2026-12-23-keep-policy-best-seeds1213-sac-paper-h100.json",
      "2026-12-23-keep-policy-best-seeds1415-sac-paper-h100.json",
      "2026-12-24-default-gap-ridged-frozen-seeds1618-sac-paper-h200.json",
      "2026-12-24-default-gap-ridged-frozen-seeds1819-sac-paper-h100.json"), "SAC", "position",
     "**default settings, best policy scored (the default; seeds 8–15 flat, 12–19 the "
     "others)**"),
    (("2026-12-23-updates32-gap-ridged-seeds1213-sac-paper-h100.json",
      "2026-12-23-updates32-gap-ridged-seeds1415-sac-paper-h100.json"), "SAC", "position",
     "as the default + 32 gradient updates per step (gap, ridged; seeds 12–15)"),
    ("2026-12-23-batch512-gap-ridged-seeds1213-sac-paper-h100.json", "SAC", "position",
     "as the default + batch 512 (gap, ridged; seeds 12–13)"),
    (("2026-12-24-batched-copies-gap-terrain-scan-paper-h100.json",
      "2026-12-24-batched-copies-ridged-terrain-scan-paper-h100.json"), "SAC", "position",
     "as the default + the terrain's height at 12 points 0.5 m behind the head to 0.6 m "
     "ahead in the observation (gap, ridged; seeds 12–19 in one batch)"),
    (("2026-12-24-batched-copies-gap-control-25hz-paper-h100.json",
      "2026-12-24-batched-copies-ridged-control-25hz-paper-h100.json",
      "2026-12-24-batched-copies-frozen-control-25hz-paper-h100.json"), "SAC", "position",
     "as the default at 25 Hz control (8 physics steps a step, 500-step episodes of 20 s; "
     "gap, ridged, frozen; seeds 12–19 in one batch)"),
    ("2026-12-24-batched-copies-frozen-clock-paper-h100.json", "SAC", "position",
     "as the default + sin and cos of a 1 Hz and a 2 Hz clock in the observation "
     "(frozen; seeds 12–19 in one batch)"),
    ("2026-12-23-frozen-falls-seeds1213-sac-paper-h100.json#2", "SAC", "position",
     "as the default + fall penalty 10 (frozen; seeds 12–13)"),
    ("2026-12-23-frozen-falls-seeds1213-sac-paper-h100.json#1", "SAC", "position",
     "as the default, training episodes never end early (frozen; seeds 12–13)"),
    ("2026-12-23-frozen-falls-seeds1213-sac-paper-h100.json#3", "SAC", "position",
     "never end early + fall penalty 1 (frozen; seeds 12–13)"),
    ("2026-12-23-frozen-falls-seeds1213-sac-paper-h100.json#0", "SAC", "position",
     "never end early + fall penalty 10 (frozen; seeds 12–13)"),
)  # fmt: skip

# The sampled-designs table: `benchmarks/gpu_design.py --designs-file
# benchmarks/sampled-2027.json` files, each design trained once under each variant, and
# what each variant is (in the files' `--variant` order).
SAMPLED = (
    "2026-12-23-sampled2027-designs0-3-sac-paper-h100.json",
    "2026-12-23-sampled2027-designs4-7-sac-paper-h100.json",
    "2026-12-23-sampled2027-designs8-11-sac-paper-h100.json",
    "2026-12-23-sampled2027-designs12-13-sac-paper-h100.json",
)
SAMPLED_VARIANTS = ("default (servos)", "old default (torque motors)")


# The headline table of docs/results.md, design × controller × actuation: per controller,
# a file of the SOURCES entry of its default under servos and one under torque motors (None:
# the per-episode figure was not measured; SAC's torque trainings come from rl_tables, eq. 2).
HEADLINE = (
    ("SAC, `paper`", "2026-12-23-keep-policy-best-flat-sac-paper-h200.json", None),
    ("MPPI, `paper`", "2026-12-24-mppi-samples256-hold-ridged-gap-paper-cpu.json@ridged",
     "2026-12-23-actuation-torque-mppi-paper-cpu.json"),
)  # fmt: skip


def files(source: str | tuple[str, ...]) -> tuple[str, ...]:
    """The file names of one `SOURCES` entry."""
    return (source,) if isinstance(source, str) else tuple(source)


def file_of(name: str) -> str:
    """The file a `SOURCES` name reads (`FILE#N` or `FILE@DESIGNS` → `FILE`)."""
    return name.partition("@")[0].partition("#")[0]


def load(name: str) -> dict:
    """The ok jobs of a results file (`FILE#N`: of its variant N only; `FILE@a+b`: of
    RoboGrammar's designs a and b only) and its device."""
    name, _, designs = name.partition("@")
    file, _, variant = name.partition("#")
    path = RESULTS / file
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict) and data.get("copies"):  # batched.py --copies
            data = {**data, **_copies_as_results(data)}
        rows = [r for r in data["results"] if r.get("status") == "ok"]
        variants = data["variants"]
        fitness_per = {v.get("fitness_per") for v in variants}
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a results file ({type(e).__name__}: {e})") from e
    if fitness_per != {"episode"}:
        raise TableError(f"{path}: fitness is not per episode ({sorted(map(str, fitness_per))})")
    if variant:
        if not variant.isdigit() or int(variant) >= len(variants):
            raise TableError(f"{path}: no variant {variant!r} (it has {len(variants)})")
        rows = [r for r in rows if r.get("variant") == int(variant)]
    if designs:
        keep = {f"robogrammar-{d}" for d in designs.split("+")}
        if not keep <= {r["design"] for r in rows}:
            raise TableError(f"{path}: not every one of {sorted(keep)} is in it")
        rows = [r for r in rows if r["design"] in keep]
    return {"rows": rows, "device": data.get("device", ""), "variants": variants}


def _copies_as_results(data: dict) -> dict:
    """A `benchmarks/batched.py --copies` file's trainings as a batch file's `results`
    (lane i: seed `first_seed` + i) and `variants` (its one set of overrides)."""
    (row,) = data["rows"]  # one B
    (call,) = row["calls"]  # --repeat 1: the trainings
    results = [
        {"design": data["design"], "seed": data["first_seed"] + i, "status": "ok",
         "fitness": fitness, "lengths": {"full_length": whole, "rollouts": rollouts}}
        for i, (fitness, (whole, rollouts)) in enumerate(
            zip(call["fitness"], call["whole"], strict=True))
    ]  # fmt: skip
    return {"results": results, "variants": [data["overrides"]]}


def load_all(source: str | tuple[str, ...]) -> list[dict]:
    """Each file of one `SOURCES` entry: its rows and a link to it named by the card (or
    CPU) it ran on."""
    loaded = []
    for name in files(source):
        data = load(name)
        loaded.append({"rows": data["rows"], "link": _link(data["device"], file_of(name))})
    return loaded


def _link(device: str, file: str) -> str:
    """A link to a results file named by the card (or CPU) it ran on."""
    where = device.removeprefix("gpu:").removeprefix("NVIDIA ").split(" ")[0]
    where = "CPU" if where.lower() in ("", "cpu") else where
    return f"[{where}](../benchmarks/results/{file})"


def design_rows(rows: list[dict], design: str) -> list[dict]:
    """The rows of RoboGrammar's design `design`, by seed."""
    return sorted((r for r in rows if r["design"] == f"robogrammar-{design}"),
                  key=lambda r: r["seed"])  # fmt: skip


def cells(rows: list[dict], design: str) -> tuple[str, str, str, str]:
    """(n, mean ± 95 % interval, each value, rollouts to the end) of one design's rows."""
    mine = design_rows(rows, design)
    if not mine:
        return "0", "—", "—", "—"
    values = [float(r["fitness"]) for r in mine]
    mean, low, high = mean_confidence_interval(values)
    spread = f"{mean:.3f} ± {mean - low:.3f}" if low is not None else f"{mean:.3f}"
    full = sum(int(r["lengths"]["full_length"]) for r in mine)
    total = sum(int(r["lengths"]["rollouts"]) for r in mine)
    return str(len(values)), spread, ", ".join(f"{v:.3f}" for v in values), f"{full}/{total}"


def _has(rows: list[dict], design: str) -> bool:
    return any(r["design"] == f"robogrammar-{design}" for r in rows)


def table() -> str:
    lines = [
        "| design (terrain) | controller | joints | settings | n | mean ± 95 % interval (m/s) "
        "| each seed | rollouts to the end | where |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    loaded = [(load_all(source), *rest) for source, *rest in SOURCES]
    for design in DESIGNS:
        for parts, controller, actuation, settings in loaded:
            n, spread, each, full = cells([r for part in parts for r in part["rows"]], design)
            if n == "0":
                continue
            where = ", ".join(part["link"] for part in parts if _has(part["rows"], design))
            lines.append(
                f"| {design} | {controller} | {actuation} | {settings} | {n} | {spread} | "
                f"{each} | {full} | {where} |"
            )
    return "\n".join(lines) + "\n"


def _source_with(name: str) -> str | tuple[str, ...]:
    (source,) = (src for src, *_ in SOURCES if name in files(src))
    return source


def _torque_sac(design: str) -> tuple[str, str]:
    """RoboGrammar's design's `paper` trainings under torque motors (`rl_tables.RG_PAPER`,
    eq. 2: their rollouts' lengths were not kept, so no per-episode figure exists)."""
    from benchmarks import rl_tables

    values = rl_tables.rg_paper(design)
    mean, low, _ = mean_confidence_interval(values)
    return f"{mean:.3f} ± {mean - low:.3f} ({len(values)}), eq. 2", "not kept"


def headline() -> str:
    """RoboGrammar's designs, design × controller × actuation (`HEADLINE`): the default's
    mean ± 95 % interval (n) and rollouts run to the end, under servos and torque motors."""

    def pooled(name: str) -> list[dict]:  # the rows of every file of a SOURCES entry
        return [r for part in load_all(_source_with(name)) for r in part["rows"]]

    columns = [(title, pooled(servo), torque and pooled(torque))
               for title, servo, torque in HEADLINE]  # fmt: skip
    lines = ["| RoboGrammar's design (terrain) | controller | position servos (the default): "
             "mean ± 95 % (n) | rollouts to the end | torque motors: mean ± 95 % (n) "
             "| rollouts to the end |", "|---" * 6 + "|"]  # fmt: skip
    for design in DESIGNS:
        for title, servo, torque in columns:
            n, spread, _, whole = cells(servo, design)
            first = f"**{spread}** ({n})" if design == "flat" and title.startswith("SAC") else (
                f"{spread} ({n})")  # fmt: skip
            if torque:
                tn, tspread, _, twhole = cells(torque, design)
                other = (f"{tspread} ({tn})", twhole)
            else:
                other = _torque_sac(design)
            lines.append(f"| {design} | {title} | {first} | {whole} | {other[0]} | {other[1]} |")
    return "\n".join(lines) + "\n"


def sampled() -> str:
    """Freshly sampled designs (`SAMPLED`), one training each under each variant: every
    design's fitness and rollouts run to the end, then how many reach `MOVES` m/s."""
    parts = [load(name) for name in SAMPLED]
    variants = parts[0]["variants"]
    if len(variants) != len(SAMPLED_VARIANTS) or any(p["variants"] != variants for p in parts):
        raise TableError(f"{', '.join(SAMPLED)}: not the same {len(SAMPLED_VARIANTS)} variants")
    by = {(r["design"], r["variant"]): r for p in parts for r in p["rows"]}
    designs = sorted({d for d, _ in by}, key=lambda d: int(d.rpartition("-")[2]))
    lines = ["| design | " + " | ".join(f"{v}: m/s (rollouts to the end)" for v in SAMPLED_VARIANTS)
             + " |", "|---" * (len(SAMPLED_VARIANTS) + 1) + "|"]  # fmt: skip
    moving = [[0, 0] for _ in SAMPLED_VARIANTS]
    for d in designs:
        row = []
        for v, count in enumerate(moving):
            r = by.get((d, v))
            if r is None:
                row.append("—")
                continue
            fitness, lengths = float(r["fitness"]), r["lengths"]
            whole = int(lengths["full_length"]) / int(lengths["rollouts"])
            count[0] += fitness >= MOVES
            count[1] += fitness >= MOVES and whole >= WHOLE
            row.append(f"{fitness:.3f} ({lengths['full_length']}/{lengths['rollouts']})")
        lines.append(f"| {d} | " + " | ".join(row) + " |")
    n = len(designs)
    lines.append(
        f"| **≥ {MOVES} m/s** | "
        + " | ".join(
            f"**{a} of {n}** ({b} with ≥ {WHOLE:.0%} of rollouts whole)" for a, b in moving
        )
        + " |"
    )
    links = ", ".join(_link(p["device"], name) for p, name in zip(parts, SAMPLED, strict=True))
    return "\n".join(lines) + f"\n\nData: {links}.\n"


def write_block(path: Path, text: str, begin: str = BEGIN, end: str = END) -> None:
    """Put a table between its markers in `path` (`benchmarks.sweep.write_marked`)."""
    write_marked(path, text, begin, end, TableError)


def blocks() -> list[Block]:
    """The joint-actuation table, the headline of the defaults and the sampled designs."""
    return [Block(table(), BEGIN, END), Block(headline(), HEAD_BEGIN, HEAD_END),
            Block(sampled(), SHARE_BEGIN, SHARE_END)]  # fmt: skip


if __name__ == "__main__":
    cli(__doc__, blocks)
