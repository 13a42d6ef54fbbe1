"""The torque-era RL evolutions' tables of docs/results.md, built from their data files in
`benchmarks/results/`:

- `runs`: the three `fast` RL evolutions on a CPU, per generation;
- `retrained`: their best designs trained again on fresh seeds;
- `gpu-fast`: the short `fast` evolution through the service on one H100;
- `ridged-episode`: the 2026-12-14 per-episode RL run on ridged beside the eq. 2 one;
- `flat-episode`: the 2026-12-14 pair of flat RL runs, scored by eq. 2 and per episode.

    python benchmarks/evolution_tables.py                          # every table, on stdout
    python benchmarks/evolution_tables.py --write docs/results.md  # each between its markers

Trainings and RoboGrammar's designs' figures are read as `benchmarks/rl_tables.py` reads
them. tests/benchmarks checks that the tables in docs/results.md are this script's output.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.rl_tables import FAST32, fitness, rg_fast, rg_paper, rg_summary  # noqa: E402
from benchmarks.service_tables import EVOLUTION_FAST  # noqa: E402
from benchmarks.service_tables import _row as generation_row  # noqa: E402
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
COMMAND = "python benchmarks/evolution_tables.py --write docs/results.md"

# The `fast` RL evolutions on a CPU (population 6): ridged and frozen in one file, gap in
# another; their winners (`evolved-rl-TERRAIN`) trained again at `fast` (seeds 1, 2), at
# `paper` on the H100 (seeds 0–3) and, gap's, at `paper` on the CPU (seeds 0, 1).
RL_EVOLUTIONS = "2026-12-13-rl-evolution-cpu.json"
RL_EVOLUTION_GAP = "2026-12-13-rl-evolution-gap-cpu.json"
RL_TERRAINS = ("ridged", "frozen", "gap")
RL_POPULATION = 6
RETRAIN_FAST = "2026-12-13-rl-evolved-retrain-cpu.json"
RETRAIN_PAPER = "2026-12-13-release-fix-paper-trainings-h100.json"
RETRAIN_GAP = "2026-12-13-rl-evolved-gap-paper-cpu.json"


def rl_runs() -> dict[str, dict]:
    runs = {}  # terrain → its run: generations and best design
    for name, terrains in ((RL_EVOLUTIONS, RL_TERRAINS[:2]), (RL_EVOLUTION_GAP, RL_TERRAINS[2:])):
        path = RESULTS / name
        data = read_json(path, "a file of RL evolutions")
        for terrain in terrains:
            run = data["runs"].get(terrain) if "runs" in data else data.get("run")
            if not isinstance(run, dict) or not {"generations", "best"} <= run.keys():
                raise TableError(f"{path}: no {terrain} run with generations and a best design")
            runs[terrain] = run
    return runs


def _best_body(best: dict) -> str:
    """The best design's body and generation: "5 segments, 1 leg pair, body joints roll
    (generation 2)", "..., a crossover" where its reason says so."""
    reason = best["text"].splitlines()[1]
    body = reason.partition("parents: " if "parents: " in reason else "parent: ")[2]
    body = body.rstrip(".").replace(" body segments", " segments").replace("; ", ", ")
    cross = ", a crossover" if reason.startswith("reason: Crossover") else ""
    return f"{body} (generation {best['generation']}{cross})"


def evolutions() -> str:
    """Per terrain: each generation's max / mean (the run's best bold; a generation short
    of the population says why), the best design, RoboGrammar's design at `fast`."""
    rows = []
    for terrain, run in rl_runs().items():
        cells = []
        for g in run["generations"]:
            top = num(g["max"], 4)
            top = f"**{top}**" if g["max"] == run["best"]["fitness"] else top
            cell = f"{top} / {num(g['mean'], 4)}"
            if g["evaluated"] < RL_POPULATION:
                rest = RL_POPULATION - g["evaluated"]
                what = "repeat reused" if g["reused"] else "duplicate"
                cell += f" ({g['evaluated']} + {rest} {what})"
            cells.append(cell)
        rows.append([terrain, *cells, _best_body(run["best"]), rg_fast(terrain)])
    header = ("terrain", "generation 1 (random samples): max / mean", "generation 2",
              "generation 3", "best design", "RoboGrammar's design, `fast`, seeds 0 / 1 / 2")  # fmt: skip
    return generated_by(COMMAND, [RL_EVOLUTIONS, RL_EVOLUTION_GAP, FAST32]) + table(header, rows)


