"""The per-generation tables of docs/results.md that are built from stored run databases.

Three runs are kept as SQLite databases in `benchmarks/results/` (`RUNS`); each table here
reads one or two of them through the project's own read path (`robomorph.shared.report.load`, as
`robomorph report` does) and nothing else:

- `paper-eq2`: the `paper`-budget evolution of 2026-12-13 on an H200, scored by eq. 2;
- `paper-episode`: the same run of 2026-12-21 scored per episode, beside the first run
  rescored per episode from its stored rollouts (speed × length / episode length);
- `frozen-draws3`: the four-episode MPPI run on frozen with `--elite-draws 3`.

    python benchmarks/run_tables.py                          # every table, on stdout
    python benchmarks/run_tables.py --write docs/results.md  # each between its markers

A database is copied to a temporary folder before it is opened, so reading it leaves the
committed file (and its folder) untouched. tests/benchmarks checks that the tables in
docs/results.md are this script's output.
"""

from __future__ import annotations

import math
import shutil
import statistics
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.tables import (  # noqa: E402
    PAPER_STEPS,
    Block,
    TableError,
    cli,
    generated_by,
    read_json,
    table,
)
from benchmarks.tables import num as _f  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/run_tables.py --write docs/results.md"

# name -> the run database it reads
RUNS = {
    "paper-eq2": "2026-12-13-evolution-paper-flat-seed0-h200.db",
    "paper-episode": "2026-12-21-evolution-paper-flat-seed0-episode-h200.db",
    "frozen-draws3": "2026-12-23-mpc-evolution-frozen-episode4-draws3-cpu.db",
    "mpc-servo-flat": "2026-12-24-mpc-evolution-flat-servo-smoke-cpu.db",
    "mpc-servo-frozen": "2026-12-24-mpc-evolution-frozen-servo-smoke-cpu.db",
    "mpc-servo-ridged": "2026-12-24-mpc-evolution-ridged-servo-smoke-cpu.db",
}
MPC_SERVO = ("mpc-servo-flat", "mpc-servo-frozen", "mpc-servo-ridged")
# The `paper`-budget MPPI episodes of the servo runs' best designs, and of RoboGrammar's
# designs at the same settings (the default: 128 samples, plans that fall get no weight).
PAPER_CHECK = "2026-12-24-mpc-servo-winners-paper-cpu.json"
PAPER_ROBOGRAMMAR = ("2026-12-23-mppi-samples128-paper-cpu.json",)
# ... and again at the `paper` MPPI default since 2026-12-24 (256 samples, 25 Hz plans)
PAPER_CHECK_NOW = "2026-12-24-mpc-servo-winners-paper-default-cpu.json"
PAPER_ROBOGRAMMAR_NOW = (
    "2026-12-24-mppi-samples256-hold-ridged-gap-paper-cpu.json",
    "2026-12-24-mppi-samples256-hold-flat-frozen-paper-cpu.json",
)


def markers(name: str) -> tuple[str, str]:
    return f"<!-- run-table-{name}:begin -->", f"<!-- run-table-{name}:end -->"


def load_runs(name: str) -> dict:
    """Every run in `RUNS[name]`, oldest first: the records `robomorph report` reads
    (`robomorph.shared.report.load.Records`: runs, designs, evaluations, rechecks), per design row
    the stored result of its finished evaluation, and per generation number its stored
    statistics (`robomorph.shared.evolution.metrics.GenerationStats`' fields; for one-run files)."""
    from sqlalchemy import select

    from robomorph.shared.db.engine import make_engine, make_session_factory, sqlite_url
    from robomorph.shared.db.models import Evaluation, Generation, Run
    from robomorph.shared.report.load import load_records

    path = RESULTS / RUNS[name]
    if not path.is_file():
        raise TableError(f"{path}: no such run database")
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        shutil.copy(path, copy)
        engine = make_engine(sqlite_url(copy))
        try:
            with make_session_factory(engine)() as s:
                ids = s.scalars(select(Run.id).order_by(Run.created_at)).all()
                if not ids:
                    raise TableError(f"{path}: holds no run")
                records = load_records(s, ids)
                stats = {
                    number: st or {}
                    for number, st in s.execute(select(Generation.number, Generation.stats))
                }
                results = {
                    row: result or {}
                    for row, result in s.execute(
                        select(Evaluation.design_row, Evaluation.result).where(
                            Evaluation.status == "done"
                        )
                    )
                }
        finally:
            engine.dispose()
    return {"records": records, "results": results, "stats": stats}


