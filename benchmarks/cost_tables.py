"""The training-cost tables of docs/benchmarks.md's "Joint actuation" section, built from
their `benchmarks/gpu_design.py` batch files.

One row a file: its slots, wall time and GPU-seconds per design over its calls, and the
range of its jobs' XLA compile and training times.

    python benchmarks/cost_tables.py                             # the tables, on stdout
    python benchmarks/cost_tables.py --write docs/benchmarks.md  # between their markers

tests/benchmarks checks that the tables in docs/benchmarks.md are this script's output.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.gpu_design import calls_total  # noqa: E402
from benchmarks.tables import Block, TableError, cli  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"

# table name (its markers are `<!-- cost-NAME:begin/end -->`) → (row label, data file)
TABLES: dict[str, tuple[tuple[str, str], ...]] = {
    "actuation-h200": (
        ("lr 3e-4, γ 0.99, reward ×10, four designs, 0–1 (cold compile cache)",
         "2026-12-23-actuation-position-sac-paper-h200.json"),
        ("the same + alive bonus 0.1", "2026-12-23-actuation-position-alive-sac-paper-h200.json"),
        ("lr 6e-4, γ 0.997, reward ×30 (the default since)",
         "2026-12-23-actuation-position-lr-discount-scaling-sac-paper-h200.json"),
        ("the default, best policy scored, flat, 8–11 (another machine, cold cache)",
         "2026-12-23-keep-policy-best-flat-sac-paper-h200.json"),
    ),
    "actuation-h100": (
        ("default, four designs, 2–3 (cold compile cache)",
         "2026-12-23-actuation-default-seeds23-sac-paper-h100.json"),
        ("default, four designs, 4–5", "2026-12-23-actuation-default-seeds45-sac-paper-h100.json"),
        ("default, four designs, 6–7", "2026-12-23-actuation-default-seeds67-sac-paper-h100.json"),
        ("lr 3e-4, flat and ridged, 2, 3, 6, 7",
         "2026-12-23-actuation-lr3e-4-seeds2367-sac-paper-h100.json"),
    ),
    "actuation-best-h100": (
        ("default, four designs, 12–13 (cold cache)",
         "2026-12-23-keep-policy-best-seeds1213-sac-paper-h100.json"),
        ("default, four designs, 14–15", "2026-12-23-keep-policy-best-seeds1415-sac-paper-h100.json"),
        ("32 updates per step, gap and ridged, 12–13 (new program)",
         "2026-12-23-updates32-gap-ridged-seeds1213-sac-paper-h100.json"),
        ("32 updates per step, gap and ridged, 14–15",
         "2026-12-23-updates32-gap-ridged-seeds1415-sac-paper-h100.json"),
        ("batch 512, gap and ridged, 12–13 (new program)",
         "2026-12-23-batch512-gap-ridged-seeds1213-sac-paper-h100.json"),
    ),
    "actuation-sampled-h100": (
        ("four fall variants, frozen, 12–13 (cold cache)",
         "2026-12-23-frozen-falls-seeds1213-sac-paper-h100.json"),
        ("default and old default, sampled designs 0–3, 0",
         "2026-12-23-sampled2027-designs0-3-sac-paper-h100.json"),
        ("the same, designs 4–7", "2026-12-23-sampled2027-designs4-7-sac-paper-h100.json"),
        ("the same, designs 8–11", "2026-12-23-sampled2027-designs8-11-sac-paper-h100.json"),
        ("the same, designs 12–13", "2026-12-23-sampled2027-designs12-13-sac-paper-h100.json"),
    ),
}  # fmt: skip


def markers(name: str) -> tuple[str, str]:
    return f"<!-- cost-{name}:begin -->", f"<!-- cost-{name}:end -->"


def _spread(values: list[float]) -> str:
    if not values:
        return "—"
    low, high = round(min(values)), round(max(values))
    return f"{low} s" if low == high else f"{low}–{high} s"


def row(label: str, name: str) -> str:
    """One file's row: slots, wall and GPU-s/design over its calls (`gpu_design.calls_total`),
    its jobs' compile and train spreads."""
    path = RESULTS / name
    try:
        data = json.loads(path.read_text())
        calls, results = data["calls"], data["results"]
        slots = sorted({int(c["slots"]) for c in calls})
        total = calls_total(calls)
        compile_s = [float(r["compile_s"]) for r in results if r.get("compile_s") is not None]
        train_s = [float(r["train_s"]) for r in results if r.get("train_s") is not None]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a gpu_design.py batch file ({type(e).__name__}: {e})") from e
    if not total["jobs"]:
        raise TableError(f"{path}: its calls ran no jobs")
    # the link names the file without its date (the section heading has it)
    short = re.sub(r"^\d{4}-\d\d-\d\d-", "", name).removesuffix(".json")
    return (
        f"| {label} | {', '.join(map(str, slots))} | {total['wall_s']:.1f} s | "
        f"{total['gpu_s_per_design']:.1f} | "
        f"{_spread(compile_s)} | {_spread(train_s)} | [`{short}`](../benchmarks/results/{name}) |"
    )


def table(name: str) -> str:
    lines = [
        "| settings, designs, seeds | slots | wall | GPU-s/design | XLA compile per job "
        "| train per job | data |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [row(label, file) for label, file in TABLES[name]]
    return "\n".join(lines) + "\n"


def blocks() -> list[Block]:
    return [Block(table(name), *markers(name)) for name in TABLES]


if __name__ == "__main__":
    cli(__doc__, blocks)
