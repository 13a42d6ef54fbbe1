"""The training-cost tables of docs/benchmarks.md, built from their `benchmarks/gpu_design.py`
batch files.

The "Joint actuation" section's (`TABLES`): one row a file, its slots, wall time and
GPU-seconds per design over its calls, and the range of its jobs' XLA compile and training
times. The per-call tables (`CALL_TABLES`): one row a device call, its wall time, designs
an hour and GPU-seconds per job, and its jobs' compile, training and evaluation times.

    python benchmarks/cost_tables.py                             # the tables, on stdout
    python benchmarks/cost_tables.py --write docs/benchmarks.md  # between their markers

tests/benchmarks checks that the tables in docs/benchmarks.md are this script's output.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.gpu_design import calls_results, calls_total  # noqa: E402
from benchmarks.tables import Block, TableError, cli, generated_by, table  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/cost_tables.py --write docs/benchmarks.md"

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
        ("the default, gap, ridged 16–18 and frozen 16–17 (2026-12-24, another machine, cold cache)",
         "2026-12-24-default-gap-ridged-frozen-seeds1618-sac-paper-h200.json"),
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
        ("the default, frozen 18–19, gap and ridged 19, 4 slots (2026-12-24, cold cache)",
         "2026-12-24-default-gap-ridged-frozen-seeds1819-sac-paper-h100.json"),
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


def table_of(name: str) -> str:
    lines = [
        "| settings, designs, seeds | slots | wall | GPU-s/design | XLA compile per job "
        "| train per job | data |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [row(label, file) for label, file in TABLES[name]]
    return "\n".join(lines) + "\n"


def file_calls(name: str) -> list[tuple[dict, list[dict]]]:
    """Each device call in a batch file with the jobs it ran (`gpu_design.calls_results`);
    a file whose `calls` are whole batch reports (one per call) gives each report's."""
    path = RESULTS / name
    try:
        data = json.loads(path.read_text())
        reports = data["calls"] if data["calls"] and "results" in data["calls"][0] else [data]
        return [c for report in reports for c in calls_results(report)]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, IndexError) as e:
        raise TableError(f"{path}: not a gpu_design.py batch file ({type(e).__name__}: {e})") from e
    except ValueError as e:
        raise TableError(f"{path}: {e}") from e


def _times(path: Path, jobs: list[dict], key: str) -> list[float]:
    values = [float(j[key]) for j in jobs if isinstance(j.get(key), (int, float))]
    if len(values) != len(jobs) or not values:
        raise TableError(f"{path}: a call's jobs lack {key}")
    return values


def _call_cells(path: Path, call: dict) -> list[str]:
    return [f"{float(call['wall_s']):,.1f} s", f"{float(call['designs_per_hour']):.1f}",
            f"{float(call['gpu_s_per_design']):.1f}"]  # fmt: skip


# The `fast` panel over two calls of one file: (call's jobs) per call, in order.
FAST32 = "2026-12-13-fast32-h100.json"
FAST32_JOBS = ("31 (the panel but sampled-27)", "sampled-27 + RoboGrammar's four, seeds 1 and 2")


def fast32() -> str:
    """Per call: compile min (which design) / median / max, the median training net of
    compile and evaluation; then the file's total."""
    path = RESULTS / FAST32
    calls = file_calls(FAST32)
    if len(calls) != len(FAST32_JOBS):
        raise TableError(f"{path}: {len(calls)} calls, not {len(FAST32_JOBS)}")
    rows = []
    for number, ((call, jobs), label) in enumerate(zip(calls, FAST32_JOBS, strict=True), 1):
        compile_s = _times(path, jobs, "compile_s")
        first = min(jobs, key=lambda j: j["compile_s"])["design"]
        net = [t - c for t, c in zip(_times(path, jobs, "train_s"), compile_s, strict=True)]
        wall, per_hour, gpu_s = _call_cells(path, call)
        rows.append([str(number), label, wall, per_hour, gpu_s,
                     f"{min(compile_s):.1f} ({first}) / {statistics.median(compile_s):.0f} / "
                     f"{max(compile_s):.0f} s",
                     f"{statistics.median(net):.0f} s",
                     f"{statistics.median(_times(path, jobs, 'eval_s')):.0f} s"])  # fmt: skip
    total = calls_total([call for call, _ in calls])
    rows.append(["all", str(total["jobs"]), f"{total['wall_s']:,.1f} s", "",
                 f"**{total['gpu_s_per_design']:.1f}**", "", "", ""])  # fmt: skip
    header = ["call", "jobs", "wall", "designs/h", "GPU-s/job",
              "XLA compile per job (min / median / max)", "training net of compile (median)",
              "evaluation (median)"]  # fmt: skip
    return generated_by(COMMAND, [FAST32]) + table(header, rows)


