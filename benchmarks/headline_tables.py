"""The torque-era headline of docs/results.md ("Do our designs beat RoboGrammar's?"): per
terrain and controller, RoboGrammar's design against our best design, mean ± 95 %
interval (Student's t) over the trainings or planned episodes its sections list, built from
the same data files as those sections' tables (`benchmarks/rl_tables.py`,
`benchmarks/evolution_tables.py`, `benchmarks/mpc_tables.py`).

    python benchmarks/headline_tables.py                          # the table, on stdout
    python benchmarks/headline_tables.py --write docs/results.md  # between its markers

tests/benchmarks checks that the table in docs/results.md is this script's output.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import evolution_tables as evo  # noqa: E402
from benchmarks import mpc_tables as mpc  # noqa: E402
from benchmarks import rl_tables as rl  # noqa: E402
from benchmarks.tables import (  # noqa: E402
    Block,
    cli,
    generated_by,
    marked,
    read_json,
    spread,
    table,
)

COMMAND = "python benchmarks/headline_tables.py --write docs/results.md"
SECTIONS = {
    "rg-rl": "#robogrammars-designs-under-rl-sac-the-paper-preset",
    "evolved-rl": "#our-own-runs-best-designs-under-rl-sac-cpu-and-h100",
    "rl-runs": "#evolutions-under-rl-on-ridged-frozen-and-gap-sac-fast-budget-on-a-cpu",
    "rg-mpc": "#robogrammars-designs-under-mpc-mppi",
    "evolved-mpc": "#our-own-runs-best-designs-under-mpc-short-cpu-evolutions",
    "rl-mpc": "#our-rl-runs-best-designs-under-mpc-mppi",
    "frozen48": "#longer-mpc-searches-on-frozen-48-designs-on-a-cpu",
}


def _mpc_evolved(terrain: str) -> list[float]:
    """The short MPC evolution's winner re-evaluated on seeds 0–2."""
    data = read_json(mpc.RESULTS / mpc.EVOLVED, "a file of MPC evolutions")
    return [float(f) for f in data["runs"][terrain]["reevaluation"]["fitness"]]


def _frozen_winner(key: str) -> list[float]:
    data = read_json(mpc.RESULTS / mpc.FROZEN_WINNER, "a file of MPPI re-evaluations")
    return [float(s["fitness"]) for s in sorted(data["designs"][key], key=lambda s: s["seed"])]


def _sac_evolved(terrain: str) -> list[float]:
    design = f"evolved-mpc-{terrain}"
    return rl.fitness([rl.EVOLVED_CPU], design) + rl.fitness(rl.EVOLVED_H100, design)


