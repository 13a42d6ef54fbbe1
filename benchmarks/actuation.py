"""How many freshly sampled designs move under each joint actuation: the share of
`count` random designs whose fitness reaches a threshold, torque motors against position
servos (`SimConfig.actuation`), everything else equal.

    python benchmarks/actuation.py --seed 2027 --count 32 --controller mppi --preset smoke \\
        --out benchmarks/results/2026-12-23-actuation-sampled32-mppi-smoke-cpu.json

The designs are `sample_designs(seed, count)` on `--terrain` (pick a seed other than the
panel's 2026, so the panel's designs are not among them), each evaluated once per
actuation with the same seed, scored per episode by default (`--fitness`), so a fall
forward does not count as moving. Prints one line per design and the two shares; `--out`
writes every result. Runs wherever the controller runs (MPPI: native MuJoCo on a CPU).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.host import host_info  # noqa: E402

ACTUATIONS = ("torque", "position")


def measure(args) -> dict:
    from robomorph.shared.cli import sim_settings
    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import canonical_text, derive, design_id, sample_designs
    from robomorph.shared.sim.config import checked_preset
    from robomorph.shared.sim.evaluate import evaluate_xml

    extra = sim_settings(args.sim)
    configs = {
        a: checked_preset(
            args.preset,
            controller=args.controller,
            fitness_per=args.fitness,
            **{**extra, "actuation": a},
        )  # fmt: skip
        for a in ACTUATIONS
    }
    rows = []
    for i, design in enumerate(sample_designs(args.seed, args.count)):
        row = {
            "index": i,
            "design_id": design_id(derive(design).graph),
            "text": canonical_text(design),
        }
        for a, config in configs.items():
            t0 = time.monotonic()
            train_xml, eval_xml = compile_for_evaluation(
                design, args.terrain, config.compile_options()
            )
            r = evaluate_xml(train_xml, eval_xml, config, seed=args.eval_seed)
            row[a] = {
                "status": r.status,
                "fitness": r.fitness,
                "lengths": list(r.rollouts.lengths) if r.rollouts else None,
                "wall_s": round(time.monotonic() - t0, 1),
            }
        rows.append(row)
        print(f"  {i:2d} {row['design_id']}: " + ", ".join(
            f"{a} {_f(row[a]['fitness'])}" for a in ACTUATIONS), flush=True)  # fmt: skip
    shares = {
        a: sum(1 for r in rows if (r[a]["fitness"] or -1.0) >= args.threshold) for a in ACTUATIONS
    }
    return {
        "command": " ".join(sys.argv),
        "seed": args.seed,
        "count": args.count,
        "terrain": args.terrain,
        "controller": args.controller,
        "preset": args.preset,
        "fitness_per": args.fitness,
        "threshold": args.threshold,
        "moving": shares,
        "configs": {a: c.model_dump(mode="json") for a, c in configs.items()},
        "host": host_info(),
        "designs": rows,
    }


def _f(x: float | None) -> str:
    return "failed" if x is None else f"{x:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=2027, help="sample_designs seed")
    ap.add_argument("--count", type=int, default=32)
    ap.add_argument("--terrain", default="flat")
    ap.add_argument("--controller", default="mppi")
    ap.add_argument("--preset", default="smoke")
    ap.add_argument("--fitness", default="episode", choices=("rollout", "episode", "survival"))
    ap.add_argument("--threshold", type=float, default=0.05, help="m/s that counts as moving")
    ap.add_argument("--eval-seed", type=int, default=0, help="the evaluation seed of every design")
    ap.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                    help="any other simulation setting, as robomorph evaluate --sim")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    report = measure(args)
    n = report["count"]
    shares = ", ".join(f"{a} {k}/{n}" for a, k in report["moving"].items())
    print(f"moving (fitness >= {args.threshold:g} m/s): {shares}", flush=True)
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
