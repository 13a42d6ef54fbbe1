"""Benchmark: time `evaluate_xml` on a RoboGrammar design (not a test; run by hand).

    python -m tests.sim.bench_evaluate --controller sac --preset smoke [--design flat]

Prints one JSON line per run: device, controller, preset, fitness, rollout count and the
timings (XLA compile, train, eval, total seconds). Record the output with the card, the
date and the command next to any number quoted elsewhere.
"""

from __future__ import annotations

import argparse
import json
import sys

import robomorph.shared.sim  # noqa: F401  (XLA flags before JAX starts)
from robomorph.shared.sim import evaluate_xml, preset
from tests.sim.designs import design_xml


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", action="append", default=None)
    p.add_argument("--preset", action="append", default=None)
    p.add_argument("--design", default="flat")
    p.add_argument("--terrain", default="flat")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--override", default="{}", help="JSON dict of SimConfig overrides")
    args = p.parse_args(argv)
    train_xml = design_xml(args.design, args.terrain, self_collisions=False)
    eval_xml = design_xml(args.design, args.terrain, self_collisions=True)
    for name in args.preset or ["smoke"]:
        for controller in args.controller or ["sac"]:
            config = preset(name, controller=controller, **json.loads(args.override))
            r = evaluate_xml(train_xml, eval_xml, config, seed=args.seed)
            line = {
                "device": r.device,
                "controller": controller,
                "preset": name,
                "design": f"{args.design}/{args.terrain}",
                "status": r.status,
                "failure": r.failure.model_dump() if r.failure else None,
                "fitness": r.fitness,
                "rollouts": len(r.rollouts.lengths) if r.rollouts else 0,
                "mean_length": (sum(r.rollouts.lengths) / len(r.rollouts.lengths))
                if r.rollouts
                else None,
                "curve": r.training_curve,
                **r.timings.model_dump(),
                "versions": r.versions.model_dump(),
            }
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