Values = Callable[[], list[float]]
# (terrain, controller, RoboGrammar's, ours, what ours says beside n, which design ours is,
#  the sections (RoboGrammar's, ours) and the data files (RoboGrammar's, ours) it links)
ROWS: tuple[tuple[str, str, Values, Values, str, str, tuple[str, str], tuple[str, str]], ...] = (
    ("flat", "SAC, `paper`", lambda: rl.rg_paper("flat"), lambda: _sac_evolved("flat"), "",
     "evolved-mpc-flat", ("rg-rl", "evolved-rl"),
     ("2026-12-13-robogrammar-seeds-h100.json", "2026-12-13-evolved-h100.json")),
    ("ridged", "SAC, `paper`", lambda: rl.rg_paper("ridged"), lambda: _sac_evolved("ridged"), "",
     "evolved-mpc-ridged", ("rg-rl", "evolved-rl"),
     ("2026-12-13-robogrammar-seeds-h100.json", "2026-12-13-evolved-h100.json")),
    ("gap", "SAC, `paper`", lambda: rl.rg_paper("gap"),
     lambda: rl.fitness([evo.RETRAIN_GAP], "evolved-rl-gap"), ", CPU", "evolved-rl-gap",
     ("rg-rl", "rl-runs"), ("2026-12-13-robogrammar-seeds-h100.json", evo.RETRAIN_GAP)),
    ("frozen", "SAC, `paper`", lambda: rl.rg_paper("frozen"),
     lambda: rl.fitness([evo.RETRAIN_PAPER], "evolved-rl-frozen"), "", "evolved-rl-frozen",
     ("rg-rl", "rl-runs"), ("2026-12-13-robogrammar-seeds-h100.json", evo.RETRAIN_PAPER)),
    ("flat", "MPPI, `paper`", lambda: mpc.robogrammar_runs()["flat"],
     lambda: _mpc_evolved("flat"), "", "evolved-mpc-flat", ("rg-mpc", "evolved-mpc"),
     (mpc.ROBOGRAMMAR, mpc.EVOLVED)),
    ("ridged", "MPPI, `paper`", lambda: mpc.robogrammar_runs()["ridged"],
     lambda: _mpc_evolved("ridged"), "", "evolved-mpc-ridged", ("rg-mpc", "evolved-mpc"),
     (mpc.ROBOGRAMMAR, mpc.EVOLVED)),
    ("gap", "MPPI, `paper`", lambda: mpc.robogrammar_runs()["gap"],
     lambda: rl.fitness([mpc.RL_WINNERS], "evolved-rl-gap"), "", "evolved-rl-gap",
     ("rg-mpc", "rl-mpc"), (mpc.ROBOGRAMMAR, mpc.RL_WINNERS)),
    ("frozen", "MPPI, `paper`", lambda: mpc.robogrammar_runs()["frozen"],
     lambda: _mpc_evolved("frozen"), "", "evolved-mpc-frozen", ("rg-mpc", "evolved-mpc"),
     (mpc.ROBOGRAMMAR, mpc.EVOLVED)),
)  # fmt: skip
# the last row: both designs from one file, one section
FROZEN_ROW = ("frozen", "MPPI, per episode, 4 episodes a seed", "the 48-design run's winner")


def _cell(values: list[float], bold: bool, beside: str = "") -> str:
    figure = spread(values)
    return f"{f'**{figure}**' if bold else figure} ({len(values)}{beside})"


def _pair(theirs: list[float], ours: list[float], beside: str = "") -> list[str]:
    higher = sum(ours) / len(ours) > sum(theirs) / len(theirs)
    return [_cell(theirs, not higher), _cell(ours, higher, beside)]


def headline() -> str:
    rows, names = [], []
    for terrain, controller, theirs, ours, beside, which, (s_rg, s_ours), files in ROWS:
        links = (f"[RG]({SECTIONS[s_rg]}), [ours]({SECTIONS[s_ours]}); "
                 f"[RG](../benchmarks/results/{files[0]}), [ours](../benchmarks/results/{files[1]})")  # fmt: skip
        rows.append([terrain, controller, *_pair(theirs(), ours(), beside), which, links])
        names += files
    terrain, controller, which = FROZEN_ROW
    pair = _pair(_frozen_winner("robogrammar-frozen"), _frozen_winner("d77cfe7b7e51454b7"))
    link = f"[both]({SECTIONS['frozen48']}); [data](../benchmarks/results/{mpc.FROZEN_WINNER})"
    rows.append([terrain, controller, *pair, which, link])
    read = [*(n.partition("#")[0] for gs in rl.RG_PAPER.values() for g in gs for n in g),
            rl.EVOLVED_CPU, *rl.EVOLVED_H100, *names, mpc.FROZEN_WINNER]  # fmt: skip
    header = ("terrain", "controller", "RoboGrammar's design", "our best design", "which",
              "sections, data")  # fmt: skip
    return generated_by(COMMAND, list(dict.fromkeys(read))) + table(header, rows)


def blocks() -> list[Block]:
    """The table, between its `<!-- headline-torque:begin/end -->` markers."""
    return marked("headline", {"torque": headline})


if __name__ == "__main__":
    cli(__doc__, blocks)
