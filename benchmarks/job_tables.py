"""The per-job tables of docs/benchmarks.md's "Cost per design" part, built from their
`benchmarks/gpu_design.py` files.

One row a job (or a pair of jobs, one per `--variant`): its XLA compile, training,
evaluation and total seconds and its fitness, as the file recorded them.

- `flat`, `throughput`: one design end to end in one process, then raw MJX stepping
  (`2026-12-12-flat-h100.json`);
- `compile-ab`: four processes at once, one per set of XLA flags, with the seconds of
  each compiled program (`2026-12-12-compile-ab-h100.json`);
- `early-stop`: `benchmarks/early_stop.py`'s report over the 10-slot batch, each stopped
  design with its place at the end and at that point (read from the batch file);
- `model-in-state`, `evaluator-ab`: A/B pairs, variant 0 / variant 1 of each design, in
  two phases (the second: designs of the first's topologies);
- `frozen-8slots`: one design's seeds through 8 slots in one cut call;
- `deterministic`: pairs of trainings of one design and seed, default flags and
  `--xla_gpu_deterministic_ops=true`, on three machines.

    python benchmarks/job_tables.py                             # the tables, on stdout
    python benchmarks/job_tables.py --write docs/benchmarks.md  # between their markers

tests/benchmarks checks that the tables in docs/benchmarks.md are this script's output.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable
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
COMMAND = "python benchmarks/job_tables.py --write docs/benchmarks.md"
BATCH = "a gpu_design.py file"


def _s(x: float) -> str:
    return f"{x:.1f} s"


def _order(name: str) -> tuple:
    """Designs in their natural order: sampled-3 before sampled-18."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def _results(data: dict, path: Path) -> list[dict]:
    try:
        results = data["results"]
        if not results or not all(isinstance(r, dict) for r in results):
            raise ValueError("no job results")
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not {BATCH} ({type(e).__name__}: {e})") from e
    return results


def _get(path: Path, job: dict, key: str) -> float:
    value = job.get(key)
    if not isinstance(value, (int, float)):
        raise TableError(f"{path}: job {job.get('design')} seed {job.get('seed')} has no {key}")
    return float(value)


# --- one design end to end (2026-12-12) ---------------------------------------------------

FLAT = "2026-12-12-flat-h100.json"


def _steps(n: int) -> str:
    exp = round(math.log10(n)) if n > 0 else 0
    return f"10^{exp}" if 10**exp == n else f"{n:,}"


def flat() -> str:
    path = RESULTS / FLAT
    data = read_json(path, BATCH)
    rows = []
    for job in _results(data, path):
        steps = (job.get("config") or {}).get("num_timesteps")
        if not isinstance(steps, int):
            raise TableError(f"{path}: job {job.get('preset')} has no config.num_timesteps")
        compile_s, train_s, eval_s, total_s = (
            _s(_get(path, job, k)) for k in ("compile_s", "train_s", "eval_s", "total_s")
        )
        rollouts = (job.get("config") or {}).get("eval_rollouts", "—")
        fit = f"{num(_get(path, job, 'fitness'), 4)} ± {num(_get(path, job, 'spread'), 4)}"
        rows.append([job.get("preset", "—"), _steps(steps), compile_s, train_s,
                     f"{eval_s} ({rollouts})", total_s, fit])  # fmt: skip
    header = ["preset", "env steps", "XLA compile", "training (incl. its compile)",
              "evaluation (its rollouts)", "total", "fitness ± std"]  # fmt: skip
    return generated_by(COMMAND, [FLAT]) + table(header, rows)


def throughput() -> str:
    path = RESULTS / FLAT
    data = read_json(path, BATCH)
    try:
        rows = [[f"{int(t['envs']):,}", f"{int(t['env_steps_per_s']):,}", _s(float(t["compile_s"]))]
                for t in data["throughput"]]  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(
            f"{path}: its throughput rows are not read ({type(e).__name__}: {e})"
        ) from e
    if not rows:
        raise TableError(f"{path}: no throughput rows")
    header = ["envs", "env steps/s (physics only)", "compile"]
    return generated_by(COMMAND, [FLAT]) + table(header, rows)


# --- compile levers (2026-12-12) ----------------------------------------------------------