# More `paper` trainings, a row a call: (jobs, cache, file, call in the file)
PAPER_SEEDS = (
    ("ridged, gap, frozen × seeds 2, 3, 4, and ridged seed 5 (10 slots)", "empty",
     "2026-12-13-robogrammar-seeds-h100.json", 0),
    ("gap, frozen × seeds 5, 6, and ridged seed 6 (5 slots)", "call 1's",
     "2026-12-13-robogrammar-seeds-h100.json", 1),
    ("`benchmarks/evolved.json`, seeds 0 and 1 (6 slots)", "new topologies",
     "2026-12-13-evolved-h100.json", 0),
)  # fmt: skip


def paper_seeds() -> str:
    rows = []
    for number, (jobs_label, cache, name, index) in enumerate(PAPER_SEEDS, 1):
        path = RESULTS / name
        calls = file_calls(name)
        if index >= len(calls):
            raise TableError(f"{path}: no call {index + 1}")
        call, jobs = calls[index]
        rows.append([str(number), jobs_label, cache, _spread(_times(path, jobs, "compile_s")),
                     _spread(_times(path, jobs, "train_s")), *_call_cells(path, call)])  # fmt: skip
    header = ["call", "jobs", "cache", "XLA compile per job", "training incl. compile", "wall",
              "designs/h", "GPU-s/job"]  # fmt: skip
    names = list(dict.fromkeys(name for *_, name, _ in PAPER_SEEDS))
    return generated_by(COMMAND, names) + table(header, rows)


# Calls of several benchmark processes at once, a row a call: (jobs, cache) of its batch
# (the process with the most jobs); the other processes' `paper` jobs count in the call's
# GPU-seconds per job too.
RELEASE = "2026-12-13-release-fix-paper-trainings-h100.json"
RELEASE_CALLS = (
    ("10: our evolved designs (3 MPC winners × seeds 2, 3; 2 RL winners × seeds 0, 1), 10 "
     "slots, beside robogrammar-flat seed 4 (1 slot) and the release check",
     "empty (one per process; six topologies cold, 13 processes on 16 cores)"),
    ("4: the RL winners × seeds 2, 3 (4 slots)", "call 1's"),
)  # fmt: skip


def release() -> str:
    """Per call: its batch's compile and training spread, the batch's and the call's wall,
    GPU-s per job (the lowest bold) and the card's busy share."""
    path = RESULTS / RELEASE
    try:
        calls = json.loads(path.read_text())["calls"]
        if len(calls) != len(RELEASE_CALLS):
            raise ValueError(f"{len(calls)} calls, not {len(RELEASE_CALLS)}")
        figures = []
        for call in calls:
            reports = [p["report"] for p in call["processes"]]
            batch = max(reports, key=lambda r: len(r["results"]))
            figures.append({
                "jobs": batch["results"],
                "paper": sum(len(r["results"]) for r in reports if r["presets"] == ["paper"]),
                "own": float(batch["batch"]["gpu_s_per_design"]),
                "batch_wall": float(batch["batch"]["wall_s"]),
                "wall": float(call["wall_s"]),
                "busy": float(call["gpu_utilization"]["share_ge_90pct"]),
            })  # fmt: skip
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a file of calls of benchmark processes ({e})") from e
    lowest = min(f["own"] for f in figures)
    rows = []
    for number, (f, (jobs, cache)) in enumerate(zip(figures, RELEASE_CALLS, strict=True), 1):
        cost = f"**{f['own']:.1f}**" if f["own"] == lowest else f"{f['own']:.1f}"
        if f["paper"] > len(f["jobs"]):
            cost += (f" for the {len(f['jobs'])}; {f['wall'] / f['paper']:.1f} counting all "
                     f"{f['paper']} `paper` jobs over the call")  # fmt: skip
        rows.append([str(number), jobs, cache, _spread(_times(path, f["jobs"], "compile_s")),
                     _spread(_times(path, f["jobs"], "train_s")),
                     f"{f['batch_wall']:.1f} s (batch), {f['wall']:.1f} s (call)", cost,
                     f"{100 * f['busy']:.1f} %"])  # fmt: skip
    header = ["call", "jobs", "cache", "XLA compile per job", "training incl. compile", "wall",
              "GPU-s/job", "GPU ≥ 90 % busy (5 s samples)"]  # fmt: skip
    return generated_by(COMMAND, [RELEASE]) + table(header, rows)


CALL_TABLES = {"fast32": fast32, "paper-seeds": paper_seeds, "release": release}


def blocks() -> list[Block]:
    return [Block(table_of(name), *markers(name)) for name in TABLES] + [
        Block(build(), *markers(name)) for name, build in CALL_TABLES.items()
    ]


if __name__ == "__main__":
    cli(__doc__, blocks)
