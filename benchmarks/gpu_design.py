"""Cost of one design on a GPU: compile, training, evaluation seconds and fitness per
preset, plus raw MJX stepping throughput as the hardware ceiling.

    python benchmarks/gpu_design.py --design flat --presets fast,paper --out result.json

`--design` is one of RoboGrammar's published designs (ridged, flat, frozen, gap). Every
result carries its device name and library versions.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROBOGRAMMAR = {
    "ridged": "0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8",
    "flat": "0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2, 12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3",
    "gap": "0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4, 5, 15, 9, 8, 8",
    "frozen": "0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8",
}


def xmls(name: str, terrain: str) -> tuple[str, str]:
    from shared.compiler import CompileOptions, compile_design
    from shared.design import from_rule_indices, parse_rule_indices

    design = from_rule_indices(parse_rule_indices(ROBOGRAMMAR[name]))
    return (
        compile_design(design, terrain, CompileOptions(self_collisions=False)),
        compile_design(design, terrain, CompileOptions(self_collisions=True)),
    )


def throughput(xml: str, batches: list[int], steps: int = 100) -> list[dict]:
    """Env steps/s of jit(vmap(step)) scanned `steps` times on device (no Python loop)."""
    import jax
    import jax.numpy as jnp

    from shared.sim.env import LocomotionEnv

    env = LocomotionEnv(xml)
    out = []
    for n in batches:
        reset = jax.jit(jax.vmap(env.reset))
        state = reset(jax.random.split(jax.random.PRNGKey(0), n))

        action = 0.5 * jnp.ones((n, env.action_size))

        @jax.jit
        def run(s, action=action):
            def body(s, _):
                return jax.vmap(env.step)(s, action), None

            return jax.lax.scan(body, s, None, length=steps)[0]

        t = time.perf_counter()
        jax.block_until_ready(run(state))
        compile_s = time.perf_counter() - t
        t = time.perf_counter()
        jax.block_until_ready(run(state))
        dt = time.perf_counter() - t
        out.append({"envs": n, "compile_s": round(compile_s, 2), "env_steps_per_s": round(n * steps / dt)})
        print(f"  throughput {n:6d} envs: {n * steps / dt:12,.0f} env steps/s (compile {compile_s:.1f}s)", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--design", default="flat", choices=sorted(ROBOGRAMMAR))
    ap.add_argument("--terrain", default=None)
    ap.add_argument("--controller", default="sac")
    ap.add_argument("--presets", default="fast,paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--throughput", default="1024,4096,16384", help="batch sizes; empty to skip")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    from shared.sim.config import preset
    from shared.sim.evaluate import evaluate_xml
    from shared.sim.runtime import device_name, versions

    terrain = args.terrain or args.design
    train_xml, eval_xml = xmls(args.design, terrain)
    report = {"design": args.design, "terrain": terrain, "controller": args.controller,
              "device": device_name(), "versions": versions(), "results": []}  # fmt: skip
    print(f"device {report['device']}; design {args.design} on {terrain}", flush=True)
    for name in [p for p in args.presets.split(",") if p]:
        config = preset(name, controller=args.controller)
        t = time.perf_counter()
        res = evaluate_xml(train_xml, eval_xml, config, seed=args.seed)
        wall = time.perf_counter() - t
        row = {
            "preset": name, "status": res.status, "fitness": res.fitness,
            "spread": res.rollouts.std if res.rollouts else None,
            "compile_s": round(res.timings.xla_compile_s, 1), "train_s": round(res.timings.train_s, 1),
            "eval_s": round(res.timings.eval_s, 1), "total_s": round(res.timings.total_s, 1),
            "wall_s": round(wall, 1), "failure": res.failure.model_dump() if res.failure else None,
            "training_curve": res.training_curve, "config": res.config,
        }  # fmt: skip
        report["results"].append(row)
        print(f"  {name}: {res.status} fitness {res.fitness} ± {row['spread']}; compile {row['compile_s']}s "
              f"train {row['train_s']}s eval {row['eval_s']}s total {row['total_s']}s", flush=True)  # fmt: skip
        if args.out:
            args.out.write_text(json.dumps(report, indent=2, default=str))
    batches = [int(b) for b in args.throughput.split(",") if b]
    if batches:
        report["throughput"] = throughput(train_xml, batches)
    text = json.dumps(report, indent=2, default=str)
    if args.out:
        args.out.write_text(text)
    print(json.dumps({k: v for k, v in report.items() if k != "results"}, default=str))


if __name__ == "__main__":
    main()
