"""Batched SAC against one design at a time: what B designs of one topology in one set of
programs (`robomorph.shared.sim.controllers._batched_sac.train_batch`) cost per design.

    python benchmarks/batched.py --preset paper --batches 1,2,4,8,16 --out r.json
    python benchmarks/batched.py --preset smoke --batches 1,2 --brax     # runs on a CPU too

The designs: `--design` (a panel design, `benchmarks/panel.json`) and mutation children
of it (`MutationGenerator`, no crossover) that keep its topology on its terrain, B of them
(where fewer distinct ones turn up, designs repeat with other seeds). Each B runs in a
fresh process (its own compiles, its own peak memory) and calls `train_batch` `--repeat`
times on the same B designs: the first call compiles, later ones reuse the programs (what
a worker that compiled ahead would see). Per call: wall seconds, XLA compile seconds,
device-seconds per design (wall / B on one device), each design's fitness (eq. 2, or
per `--overrides`' `fitness_per`) and its rollouts run to the end (`whole`: [whole, all]);
per B: the device's peak memory (`memory_stats()["peak_bytes_in_use"]`, GPU only).
`--ahead` first compiles each B's programs as a worker's `--compile-ahead` does
(`compile_batch`): "ahead" holds that compile's seconds and XLA's memory estimate
(`peak_bytes`, what `--batch-fit` sizes batches by), to set beside the measured peak,
and the calls then compile nothing.
`--brax` adds a row for the first design trained by `sac.run` (brax's trainer, the path
every design takes today), in its own process. `--copies` makes every lane the design
itself, lane i trained with seed `--first-seed` + i: B trainings of one design in one
batch, to set beside its trainings one at a time (e.g. seeds 12–19 of RoboGrammar's
designs, `docs/results.md`, "Joint actuation").

`--out` writes JSON with "date", "command", the device, host and library versions.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import random
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.host import host_info  # noqa: E402
from benchmarks.panel import load_panel  # noqa: E402

CHILDREN_TRIED = 400  # mutation children drawn to find B of the design's topology


def same_topology_designs(name: str, count: int, seed: int = 0) -> tuple[str, list[str]]:
    """(terrain, up to `count` distinct design texts of panel design `name`'s topology):
    the design, then mutation children that keep its topology."""
    from robomorph.shared.compiler.topology import design_topology
    from robomorph.shared.design import parse_design, print_design
    from robomorph.shared.evolution.generators import MutationGenerator

    panel = {d.name: d for d in load_panel()}
    if name not in panel:
        sys.exit(f"unknown panel design {name!r}; valid: {', '.join(panel)}")
    parent = panel[name]
    design = parse_design(parent.text)
    key = design_topology(design, parent.terrain)
    texts, rng = [print_design(design)], random.Random(seed)
    generator = MutationGenerator(crossover_rate=0.0)
    for _ in range(CHILDREN_TRIED):
        if len(texts) >= count:
            break
        child = generator.child([design], rng)
        text = print_design(child)
        if text not in texts and design_topology(child, parent.terrain) == key:
            texts.append(text)
    return parent.terrain, texts


def child(args: argparse.Namespace) -> None:
    """One B in this process: print one JSON line."""
    import robomorph.shared.sim  # noqa: F401  XLA flags before JAX starts

    # isort: split
    import jax

    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import parse_design
    from robomorph.shared.sim import runtime
    from robomorph.shared.sim.config import preset
    from robomorph.shared.sim.fitness import summarize_rollouts
    from robomorph.shared.sim.model import load_model
    from robomorph.shared.sim.task import Task

    config = preset(args.preset, **json.loads(args.overrides))
    terrain, texts = same_topology_designs(args.design, 1 if args.copies else args.one, args.seed)
    xmls = [
        compile_for_evaluation(parse_design(t), terrain, config.compile_options()) for t in texts
    ]

    def tasks() -> list[Task]:
        started = time.monotonic()
        return [Task(load_model(xmls[i % len(xmls)][0]), load_model(xmls[i % len(xmls)][1]),
                     config, args.first_seed + i, started) for i in range(args.one)]  # fmt: skip

    runtime.enable_compilation_cache(args.cache)
    per_steps = None if config.fitness_per == "rollout" else config.episode_length

    def fitness(run) -> float | str:
        if isinstance(run, Exception):
            return f"failed: {getattr(run, 'code', type(run).__name__)}"
        s = summarize_rollouts(run.returns, run.lengths, run.nonfinite, per_steps=per_steps,
                               survival=config.fitness_per == "survival")  # fmt: skip
        return s.fitness

    def whole(run) -> list[int] | None:
        """[rollouts that ran the whole episode, rollouts] of a training (None: failed)."""
        if isinstance(run, Exception):
            return None
        lengths = [int(n) for n in run.lengths]
        return [sum(n >= config.episode_length for n in lengths), len(lengths)]

    calls, ahead, programs = [], None, None
    if args.ahead and not args.brax_run:  # as a worker's --compile-ahead: compile, then train
        from robomorph.shared.sim.controllers._batched_sac import ProgramCache, compile_batch

        programs = ProgramCache()
        compile0, t = runtime.compile_seconds(), time.perf_counter()
        with runtime.compiling_ahead():
            p = compile_batch(tasks(), programs=programs)
        ahead = {"wall_s": round(time.perf_counter() - t, 2),
                 "compile_s": round(sum(s for s, _ in runtime.ahead_by_program().values()), 2),
                 "compile_s_counted": round(runtime.compile_seconds() - compile0, 2),
                 "peak_bytes_estimate": p.peaks.get(args.one)}  # fmt: skip
    for _ in range(1 if args.brax_run else args.repeat):
        compile0, t = runtime.compile_seconds(), time.perf_counter()
        if args.brax_run:
            from robomorph.shared.sim.controllers import sac

            runs = [sac.run(tasks()[0])]
        else:
            from robomorph.shared.sim.controllers._batched_sac import train_batch

            runs = train_batch(tasks(), programs=programs)
        wall = time.perf_counter() - t
        n = len(runs)
        calls.append({"wall_s": round(wall, 2), "device_s_per_design": round(wall / n, 2),
                      "compile_s": round(runtime.compile_seconds() - compile0, 2),
                      "train_s": [round(getattr(r, "train_s", 0.0), 2) for r in runs][:1],
                      "fitness": [fitness(r) for r in runs],
                      "whole": [whole(r) for r in runs]})  # fmt: skip
    stats = jax.devices()[0].memory_stats() or {}
    print(json.dumps({"device": runtime.device_name(),
        "B": 0 if args.brax_run else args.one, "trainer": "sac.run" if args.brax_run else "train_batch",
        "distinct_designs": len(texts), "calls": calls, "ahead": ahead,
        "peak_bytes": stats.get("peak_bytes_in_use"),
    }))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--overrides", default="{}", help="JSON object of SimConfig overrides")
    ap.add_argument("--design", default="robogrammar-flat", help="a panel design")
    ap.add_argument("--batches", default="1,2,4,8,16")
    ap.add_argument("--repeat", type=int, default=2, help="train_batch calls per B (>= 1)")
    ap.add_argument("--brax", action="store_true", help="also time sac.run on the first design")
    ap.add_argument("--seed", type=int, default=0, help="the mutation children's seed")
    ap.add_argument("--cache", default="off", help="JAX's persistent cache dir, or off")
    ap.add_argument("--copies", action="store_true",
                    help="every lane the design itself, seeds --first-seed + lane")  # fmt: skip
    ap.add_argument("--first-seed", type=int, default=0, help="lane 0's training seed")
    ap.add_argument("--ahead", action="store_true",
                    help="compile each B's programs first (compile_batch, as --compile-ahead "
                    "does) and record XLA's memory estimate beside the measured peak")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # child: this B
    ap.add_argument("--brax-run", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        return child(args)

    from robomorph.shared.sim.runtime import (
        versions,  # no JAX started here: the children hold the card
    )

    batches = [int(b) for b in args.batches.split(",") if b]
    report = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": shlex.join(["python", "benchmarks/batched.py", *sys.argv[1:]]),
        "preset": args.preset, "overrides": json.loads(args.overrides), "design": args.design,
        "copies": args.copies, "first_seed": args.first_seed,
        "device": None, "host": host_info(), "versions": versions(), "rows": [],
    }  # fmt: skip
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}  # peak = what it used
    jobs = [(b, False) for b in batches] + ([(1, True)] if args.brax else [])
    for b, brax in jobs:
        cmd = [sys.executable, __file__, "--one", str(b), "--preset", args.preset,
               "--overrides", args.overrides, "--design", args.design, "--repeat",
               str(args.repeat), "--seed", str(args.seed), "--cache", args.cache,
               "--first-seed", str(args.first_seed), *(["--copies"] if args.copies else []),
               *(["--ahead"] if args.ahead else [])]  # fmt: skip
        done = subprocess.run(cmd + (["--brax-run"] if brax else []), env=env,
                              capture_output=True, text=True)  # fmt: skip
        if done.returncode != 0:
            row = {"B": b, "trainer": "sac.run" if brax else "train_batch",
                   "error": done.stderr[-2000:]}  # fmt: skip
        else:
            row = json.loads(done.stdout.strip().splitlines()[-1])
            report["device"] = row.pop("device")
        report["rows"].append(row)
        print(json.dumps(row), flush=True)
        if args.out:
            args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
