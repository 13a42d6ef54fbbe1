"""The batched-training tables of docs/benchmarks.md, "Batched SAC", built from their data
files in `benchmarks/results/`:

- `copies`: RoboGrammar's four designs, each trained as B seeds in one batch
  (`benchmarks/batched.py --copies`), beside the same design's trainings one at a time
  (the joint-actuation table's default row, `benchmarks/actuation_table.py`), and what the
  batch cost;
- `generation`: one generation through the service with batch-aware GPU workers
  (`benchmarks/generation.py --batch B`): its designs, their topologies, the batches the
  worker formed (its log), cost and the card's busy share;
- `topologies`: how many topologies each generation of the project's own evolutions held
  (the run databases' `designs.topology`, the dispatcher's key), which bounds what a batch
  of one topology can hold.

    python benchmarks/batched_tables.py                             # the tables, on stdout
    python benchmarks/batched_tables.py --write docs/benchmarks.md  # between their markers

tests/benchmarks checks that the tables in docs/benchmarks.md are this script's output.
"""

from __future__ import annotations

import json
import re
import sqlite3
import statistics
import sys
import tarfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import actuation_table  # noqa: E402
from benchmarks.tables import (  # noqa: E402
    Block,
    TableError,
    cli,
    generated_by,
    marked,
    num,
    read_json,
    spread,
    table,
)

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/batched_tables.py --write docs/benchmarks.md"
DESIGNS = actuation_table.DESIGNS  # robogrammar-NAME on terrain NAME
COPIES = "2026-12-24-batched-copies-{}-paper-h200.json"
# the joint-actuation table's row of the default's trainings one at a time
ALONE = next(s for s, *_ in actuation_table.SOURCES if "2026-12-24-default-gap-ridged-frozen"
             "-seeds1618-sac-paper-h200.json" in actuation_table.files(s))  # fmt: skip
GENERATION = "2026-12-24-generation-batch8-paper-h200.json"
GENERATION_LOGS = "2026-12-24-generation-batch8-logs-paper-h200.tar.gz"
RUN_DATABASES = (
    "2026-12-24-mpc-evolution-flat-servo-smoke-cpu.db",
    "2026-12-24-mpc-evolution-ridged-servo-smoke-cpu.db",
    "2026-12-24-mpc-evolution-frozen-servo-smoke-cpu.db",
)
COPIES_WHAT = "a benchmarks/batched.py --copies file"
GENERATION_WHAT = "a benchmarks/generation.py file"
BATCH_LINE = re.compile(r"evaluations \[([0-9, ]+)\] trained as one batch")
GIB = 2**30


def _welch_p(a: list[float], b: list[float]) -> float:
    from scipy.stats import ttest_ind

    return float(ttest_ind(a, b, equal_var=False).pvalue)


def copies() -> str:
    """Per design: the batch's lanes (mean ± 95 % interval, each lane), the same design's
    trainings one at a time, Welch's p of the two, and the batch's cost: the compile
    ahead, the training call, device-seconds a design warm and with the compile."""
    rows, names = [], []
    # the trainings one at a time (the default, best policy scored)
    alone_rows = [r for f in actuation_table.load_all(ALONE) for r in f["rows"]]
    for design in DESIGNS:
        name = COPIES.format(design)
        path = RESULTS / name
        data = read_json(path, COPIES_WHAT)
        try:
            (row,) = data["rows"]
            (call,) = row["calls"]
            lanes = [float(f) for f in call["fitness"]]
            b, first, ahead = int(row["B"]), int(data["first_seed"]), row["ahead"]
            card = data["device"].removeprefix("gpu:")
            ok = data["copies"] and data["design"] == f"robogrammar-{design}"
            cost = (float(ahead["wall_s"]), float(call["wall_s"]))
            peak, estimate = int(row["peak_bytes"]), int(ahead["peak_bytes_estimate"])
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise TableError(f"{path}: not {COPIES_WHAT} ({type(e).__name__}: {e})") from e
        if not ok or len(lanes) != b:
            raise TableError(f"{path}: not {COPIES_WHAT} of robogrammar-{design}")
        alone = [float(r["fitness"]) for r in actuation_table.design_rows(alone_rows, design)]
        names.append(name)
        rows.append([
            design, card, f"{b} (seeds {first}–{first + b - 1})", spread(lanes),
            ", ".join(num(v, 3) for v in lanes), f"{spread(alone)} ({len(alone)})",
            f"{_welch_p(lanes, alone):.2f}", f"{cost[0]:.1f} s", f"{cost[1]:.1f} s",
            f"{cost[1] / b:.1f}", f"**{sum(cost) / b:.1f}**",
            f"{peak / GIB:.1f} / {estimate / GIB:.1f} GiB",
        ])  # fmt: skip
    header = ("design (terrain)", "card", "lanes", "in one batch: mean ± 95 % (m/s)",
              "each lane", "one at a time: mean ± 95 % (n)", "Welch's p", "compiled ahead",
              "training call", "device-s/design, compiled", "device-s/design, with the compile",
              "peak memory: measured / XLA's estimate")  # fmt: skip
    alone_files = [actuation_table.file_of(n) for n in actuation_table.files(ALONE)]
    return generated_by(COMMAND, names + alone_files) + table(header, rows)