def retrained() -> str:
    """Per RL winner: `fast` (seed 0 its evolution's), `paper` (H100; gap's on the CPU)
    with mean ± std (bold above RoboGrammar's mean), beside RoboGrammar's design."""
    rows = []
    for terrain, run in rl_runs().items():
        design = f"evolved-rl-{terrain}"
        fast = [float(run["best"]["fitness"]), *fitness([RETRAIN_FAST], design, "fast")]
        if terrain == "gap":
            paper = fitness([RETRAIN_GAP], design)
            cell = "not run on the H100; CPU, seeds 0 / 1: " + " / ".join(num(f, 4) for f in paper)
        else:
            paper = fitness([RETRAIN_PAPER], design)
            cell = " / ".join(num(f, 4) for f in paper)
        mean = statistics.fmean(paper)
        summary = f"{num(mean, 3)} ± {num(statistics.stdev(paper), 3)}"
        if mean > statistics.fmean(rg_paper(terrain)):
            summary = f"**{summary}**"
        rows.append([design, " / ".join(num(f, 4) for f in fast), rg_fast(terrain), cell,
                     summary, rg_summary(terrain)])  # fmt: skip
    header = ("design", "`fast`: seed 0 (in the evolution) / 1 / 2",
              "RoboGrammar's, `fast`, seeds 0 / 1 / 2", "`paper`, H100: seeds 0 / 1 / 2 / 3",
              "mean ± std", "RoboGrammar's, `paper`: mean ± std (range), 8 trainings")  # fmt: skip
    names = [RL_EVOLUTIONS, RL_EVOLUTION_GAP, RETRAIN_FAST, RETRAIN_PAPER, RETRAIN_GAP, FAST32]
    return generated_by(COMMAND, names) + table(header, rows)


def gpu_fast() -> str:
    """Per generation of the service's `fast` evolution: designs evaluated (and repeats
    reused, of the population), best so far (the run's bold), mean and median."""
    path = RESULTS / EVOLUTION_FAST
    data = read_json(path, "a generation.py output")
    run = generation_row(path)
    rows = []
    try:
        population = int(data["args"]["population"])
        for g in run["generations"]:
            reused = population - g["evaluated"] - g["invalid"] - g["failed"]
            label = str(g["number"]) + (" (random grammar samples)" if g["number"] == 1 else "")
            best = num(g["best_fitness"], 3)
            if g["number"] == len(run["generations"]):
                best = f"**{best}**"
            rows.append([label, str(g["evaluated"]) + (f" (+{reused} repeat reused)" * (reused > 0)),
                         best, num(g["mean_fitness"], 3), num(g["median_fitness"], 3)])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not a generation.py output ({type(e).__name__}: {e})") from e
    header = ("generation", "designs evaluated", "best so far", "mean", "median")
    return generated_by(COMMAND, [EVOLUTION_FAST]) + table(header, rows)


RIDGED_EPISODE = "2026-12-14-rl-evolution-ridged-episode-cpu.json"