COMPILE_AB = "2026-12-12-compile-ab-h100.json"
# run key in the file → its row label, in table order
FLAGS = (
    ("triton", "`--xla_gpu_triton_gemm_any=true` (what ran before)"),
    ("default", "none"),
    ("noautotune", "triton + `--xla_gpu_autotune_level=0`"),
    ("cmdbuf", "triton + `--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,"
               "CUDNN,CONDITIONAL,WHILE`"),
)  # fmt: skip
# the compiled programs shown, by the name jax gives them, with their column
PROGRAMS = (
    ("jit(_fun)", "pmapped programs (reset, prefill, training step; {n})"),
    ("jit(generate_eval_unroll)", "evaluation rollout ({n})"),
    ("jit(fitness)", "fitness rollouts ({n})"),
)


def compile_ab() -> str:
    """One row per set of flags; the lowest compile and total are bold."""
    path = RESULTS / COMPILE_AB
    runs = read_json(path, "a compile A/B file").get("runs")
    if not isinstance(runs, dict) or set(runs) != {key for key, _ in FLAGS}:
        raise TableError(f"{path}: its runs are not {[key for key, _ in FLAGS]}")
    jobs = {key: _results(runs[key], path)[0] for key, _ in FLAGS}
    counts: dict[str, set[int]] = {}
    for job in jobs.values():
        for program, _ in PROGRAMS:
            got = (job.get("compile_programs") or {}).get(program)
            if not got:
                raise TableError(f"{path}: a job has no compile record of {program}")
            counts.setdefault(program, set()).add(int(got["compiles"]))
    if any(len(c) > 1 for c in counts.values()):
        raise TableError(f"{path}: the runs compiled their programs a different number of times")
    low = {k: min(_get(path, j, k) for j in jobs.values()) for k in ("compile_s", "total_s")}

    def cell(job: dict, key: str) -> str:
        text = _s(_get(path, job, key))
        return f"**{text}**" if round(job[key], 1) == round(low[key], 1) else text

    rows = []
    for key, label in FLAGS:
        job = jobs[key]
        programs = [_s(float(job["compile_programs"][p]["s"])) for p, _ in PROGRAMS]
        rows.append([label, cell(job, "compile_s"), *programs, _s(_get(path, job, "train_s")),
                     _s(_get(path, job, "eval_s")), cell(job, "total_s")])  # fmt: skip
    header = ["XLA_FLAGS", "XLA compile",
              *(col.format(n=counts[p].pop()) for p, col in PROGRAMS),
              "training incl. compile", "evaluation", "total"]  # fmt: skip
    return generated_by(COMMAND, [COMPILE_AB]) + table(header, rows)


# --- stopping early (2026-12-12) ----------------------------------------------------------

EARLY_STOP = "2026-12-12-early-stop-h100.json"
EARLY_BATCH = "2026-12-12-batch32-h100.json"  # the batch the report was made from ...
EARLY_CALLS = 3  # ... when it held its first three calls (2026-12-12; call 4 came a day later)


def _percent(x: float) -> str:
    return f"{100 * x:.0f} %"


def _ordinal(n: int) -> str:
    tail = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{tail}"


def _early_jobs(report: dict, path: Path) -> list[dict]:
    """The batch's jobs the report was made from (`EARLY_CALLS`), checked against it: the
    same analysis over them gives the report's points."""
    from benchmarks.early_stop import analyse, unique_jobs

    batch = RESULTS / EARLY_BATCH
    data = read_json(batch, BATCH)
    try:
        first = sum(int(c["jobs"]) for c in data["calls"][:EARLY_CALLS])
        jobs = unique_jobs(_results(data, batch)[:first])  # results are appended call by call
        again = analyse(jobs, float(report["keep"]), int(report["top"]))
    except (KeyError, TypeError, ValueError, SystemExit) as e:
        raise TableError(f"{batch}: its training curves are not read ({e})") from e
    if {k: again[k] for k in ("designs", "top_designs", "points")} != {
        k: report.get(k) for k in ("designs", "top_designs", "points")
    }:
        raise TableError(f"{path}: not what early_stop.py makes of {EARLY_BATCH}'s first "
                         f"{EARLY_CALLS} calls")  # fmt: skip
    return jobs


