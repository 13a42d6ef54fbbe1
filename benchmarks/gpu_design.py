"""Cost per design on a GPU.

Two modes, one script, each runnable on the device in one call.

One design, in this process (compile, training, evaluation seconds and fitness per preset,
then raw MJX stepping throughput as the hardware ceiling):

    python benchmarks/gpu_design.py --design robogrammar-flat --presets fast,paper --out r.json

A batch of jobs through S warm evaluator processes, the way one GPU worker with S slots runs
them (`robomorph.shared.coordination.evaluator_process`, the same code the Celery task uses; JAX memory not preallocated):

    python benchmarks/gpu_design.py --panel --slots 4 --presets fast --out r.json
    python benchmarks/gpu_design.py --panel --designs robogrammar-flat --slots 4 \\
        --variant '{}' --variant '{"sac.reward_scaling": 10}' --seeds 0,1 --out r.json

`--also NAME:SEED` (repeatable) adds one job for that design and seed after the others
(e.g. repeat trainings of a few designs in the same call as the rest of the panel).

A batch longer than one device call can be spread over several: `--resume EARLIER.json`
keeps that file's finished jobs (same presets, variants, device and slot count) and runs
the rest.
A job is (design, variant, preset, seed); `--variant` is a JSON object of simulation
overrides (any `SimConfig` field, or `section.field`). Reported: every job's timings,
fitness and rollout lengths (`lengths`: how many rollouts ran to the end; eq. 2 scores a
fall at its speed, `robomorph.shared.sim.result.rollout_lengths`), the wall time, designs per hour and
GPU-seconds per design (wall × GPUs / jobs). A call killed at its limit keeps its call
record, marked `cut`, so a `--resume` call still counts its time.
Designs come from the saved panel (`benchmarks/panel.json`, see `benchmarks/panel.py`),
or from another file in its format (`--designs-file benchmarks/evolved.json`: our own
runs' best designs).
Every result carries the device name and library versions (XLA_FLAGS among them).
`--deterministic` trains with XLA's deterministic GPU ops, as `robomorph worker gpu
--deterministic` does; a `--resume` call must agree with the file it continues.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import shlex
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.host import add_deterministic_option, apply_deterministic_option, host_info  # noqa: E402
from benchmarks.panel import PANEL_FILE, PanelDesign, load_panel  # noqa: E402
from robomorph.shared.sim.result import rollout_lengths  # noqa: E402


def xmls(design: PanelDesign, terrain: str | None = None, config=None) -> tuple[str, str]:
    """The design's (training, evaluation) XML, with `config`'s actuation (a SimConfig;
    None: the default's)."""
    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import parse_design

    options = config.compile_options() if config is not None else None
    return compile_for_evaluation(parse_design(design.text), terrain or design.terrain, options)


def throughput(xml: str, batches: list[int], steps: int = 100) -> list[dict]:
    """Env steps/s of jit(vmap(step)) scanned `steps` times on device (no Python loop)."""
    import jax
    import jax.numpy as jnp

    from robomorph.shared.sim.env import LocomotionEnv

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
        out.append(
            {"envs": n, "compile_s": round(compile_s, 2), "env_steps_per_s": round(n * steps / dt)}
        )
        print(
            f"  throughput {n:6d} envs: {n * steps / dt:12,.0f} env steps/s (compile {compile_s:.1f}s)",
            flush=True,
        )
    return out


def _row(res: dict, **keys) -> dict:
    """One job's figures from an EvaluationResult dict."""
    t = res.get("timings") or {}
    rollouts = res.get("rollouts") or {}
    return {
        **keys, "status": res.get("status"), "fitness": res.get("fitness"),
        "spread": rollouts.get("std"), "compile_s": t.get("xla_compile_s"),
        "train_s": t.get("train_s"), "eval_s": t.get("eval_s"), "total_s": t.get("total_s"),
        "failure": res.get("failure"), "lengths": rollout_lengths(res),
        "training_curve": res.get("training_curve"), "policy_step": res.get("policy_step"),
    }  # fmt: skip


def _print_row(r: dict) -> None:
    def f(x, nd=1):
        return "-" if x is None else f"{x:.{nd}f}"

    n = r.get("lengths")
    if not n:
        ran = ""
    elif n["full_length"] is None:  # no episode length recorded: nothing to say about falls
        ran = f" ({n['rollouts']} rollouts, median {n['median_length']} steps)"
    else:
        ran = f" ({n['full_length']}/{n['rollouts']} rollouts to the end, median {n['median_length']} steps)"
    print(f"  {r['design']:20} {r['preset']:6} v{r['variant']} s{r['seed']} slot{r.get('slot', '-')}: "
          f"{r['status']} fitness {f(r['fitness'], 4)} ± {f(r['spread'], 4)}{ran}; compile {f(r['compile_s'])}s "
          f"train {f(r['train_s'])}s eval {f(r['eval_s'])}s total {f(r['total_s'])}s", flush=True)  # fmt: skip


def _compiles_since(before: dict[str, tuple[float, int]], min_s: float = 0.5) -> dict[str, dict]:
    """The programs that took at least `min_s` of XLA compile since `before`, biggest first."""
    from robomorph.shared.sim.runtime import compile_by_program

    out = {}
    for name, (t, n) in compile_by_program().items():
        t0, n0 = before.get(name, (0.0, 0))
        if t - t0 >= min_s:
            out[name] = {"s": round(t - t0, 1), "compiles": n - n0}
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["s"]))