def _batches(path: Path) -> list[int]:
    """The sizes of the batches the worker log inside `path` (a tarball) says it trained."""
    try:
        with tarfile.open(path) as tar:
            logs = [tar.extractfile(m).read().decode() for m in tar.getmembers()
                    if m.isfile() and m.name.endswith("gpu0.log")]  # fmt: skip
    except (OSError, tarfile.TarError) as e:
        raise TableError(f"{path}: not a tarball of worker logs ({e})") from e
    if not logs:
        raise TableError(f"{path}: holds no gpu0.log")
    return [len(m.group(1).split(",")) for log in logs for m in BATCH_LINE.finditer(log)]


def _topologies(texts: list[str], terrain: str) -> Counter:
    from robomorph.shared.compiler.topology import design_topology
    from robomorph.shared.design import parse_design

    return Counter(design_topology(parse_design(t), terrain) for t in texts)


def generation() -> str:
    """The generation's designs (distinct, reused), their topologies (the dispatcher's key,
    recomputed from the designs' texts), the batches its worker trained, the evaluations
    finished in the call, its cost and the card's busy share after the first minute."""
    path = RESULTS / GENERATION
    data = read_json(path, GENERATION_WHAT)
    try:
        (row,) = data["rows"]
        designs = row["design_list"]
        distinct = [d["text"] for d in designs if d["status"] != "reused"]
        reused = sum(d["status"] == "reused" for d in designs)
        finished = sum(d["status"] == "evaluated" for d in designs)
        (card,) = data["card_names"]
        (busy,) = row["gpu_utilization"]["cards"].values()
        cells = [
            card, f"{row['slots']}; `{' '.join(row['worker_options'])}`",
            f"{len(designs)} ({len(distinct)} distinct, {reused} reused)",
        ]  # fmt: skip
        cost = [f"{finished} in {float(row['wall_s']):.0f} s", f"{row['designs_per_hour']:.1f}",
                f"**{row['gpu_s_per_design']:.1f}**",
                f"{busy['share_busy_after_skip']:.0%} of samples (mean {busy['mean_pct_after_skip']:.0f} %)"]  # fmt: skip
        terrain = data["args"]["terrain"]
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise TableError(f"{path}: not {GENERATION_WHAT} ({type(e).__name__}: {e})") from e
    groups = _topologies(distinct, terrain)
    batches = Counter(_batches(RESULTS / GENERATION_LOGS))
    sizes = ", ".join(f"{n} × {b}" for b, n in sorted(batches.items(), reverse=True))
    largest = ", ".join(str(n) for _, n in groups.most_common(3))
    rows = [[*cells, f"{len(groups)} (largest {largest})", sizes or "—", *cost]]
    header = ("card", "slots; worker options", "designs", "topologies of the distinct ones",
              "batches of 2 or more trained (count × size)", "evaluations finished",
              "designs/h", "GPU-s/design", "card ≥ 85 % busy after the first minute")  # fmt: skip
    return generated_by(COMMAND, [GENERATION, GENERATION_LOGS]) + table(header, rows)


def topologies() -> str:
    """Per run of each database, per generation: distinct designs / topologies / largest
    group (reused designs are not evaluated again, so they are left out)."""
    rows, generations = [], 0
    for name in RUN_DATABASES:
        path = RESULTS / name
        if not path.is_file():
            raise TableError(f"{path}: no such run database")
        try:
            with sqlite3.connect(f"file:{path}?immutable=1", uri=True) as db:
                found = db.execute(
                    "select r.id, r.config, d.generation, d.topology from designs d "
                    "join runs r on r.id = d.run_id where d.reused_from is null "
                    "order by r.created_at, d.generation"
                ).fetchall()
        except sqlite3.Error as e:
            raise TableError(f"{path}: not a run database ({e})") from e
        runs: dict[str, dict[int, Counter]] = {}
        terrains: dict[str, str] = {}
        try:
            for run, config, number, key in found:
                terrains[run] = json.loads(config)["terrain"]
                runs.setdefault(run, {}).setdefault(number, Counter())[key] += 1
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise TableError(f"{path}: a run's config has no terrain ({e})") from e
        for run, by_generation in runs.items():
            cells = [f"{sum(c.values())}/{len(c)}/{max(c.values())}"
                     for _, c in sorted(by_generation.items())]  # fmt: skip
            generations = max(generations, len(cells))
            shares = [len(c) / sum(c.values()) for c in by_generation.values()]
            rows.append([terrains[run], f"`{run[:8]}`", *cells,
                         f"{statistics.fmean(shares):.0%}"])  # fmt: skip
    for r in rows:  # runs of fewer generations: empty cells
        r[2:-1] += ["—"] * (generations - len(r) + 3)
    header = ("terrain", "run", *(f"gen. {g}" for g in range(1, generations + 1)),
              "topologies per distinct design, mean")  # fmt: skip
    return generated_by(COMMAND, list(RUN_DATABASES)) + table(header, rows)


def blocks() -> list[Block]:
    """The tables, between their `<!-- batched-NAME:begin/end -->` markers."""
    return marked("batched", {"copies": copies, "generation": generation,
                              "topologies": topologies})  # fmt: skip


if __name__ == "__main__":
    cli(__doc__, blocks)