def load_run(name: str) -> dict:
    """The one run in `RUNS[name]` (`load_runs`): its record (`robomorph.shared.report.data.RunRecord`),
    its design records, its finished evaluations' results and its generations' statistics."""
    data = load_runs(name)
    records = data["records"]
    if len(records.runs) != 1:
        raise TableError(f"{RESULTS / RUNS[name]}: holds {len(records.runs)} runs, not one")
    return {"run": records.runs[0], "designs": records.designs, **data}


def _n(x: int) -> str:
    return f"{x:,}"


def source_line(*names: str) -> str:
    """The line each generated block starts with: what wrote it, from which databases."""
    return generated_by(COMMAND, [RUNS[n] for n in names])


def _evaluated(designs, generation: int) -> list:
    return [d for d in designs if d.generation == generation and d.status == "evaluated"]


def _done(run) -> list:
    return [g for g in run.generations if g.status == "done"]


def paper_eq2() -> str:
    """Per generation: designs evaluated, best so far, mean, median (eq. 2), and the best
    of the designs whose rollouts (at least 90 %) ran the whole episode."""
    from robomorph.shared.sim.result import mostly_fell

    data = load_run("paper-eq2")
    run, designs = data["run"], data["designs"]
    lines = [
        "| generation | designs evaluated | best so far | mean | median "
        "| best of the designs whose rollouts (≥ 90 %) ran the whole 20 s |",
        "|---|---|---|---|---|---|",
    ]
    for g in _done(run):
        mine = _evaluated(designs, g.number)
        reused = sum(1 for d in designs if d.generation == g.number and d.status == "reused")
        count = f"{len(mine)}" + (f" (+{reused} repeat reused)" if reused else "")
        best = max(mine, key=lambda d: d.fitness if d.fitness is not None else -math.inf)
        so_far = _f(g.best_fitness, 3)
        if best.fitness == g.best_fitness and mostly_fell(
            best.full_rollouts, best.rollouts or 0, best.fitness_per
        ):
            so_far += f" (a fall: {best.full_rollouts} of {best.rollouts} rollouts to the end)"
        whole = [d for d in mine if d.rollouts and d.full_rollouts >= 0.9 * d.rollouts]
        top = max((d.fitness for d in whole), default=None)
        lines.append(
            f"| {g.number} | {count} | {so_far} | {_f(g.mean_fitness, 3)} | "
            f"{_f(g.median_fitness, 3)} | {_f(top, 3)} ({len(whole)} of {len(mine)} designs) |"
        )
    return source_line("paper-eq2") + "\n".join(lines) + "\n"


def per_episode(result: dict) -> float | None:
    """An eq. 2 result rescored per episode: each rollout's average reward times its length
    over the episode length (the distance over the whole episode), averaged."""
    rollouts = result.get("rollouts") or {}
    lengths, averages = rollouts.get("lengths") or [], rollouts.get("averages") or []
    episode = (result.get("config") or {}).get("episode_length")
    good = [a * n / episode for a, n in zip(averages, lengths, strict=True) if math.isfinite(a)]
    return math.fsum(good) / len(good) if good and episode else None


def _per_episode_cells(values: list[float]) -> str:
    return " / ".join(
        _f(v, 4) for v in (max(values), math.fsum(values) / len(values), statistics.median(values))
    )


def _whole(designs) -> str:
    full = sum(d.full_rollouts or 0 for d in designs)
    return f"{_n(full)} of {_n(sum(d.rollouts or 0 for d in designs))}"