def single(args, design: PanelDesign, report: dict) -> None:
    """One design in this process, preset by preset, then the stepping ceiling."""
    from robomorph.shared.sim.config import preset
    from robomorph.shared.sim.evaluate import evaluate_xml
    from robomorph.shared.sim.runtime import compile_by_program

    for name in args.presets:
        for v, variant in enumerate(args.variants):
            config = preset(name, controller=args.controller, **variant)
            train_xml, eval_xml = xmls(design, args.terrain, config)
            before = compile_by_program()
            res = evaluate_xml(train_xml, eval_xml, config, seed=args.seeds[0])
            row = _row(
                res.model_dump(mode="json"),
                design=design.name,
                preset=name,
                variant=v,
                seed=args.seeds[0],
            )
            row["config"] = res.config
            row["compile_programs"] = _compiles_since(before)
            print(f"  compile by program: {row['compile_programs']}", flush=True)
            report["results"].append(row)
            _print_row(row)
            _save(args, report)
    batches = [int(b) for b in args.throughput.split(",") if b]
    if batches:
        report["throughput"] = throughput(train_xml, batches)


def batch(args, designs: list[PanelDesign], report: dict) -> None:
    """Every job through `--slots` warm evaluator processes fed from one queue."""
    from robomorph.shared.coordination.evaluator_process import EvaluatorProcess

    kept = len(report["results"])  # finished in earlier calls (--resume)
    done = {(r["design"], r["preset"], r["variant"], r["seed"]) for r in report["results"]}
    jobs: queue.Queue = queue.Queue()
    for name in args.presets:
        for v, variant in enumerate(args.variants):
            wanted = [(d, seed) for seed in args.seeds for d in designs] + args.also
            for d, seed in wanted:
                if (d.name, name, v, seed) in done:
                    continue
                done.add((d.name, name, v, seed))  # an --also job the panel already holds runs once
                config = {"terrain": args.terrain or d.terrain, "controller": args.controller,
                          "preset": name, "sim_overrides": variant, "pictures": False}  # fmt: skip
                jobs.put(
                    (d, name, v, seed, {"design_text": d.text, "config": config, "seed": seed})
                )
    total = jobs.qsize()
    lock = threading.Lock()
    # This call's entry is in the file from the start and kept current, so a call killed at
    # its limit (SIGKILL: up to its last finished job; SIGTERM: up to the signal) still
    # counts its card time when a --resume call sums the calls.
    this = {"jobs": 0, "ok": 0, "left": total, "slots": args.slots, "gpus": args.gpus,
            "wall_s": 0.0, "designs_per_hour": None, "gpu_s_per_design": None,
            "cut": True, "host": report["host"]}  # fmt: skip
    report.setdefault("calls", []).append(this)

    def tally() -> None:
        wall = time.perf_counter() - t0
        ran = len(report["results"]) - kept
        this.update(jobs=ran, ok=sum(1 for r in report["results"][kept:] if r["status"] == "ok"),
                    left=total - ran, wall_s=round(wall, 1),
                    designs_per_hour=round(3600 * ran / wall, 1) if ran else None,
                    gpu_s_per_design=round(wall * args.gpus / ran, 1) if ran else None)  # fmt: skip

    def on_term(signum, frame) -> None:  # `timeout` at the end of a device call
        if lock.acquire(timeout=10):
            tally()
            _save(args, report)
        print(f"batch: stopped by signal {signum} after {this['wall_s']}s, {this['jobs']} job(s) "
              f"finished; this call is recorded as cut", flush=True)  # fmt: skip
        os._exit(128 + signum)  # the evaluator processes die with this one

    def slot(i: int) -> None:
        proc = EvaluatorProcess()
        try:
            while True:
                if args.deadline and time.perf_counter() - t0 > args.deadline:
                    return  # leave the rest to a --resume call
                try:
                    d, name, v, seed, payload = jobs.get_nowait()
                except queue.Empty:
                    return
                t = time.perf_counter()
                res = proc.run(payload).model_dump(mode="json")
                row = _row(res, design=d.name, preset=name, variant=v, seed=seed, slot=i)
                row["wall_s"] = round(time.perf_counter() - t, 1)
                row["finished_at_s"] = round(time.perf_counter() - t0, 1)
                with lock:
                    report["results"].append(row)
                    _print_row(row)
                    tally()
                    _save(args, report)
        finally:
            proc.close()

    t0 = time.perf_counter()
    signal.signal(signal.SIGTERM, on_term)
    threads = [threading.Thread(target=slot, args=(i,)) for i in range(min(args.slots, total))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    tally()  # fewer than `total` jobs when --deadline stopped it
    this["cut"] = False
    if this["jobs"] == 0:
        report["calls"].remove(this)
        print("batch: nothing left to run" if total == 0 else "batch: no job ran", flush=True)
        return
    report["batch"] = this
    print(f"batch: {this['jobs']} jobs ({this['ok']} ok, {this['left']} left) through {args.slots} slot(s) "
          f"in {this['wall_s']}s: {this['designs_per_hour']} designs/h, {this['gpu_s_per_design']} GPU-s/design",
          flush=True)  # fmt: skip
    if len(report["calls"]) > 1:  # a batch spread over several calls (--resume)
        report["batch_total"] = calls_total(report["calls"])
        print(f"all calls: {report['batch_total']}", flush=True)


def calls_results(report: dict) -> list[tuple[dict, list[dict]]]:
    """Each device call of a batch (`report["calls"]`) with the job results it added
    (`report["results"]` are appended call by call). A `ValueError` where the calls' jobs do
    not add up to the results."""
    out, start = [], 0
    for call in report["calls"]:
        out.append((call, report["results"][start : start + int(call["jobs"])]))
        start += int(call["jobs"])
    if start != len(report["results"]):
        raise ValueError(f"its calls' jobs do not add up to its {len(report['results'])} results")
    return out


def calls_total(calls: list[dict]) -> dict:
    """A batch's figures summed over its calls (`report["calls"]`): jobs, wall time, card
    time (each call's wall × its GPUs), designs per hour and GPU-seconds per design."""
    jobs = sum(int(c["jobs"]) for c in calls)
    wall = sum(float(c["wall_s"]) for c in calls)
    card_s = sum(float(c["wall_s"]) * int(c.get("gpus", 1)) for c in calls)
    return {
        "jobs": jobs,
        "calls": len(calls),
        "cut_calls": sum(1 for c in calls if c.get("cut")),
        "wall_s": round(wall, 1),
        "card_s": round(card_s, 1),
        "designs_per_hour": round(3600 * jobs / wall, 1) if wall and jobs else None,
        "gpu_s_per_design": round(card_s / jobs, 1) if jobs else None,
    }


def _save(args, report: dict) -> None:
    if args.out:  # whole or not at all: a call killed mid-write keeps the previous file
        part = args.out.with_name(args.out.name + ".part")
        part.write_text(json.dumps(report, indent=2, default=str))
        os.replace(part, args.out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default="robogrammar-flat", help="a panel design (single mode)")
    ap.add_argument("--panel", action="store_true", help="batch mode over the panel")
    ap.add_argument(
        "--designs", default="", help="comma-separated panel names (batch; default all)"
    )
    ap.add_argument("--designs-file", type=Path, default=PANEL_FILE, metavar="JSON",
                    help="designs in the panel's format (e.g. benchmarks/evolved.json); default the panel")  # fmt: skip
    ap.add_argument("--slots", type=int, default=1, help="warm evaluator processes (batch)")
    ap.add_argument("--gpus", type=int, default=1, help="GPUs the slots share (for GPU-s/design)")
    ap.add_argument("--terrain", default=None, help="override every design's terrain")
    ap.add_argument("--controller", default="sac")
    ap.add_argument("--presets", default="fast,paper")
    ap.add_argument("--variant", action="append", default=[], help="JSON overrides; repeatable")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--also", action="append", default=[], metavar="NAME:SEED",
                    help="batch: one more job, that design with that seed; repeatable")  # fmt: skip
    ap.add_argument(
        "--throughput", default="1024,4096,16384", help="batch sizes (single); empty to skip"
    )
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--deadline",
        type=float,
        default=0.0,
        metavar="S",
        help="batch: start no job after S seconds (so a call ends inside its limit)",
    )
    ap.add_argument("--resume", type=Path, default=None, metavar="JSON",
                    help="batch: an earlier call's output; keep its finished jobs, run the rest")  # fmt: skip
    add_deterministic_option(ap)
    args = ap.parse_args()
    apply_deterministic_option(args)
    args.presets = [p for p in args.presets.split(",") if p]
    args.seeds = [int(s) for s in args.seeds.split(",") if s]
    args.variants = [json.loads(v) for v in args.variant] or [{}]

    try:
        panel = {d.name: d for d in load_panel(args.designs_file)}
    except (
        OSError,
        ValueError,
        KeyError,
        TypeError,
    ) as e:  # missing, not JSON, not the format, stale ids
        sys.exit(f"--designs-file {args.designs_file}: {type(e).__name__}: {e}")
    names = [n for n in args.designs.split(",") if n] if args.panel else [args.design]
    unknown = [n for n in names if n not in panel]
    if unknown:
        sys.exit(f"unknown panel design(s) {', '.join(unknown)}; valid: {', '.join(panel)}")
    designs = [panel[n] for n in names] if names else list(panel.values())
    also = [a.rpartition(":") for a in args.also]
    bad = [
        a for a, (n, _, s) in zip(args.also, also, strict=True) if n not in panel or not s.isdigit()
    ]
    if bad:
        sys.exit(f"--also wants NAME:SEED with a panel design and a seed; got {', '.join(bad)}")
    args.also = [(panel[n], int(s)) for n, _, s in also]

    if args.panel:
        os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")  # as `worker gpu --slots`
    from robomorph.shared.sim import gpu_ops_deterministic
    from robomorph.shared.sim.runtime import device_name, versions

    previous = None
    if args.resume is not None:
        previous = json.loads(args.resume.read_text())
        if previous.get("variants") != args.variants or previous.get("presets") != args.presets:
            sys.exit(f"--resume: {args.resume} was made with other presets or variants")
        other = {c["slots"] for c in previous.get("calls", [])} - {args.slots}
        if other:  # a slot sweep's passes must not mix in one file
            sys.exit(
                f"--resume: {args.resume} ran with --slots {sorted(other)}, this is --slots {args.slots}"
            )
    report = {"command": shlex.join(["python", "benchmarks/gpu_design.py", *sys.argv[1:]]),
              "mode": "batch" if args.panel else "single", "controller": args.controller,
              "presets": args.presets, "variants": args.variants, "seeds": args.seeds,
              "designs": [d.name for d in designs], "designs_file": str(args.designs_file),
              "device": device_name(), "host": host_info(),
              "versions": versions(),
              "results": []}  # fmt: skip
    if previous is not None:  # keep what finished; failed jobs run again
        if previous.get("device") != report["device"]:
            sys.exit(
                f"--resume: {args.resume} ran on {previous.get('device')}, this is {report['device']}"
            )
        was, now = (
            gpu_ops_deterministic(v.get("xla_flags") or "")
            for v in (previous.get("versions", {}), report["versions"])
        )
        if was != now:  # repeatable and not trainings must not mix in one file
            word = {True: "with", False: "without"}
            sys.exit(f"--resume: {args.resume} ran {word[was]} deterministic GPU ops, this call {word[now]}")  # fmt: skip
        report["results"] = [r for r in previous["results"] if r["status"] == "ok"]
        report["calls"] = previous.get("calls", [])
    print(
        f"device {report['device']}; {len(designs)} design(s), variants {args.variants}", flush=True
    )
    (batch if args.panel else single)(args, designs if args.panel else designs[0], report)
    _save(args, report)
    print(json.dumps({k: v for k, v in report.items() if k != "results"}, default=str))


if __name__ == "__main__":
    main()