def early_stop() -> str:
    """Per curve point of the report: Spearman's ρ, the final top designs the rule stops
    (each with its place at the end and, from the batch's curves, at that point), and the
    training steps saved."""
    path = RESULTS / EARLY_STOP
    report = read_json(path, "an early_stop.py report")
    jobs = _early_jobs(report, path)
    top, n = report["top_designs"], len(jobs)
    rows = []
    for i, point in enumerate(report["points"]):
        returns = sorted(jobs, key=lambda j: -j["training_curve"][i][1])
        places = {job["design"]: place for place, job in enumerate(returns, 1)}
        stopped = [f"{d} ({_ordinal(top.index(d) + 1)} best at the end, {_ordinal(places[d])} "
                   f"of {n} here)" for d in point["top_stopped"]]  # fmt: skip
        rows.append([f"{point['env_steps']:,}", f"{point['spearman']:.2f}",
                     ", ".join(stopped) or "none", _percent(point["steps_saved"])])  # fmt: skip
    keep = "half" if report["keep"] == 0.5 else _percent(report["keep"])
    header = ["stop at env step", "Spearman ρ (return there vs final fitness)",
              f"final top-{len(top)} stopped by keeping the best {keep}",
              "training steps saved"]  # fmt: skip
    return generated_by(COMMAND, [EARLY_STOP, EARLY_BATCH]) + table(header, rows)


# --- A/B pairs of variants, two phases (2026-12-13) ---------------------------------------

MODEL_IN_STATE = "2026-12-13-model-in-state-h100.json"  # {"phase1": batch, "phase2": batch}
EVALUATOR_AB = "2026-12-13-evaluator-ab-h100.json"  # {"calls": [batch, batch]}


def _phases(name: str) -> list[list[dict]]:
    path = RESULTS / name
    data = read_json(path, "an A/B file of gpu_design.py batches")
    phases = data.get("calls") or [data[k] for k in sorted(data) if k.startswith("phase")]
    if not phases:
        raise TableError(f"{path}: no phases (`phaseN` or `calls`)")
    return [_results(p, path) if isinstance(p, dict) else [] for p in phases]


def _pair(path: Path, a: dict, b: dict, key: str, bold: bool = False) -> str:
    second = f"{_get(path, b, key):.1f} s"
    return f"{_get(path, a, key):.1f} / " + (f"**{second}**" if bold else second)


def ab(name: str, header: list[str]) -> str:
    """Per phase and design: variant 0 / variant 1. In the later phases (designs whose
    topology the first phase compiled) variant 1's compile and job total are bold."""
    path = RESULTS / name
    rows = []
    for number, results in enumerate(_phases(name), 1):
        for design in sorted({r["design"] for r in results}, key=_order):
            pair = sorted((r for r in results if r["design"] == design), key=lambda r: r["variant"])
            if [r["variant"] for r in pair] != [0, 1]:
                raise TableError(f"{path}: {design} in phase {number} is not one job per variant")
            a, b = pair
            later = number > 1
            fa, fb = _get(path, a, "fitness"), _get(path, b, "fitness")
            fit = f"{num(fa, 4)} / {num(fb, 4)}" + (" (identical)" if fa == fb else "")
            rows.append([str(number), design, _pair(path, a, b, "compile_s", later),
                         _pair(path, a, b, "train_s"), _pair(path, a, b, "eval_s"),
                         _pair(path, a, b, "total_s", later), fit])  # fmt: skip
    return generated_by(COMMAND, [name]) + table(header, rows)


def model_in_state() -> str:
    return ab(MODEL_IN_STATE, ["phase", "design", "XLA compile, default / `model_in_state`",
              "training incl. compile", "evaluation (32 rollouts, incl. its compile)",
              "job total", "fitness"])  # fmt: skip


def evaluator_ab() -> str:
    return ab(EVALUATOR_AB, ["phase", "design", "XLA compile, off / default",
              "training incl. compile", "evaluation (32 rollouts)", "job total",
              "fitness"])  # fmt: skip


# --- one design's seeds through 8 slots (2026-12-23) --------------------------------------

FROZEN_8 = "2026-12-23-frozen-8slots-h100.json"