def paper_episode() -> str:
    """Per generation, both `paper` evolutions in one score, per episode: the 2026-12-21
    run's own figures and the 2026-12-13 run's rescored from its stored rollouts."""
    new, old = load_run("paper-episode"), load_run("paper-eq2")
    lines = [
        "| generation | per-episode run: max / mean / median | rollouts to the end "
        "| eq. 2 run, per episode: max / mean / median | rollouts to the end |",
        "|---|---|---|---|---|",
    ]
    for g in _done(new["run"]):
        mine = [d for d in new["designs"] if d.generation == g.number and d.fitness is not None]
        # the eq. 2 run's designs trained in this generation (a reused repeat has no
        # rollouts of its own), each rescored from its stored rollouts
        theirs = [
            per_episode(old["results"].get(d.row_id, {}))
            for d in _evaluated(old["designs"], g.number)
        ]
        lines.append(
            f"| {g.number} | {_per_episode_cells([d.fitness for d in mine])} "
            f"| {_whole(_evaluated(new['designs'], g.number))} "
            f"| {_per_episode_cells([v for v in theirs if v is not None])} "
            f"| {_whole(_evaluated(old['designs'], g.number))} |"
        )
    return source_line("paper-episode", "paper-eq2") + "\n".join(lines) + "\n"


def frozen_draws3() -> str:
    """Per finished generation of the `--elite-draws 3` run: new designs evaluated,
    re-measures of Q's members, repeats reused, Q's best mean so far, and the
    generation's spread."""
    data = load_run("frozen-draws3")
    run = data["run"]
    lines = [
        "| generation | new designs evaluated | re-measures of Q | repeats reused "
        "| best so far (Q's mean) | generation's best / mean / median |",
        "|---|---|---|---|---|---|",
    ]
    for g in _done(run):
        st = data["stats"][g.number]
        told, remeasured = st.get("evaluated", 0), st.get("remeasured", 0)
        spread = " / ".join(_f(x, 4) for x in (g.max_fitness, g.mean_fitness, g.median_fitness))
        lines.append(
            f"| {g.number} | {told - remeasured} | {remeasured} | {st.get('reused', 0)} "
            f"| {_f(g.best_fitness, 4)} | {spread} |"
        )
    left = [g.number for g in run.generations if g.status != "done"]
    tail = (
        f"\nGeneration {left[0]} is unfinished: the run stopped there (its status is still "
        f"`{run.status}`, so `robomorph run --resume {run.short}` goes on with it).\n"
        if left
        else ""
    )
    return source_line("frozen-draws3") + "\n".join(lines) + "\n" + tail


def _interval(mean: float | None, low: float | None, high: float | None, n: int) -> str:
    if mean is None:
        return "—"
    half = "" if low is None or high is None else f" ± {_f((high - low) / 2, 3)}"
    return f"{_f(mean, 3)}{half} ({n})"


def _paper_cell(episodes: list[tuple[float, int]]) -> str:
    """Mean ± interval (n) of (fitness, episode length) pairs, and how many ran whole."""
    from robomorph.shared.evolution.metrics import mean_confidence_interval

    if not episodes:
        return "—"
    values = [f for f, _ in episodes]
    whole = sum(length >= PAPER_STEPS for _, length in episodes)
    return f"{_interval(*mean_confidence_interval(values), len(values))}, {whole} whole"


def _shortest(lengths: dict) -> int:
    """The shortest rollout of a `gpu_design.py` result's `lengths` (one episode a seed:
    older files list `each`, newer ones give the median of their one rollout)."""
    if "each" in lengths:
        return min(lengths["each"])
    if lengths["rollouts"] != 1:
        raise TableError(f"{lengths['rollouts']} rollouts with no lengths listed, not one")
    return int(lengths["median_length"])


