"""How many designs share a topology: what compile reuse (`SimConfig.model_in_state`)
can save for a population.

A topology is what MJX treats as static in a model: the kinematic tree, joint and geom
types, contact flags, actuators. Designs that differ only in numbers (link lengths, joint
axes, masses, ranges) share one; with `model_in_state` they share compiled programs.

    python benchmarks/topology.py                      # the panel
    python benchmarks/topology.py --children 96 --generation 32 \\
        --parents sampled-5,sampled-14,sampled-21     # MutationGenerator children of panel designs

Prints the count of distinct topologies, how many designs share theirs with another, and
the largest groups; `--out` writes the same as JSON. CPU only (MuJoCo, no JAX).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.panel import load_panel  # noqa: E402
from robomorph.shared.compiler.topology import design_topology as topology  # noqa: E402  (the dispatcher's key)


def summary(signatures: list[str]) -> dict:
    groups = Counter(signatures)
    return {
        "designs": len(signatures),
        "topologies": len(groups),
        "sharing": sum(n for n in groups.values() if n >= 2),  # designs with a same-topology twin
        "largest_groups": [n for _, n in groups.most_common(3)],
    }


def main() -> None:
    from robomorph.shared.design import parse_design
    from robomorph.shared.evolution.generators import MutationGenerator

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--parents", default="", help="panel designs to breed from (default: count the panel)"
    )
    ap.add_argument("--children", type=int, default=96)
    ap.add_argument("--generation", type=int, default=32, help="children per counted group")
    ap.add_argument("--crossover", type=float, default=0.2, help="as MutationGenerator's default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    panel = {d.name: d for d in load_panel()}
    report: dict = {"args": vars(args) | {"out": str(args.out)}}
    if not args.parents:
        report["panel"] = summary(
            [topology(parse_design(d.text), d.terrain) for d in panel.values()]
        )
        print(f"panel: {report['panel']}")
    else:
        names = [n for n in args.parents.split(",") if n]
        unknown = [n for n in names if n not in panel]
        if unknown:
            sys.exit(f"unknown panel design(s) {', '.join(unknown)}; valid: {', '.join(panel)}")
        parents = [parse_design(panel[n].text) for n in names]
        rng, generator = random.Random(args.seed), MutationGenerator(crossover_rate=args.crossover)
        kids = [topology(generator.child(parents, rng)) for _ in range(args.children)]
        parent_sigs = {topology(p) for p in parents}
        report["same_as_a_parent"] = sum(k in parent_sigs for k in kids)
        report["generations"] = [summary(kids[i : i + args.generation])
                                 for i in range(0, len(kids), args.generation)]  # fmt: skip
        for i, g in enumerate(report["generations"], 1):
            print(f"children {i}: {g}")
        print(f"children with a parent's topology: {report['same_as_a_parent']} of {len(kids)}")
    if args.out:
        args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