def frozen_8slots() -> str:
    """Each finished seed, then the seeds the call's end left unfinished."""
    path = RESULTS / FROZEN_8
    data = read_json(path, BATCH)
    results = _results(data, path)
    try:
        seeds, calls = [int(s) for s in data["seeds"]], data["calls"]
        wall = sum(float(c["wall_s"]) for c in calls)
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not {BATCH} ({type(e).__name__}: {e})") from e
    rows = []
    for job in sorted(results, key=lambda r: r["seed"]):
        lengths = job.get("lengths") or {}
        if "full_length" not in lengths:
            raise TableError(f"{path}: seed {job['seed']} has no rollout lengths")
        rows.append([str(job["seed"]), num(_get(path, job, "fitness"), 4),
                     f"{lengths['full_length']} of {lengths['rollouts']}",
                     *(_s(_get(path, job, k)) for k in ("compile_s", "train_s", "eval_s"))])  # fmt: skip
    left = [s for s in seeds if s not in {r["seed"] for r in results}]
    if left:
        rows.append([", ".join(map(str, left)),
                     f"not finished when the call's time ran out ({wall:.1f} s)", "", "", "", ""])  # fmt: skip
    header = ["seed", "fitness", "rollouts to the end", "compile", "train (compile included)",
              "evaluation"]  # fmt: skip
    return generated_by(COMMAND, [FROZEN_8]) + table(header, rows)


# --- deterministic trainings (2026-12-21, 2026-12-22) -------------------------------------

# (row label of the first pair, file, [(design, flags label, where the batch is in the file)])
DETERMINISTIC = (
    ("H200, 2026-12-21 (both pairs at once)", "2026-12-21-deterministic-h200.json",
     (("sampled-9", "default", ("calls", 0, "base")),
      ("sampled-9", "+ deterministic ops", ("calls", 0, "det")),
      ("sampled-7", "default", ("calls", 1, "base")),
      ("sampled-7", "+ deterministic ops", ("calls", 1, "det")))),
    ("H100, 2026-12-22", "2026-12-22-deterministic-h100.json",
     (("sampled-9", "+ deterministic ops", ()),)),
    ("another H100, 2026-12-22 (pairs one after the other)",
     "2026-12-22-deterministic-cost-h100.json",
     (("sampled-9", "default", ("default",)),
      ("sampled-9", "+ deterministic ops", ("deterministic",)))),
)  # fmt: skip


def _fitness_pair(values: list[float]) -> str:
    """Two trainings' fitness; equal to every digit, it is shown once, whole and bold."""
    if len(set(values)) == 1:
        return f"**{num(values[0], 17).rstrip('0')}** both (every digit)"
    return ", ".join(num(v, 5) for v in values)


def deterministic() -> str:
    rows = []
    for label, name, batches in DETERMINISTIC:
        path = RESULTS / name
        data = read_json(path, "a deterministic-trainings file")
        for i, (design, flags, where) in enumerate(batches):
            batch = data
            try:
                for key in where:
                    batch = batch[key]
            except (KeyError, IndexError, TypeError) as e:
                raise TableError(f"{path}: no batch at {where}") from e
            jobs = _results(batch, path)
            if {j["design"] for j in jobs} != {design}:
                raise TableError(f"{path}: the batch at {where} is not {design}'s")
            full = [str((j.get("lengths") or {}).get("full_length", "—")) for j in jobs]
            rows.append([label if i == 0 else "", design, flags,
                         _fitness_pair([_get(path, j, "fitness") for j in jobs]),
                         ", ".join(full),
                         ", ".join(f"{_get(path, j, 'compile_s'):.1f}" for j in jobs) + " s",
                         ", ".join(f"{_get(path, j, 'train_s'):.1f}" for j in jobs) + " s",
                         f"[json](../benchmarks/results/{name})" if i == 0 else ""])  # fmt: skip
    header = ["card, date", "design", "XLA flags", "fitness of the two trainings",
              "rollouts to the end (of 32)", "compile per job", "train per job", "data"]  # fmt: skip
    return generated_by(COMMAND, [name for _, name, _ in DETERMINISTIC]) + table(header, rows)


TABLES: dict[str, Callable[[], str]] = {
    "flat": flat,
    "throughput": throughput,
    "compile-ab": compile_ab,
    "early-stop": early_stop,
    "model-in-state": model_in_state,
    "evaluator-ab": evaluator_ab,
    "frozen-8slots": frozen_8slots,
    "deterministic": deterministic,
}


def blocks() -> list[Block]:
    return marked("jobs", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