def _paper_episodes(check: str, robogrammar: tuple[str, ...]) -> tuple[dict, dict]:
    """(terrain, design id) -> our designs' (fitness, length) `paper` episodes, and
    terrain -> RoboGrammar's, from a winners check file and `gpu_design.py` batch files."""
    paper = read_json(RESULTS / check, "a paper-budget MPPI check")
    ours = {
        (d["terrain"], d["design_id"]): [
            (r["fitness"], min(r["rollouts"]["lengths"])) for r in d["results"]
        ]
        for d in paper["designs"]
    }
    theirs: dict[str, list] = {}
    for name in robogrammar:
        for r in read_json(RESULTS / name, "a gpu_design.py batch file")["results"]:
            if r["design"].startswith("robogrammar-") and r["status"] == "ok":
                terrain = r["design"].removeprefix("robogrammar-")
                theirs.setdefault(terrain, []).append((r["fitness"], _shortest(r["lengths"])))
    return ours, theirs


def mpc_servo() -> str:
    """Per terrain and run of the servo MPPI evolutions: the search's best so far per
    generation, its best design by the mean of `robomorph recheck`'s 8 fresh seeds beside
    RoboGrammar's design on the same seeds (both from the database's rechecks, as
    `robomorph report`'s versus figure), and both at the `paper` budget (3 seeds)."""
    from robomorph.shared.report.data import versus_table

    ours_then, theirs_then = _paper_episodes(PAPER_CHECK, PAPER_ROBOGRAMMAR)
    ours_now, theirs_now = _paper_episodes(PAPER_CHECK_NOW, PAPER_ROBOGRAMMAR_NOW)
    rows = []
    for name in MPC_SERVO:
        records = load_runs(name)["records"]
        terrain = records.runs[0].terrain
        versus = versus_table(records.runs, records.rechecks).records()
        files = [v for v in versus if v.get("role") == "file"]
        if len(files) != 1:
            raise TableError(f"{RUNS[name]}: {len(files)} file designs rechecked, not one")
        theirs = files[0]
        for run in records.runs:
            best = [v for v in versus if v.get("role") == "best" and run.id in v["runs"]]
            if len(best) != 1:
                raise TableError(f"{RUNS[name]}: run {run.short} has no rechecked best design")
            ours = best[0]
            curve = " → ".join(_f(x, 3) for x in run.best_curve())
            rows.append([
                terrain, f"{run.seed} (`{run.short}`)", curve, f"`{ours['design_id']}`",
                _interval(ours["mean_fitness"], ours["ci_low"], ours["ci_high"], ours["n"]),
                _interval(theirs["mean_fitness"], theirs["ci_low"], theirs["ci_high"],
                          theirs["n"]),
                _paper_cell(ours_then.get((terrain, ours["design_id"]), [])),
                _paper_cell(theirs_then.get(terrain, [])),
                _paper_cell(ours_now.get((terrain, ours["design_id"]), [])),
                _paper_cell(theirs_now.get(terrain, [])),
            ])  # fmt: skip
    header = (
        "terrain", "run seed", "best so far, generations 1 → 8 (search)", "its best design",
        "recheck, 8 fresh seeds (smoke)", "RoboGrammar's, same seeds",
        "`paper` budget, seeds 0–2 (128 samples, 16.7 Hz)", "RoboGrammar's, same",
        "`paper` default since 2026-12-24 (256 samples, 25 Hz)", "RoboGrammar's, same",
    )  # fmt: skip
    return (
        generated_by(
            COMMAND,
            [
                *(RUNS[n] for n in MPC_SERVO),
                PAPER_CHECK,
                *PAPER_ROBOGRAMMAR,
                PAPER_CHECK_NOW,
                *PAPER_ROBOGRAMMAR_NOW,
            ],
        )  # fmt: skip
        + table(header, rows)
    )


TABLES: dict[str, Callable[[], str]] = {
    "paper-eq2": paper_eq2,
    "paper-episode": paper_episode,
    "frozen-draws3": frozen_draws3,
    "mpc-servo": mpc_servo,
}


def blocks() -> list[Block]:
    """Every table with its markers."""
    return [Block(build(), *markers(name)) for name, build in TABLES.items()]


if __name__ == "__main__":
    cli(__doc__, blocks)