def ridged_episode() -> str:
    """Per generation of the per-episode ridged run: each slot's fitness (rollouts to the
    end), best / mean, the same trainings by eq. 2, and the 2026-12-13 eq. 2 run's."""
    path = RESULTS / RIDGED_EPISODE
    data = read_json(path, "a file of an RL evolution's designs")
    old = rl_runs()["ridged"]["generations"]
    rows = []
    try:
        (run,) = data["runs"].values()
        numbers = sorted({d["generation"] for d in run["designs"]})
        for number, before in zip(numbers, old, strict=True):
            mine = sorted((d for d in run["designs"] if d["generation"] == number),
                          key=lambda d: d["slot"])  # fmt: skip
            done = [d for d in mine if d["status"] == "done"]
            label = str(number)
            if len(done) < len(mine):
                label += f" ({len(done)} of {len(mine)} trained when it was stopped)"
            each = ", ".join(f"{num(d['per_episode'], 4)} ({d['full_length']})" for d in done)
            ep, eq2 = [d["per_episode"] for d in done], [d["per_rollout"] for d in done]
            rows.append([label, each, f"{num(max(ep), 4)} / {num(statistics.fmean(ep), 4)}",
                         f"{num(max(eq2), 4)} / {num(statistics.fmean(eq2), 4)}",
                         f"{num(before['max'], 4)} / {num(before['mean'], 4)}"])  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not one RL evolution's designs ({type(e).__name__}: {e})") from e
    header = ("generation", "per episode: each slot (rollouts to the end of 32)", "best / mean",
              "eq. 2, the same trainings (recomputed from lengths): best / mean",
              "the 2026-12-13 eq. 2 run: max / mean")  # fmt: skip
    return generated_by(COMMAND, [RIDGED_EPISODE, RL_EVOLUTIONS]) + table(header, rows)


FLAT_EPISODE = "2026-12-14-rl-evolution-episode-cpu.json"


def _lengths(values: list[int]) -> str:
    """Rollouts to the end, ascending, a value repeated as "32 × 3"."""
    out = []
    for v in sorted(set(values)):
        k = values.count(v)
        out.append(f"{v} × {k}" if k > 1 else str(v))
    return ", ".join(out)


def flat_episode() -> str:
    """Per generation of the two flat runs (eq. 2, per episode): max / mean of each run's
    own score over its trained designs (the run's best bold; a repeat reused said), the eq.
    2 run's designs per episode, and each run's rollouts to the end, ascending."""
    path = RESULTS / FLAT_EPISODE
    data = read_json(path, "a file of two RL evolutions' designs")
    try:
        runs = [data["runs"]["rollout"]["designs"], data["runs"]["episode"]["designs"]]
        best = [max(d["fitness"] for d in r if d["status"] == "done") for r in runs]
        rows = []
        for number in sorted({d["generation"] for d in runs[0]}):
            gens = [[d for d in r if d["generation"] == number] for r in runs]
            done = [[d for d in g if d["status"] == "done"] for g in gens]
            cells = []
            for i, key in ((0, "fitness"), (0, "per_episode"), (1, "fitness")):
                xs = [d[key] for d in done[i]]
                top = num(max(xs), 4)
                top = f"**{top}**" if key == "fitness" and max(xs) == best[i] else top
                cell = f"{top} / {num(statistics.fmean(xs), 4)}"
                if key == "fitness" and (reused := len(gens[i]) - len(done[i])):
                    cell += f" ({len(done[i])} + {reused} repeat reused)"
                cells.append(cell)
            full = [_lengths([d["full_length"] for d in g]) for g in done]
            same = [d["design_id"] for d in gens[0]] == [d["design_id"] for d in gens[1]]
            end = f"{full[0]}, both runs" + (" (the same designs)" * same)
            rows.append([str(number), *cells, end if full[0] == full[1] else " / ".join(full)])
    except (KeyError, TypeError, ValueError) as e:
        raise TableError(f"{path}: not two RL evolutions' designs ({type(e).__name__}: {e})") from e
    header = ("generation", "eq. 2 run: max / mean (its own score)", "the same designs per episode",
              "per-episode run: max / mean", "rollouts to the end of 32, ascending: eq. 2 run / "
              "per-episode run")  # fmt: skip
    return generated_by(COMMAND, [FLAT_EPISODE]) + table(header, rows)


TABLES = {
    "runs": evolutions,
    "retrained": retrained,
    "gpu-fast": gpu_fast,
    "ridged-episode": ridged_episode,
    "flat-episode": flat_episode,
}


def blocks() -> list[Block]:
    """Every table, between its `<!-- evolution-NAME:begin/end -->` markers."""
    return marked("evolution", TABLES)


if __name__ == "__main__":
    cli(__doc__, blocks)
