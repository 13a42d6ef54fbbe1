"""`robomorph evaluate`: one design's fitness (paper eq. 2) with a progress bar, over one
seed or several (a design's fitness varies with the training seed, and a search's winner
is often its luckiest draw: several seeds tell how sure a figure is)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from robomorph.shared.cli import DETERMINISTIC_HELP, FITNESS_HELP, SIM_HELP, app, sim_settings
from robomorph.shared.compiler.terrains import terrain_names
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.simconfig import FitnessPer, controller_names, preset_names


@app.command("evaluate")
def evaluate(
    path: Annotated[
        str | None, typer.Argument(help="Design file, or '-' for standard input.")
    ] = None,
    rules: Annotated[
        str | None,
        typer.Option(
            "--rules", help='RoboGrammar rule indices instead of a file, e.g. "0, 7, 1, ...".'
        ),
    ] = None,
    terrain: Annotated[
        str, typer.Option("--terrain", "-t", help=f"Terrain name ({', '.join(terrain_names())}).")
    ] = "flat",
    controller: Annotated[str, typer.Option(help=f"{', '.join(controller_names())}.")] = "sac",
    preset: Annotated[str, typer.Option(help=f"{', '.join(preset_names())}.")] = "smoke",
    seed: Annotated[int, typer.Option(min=0, help="Training and evaluation seed.")] = 0,
    seeds: Annotated[
        int,
        typer.Option(
            min=1,
            max=64,
            help="Repeat over this many seeds (seed, seed+1, ...) and print their mean, "
            "spread, median and 95 % interval.",
        ),
    ] = 1,
    json_out: Annotated[
        Path | None,
        typer.Option(
            "--json",
            help="Write the whole result as JSON (with --seeds: every seed's and the summary).",
        ),
    ] = None,
    fitness: Annotated[FitnessPer, typer.Option(help=FITNESS_HELP)] = "rollout",
    sim: Annotated[
        list[str] | None, typer.Option("--sim", metavar="KEY=VALUE", help=SIM_HELP)
    ] = None,
    deterministic: Annotated[bool, typer.Option(help=DETERMINISTIC_HELP)] = False,
    batch: Annotated[int, typer.Option(min=1, max=64, help=BATCH_HELP)] = 1,
) -> None:
    """Train a controller for a design and print its fitness with the spread over rollouts."""
    if deterministic:  # before anything starts JAX
        from robomorph.shared.sim import deterministic_gpu_ops

        deterministic_gpu_ops()
    from robomorph.shared.cli.design import load_design_file
    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import from_rule_indices, parse_rule_indices, validate_design
    from robomorph.shared.sim.config import checked_preset

    config = checked_preset(
        preset, controller=controller, fitness_per=fitness, **sim_settings(sim)
    )  # before the design is read: a bad setting is the first error
    check_batch(batch, config)
    if (path is None) == (rules is None):
        raise RoboMorphError("give either a design FILE or --rules", code="bad_arguments")
    if rules is not None:
        design = from_rule_indices(parse_rule_indices(rules))
        validate_design(design)
    else:
        design, _ = load_design_file(path)  # type: ignore[arg-type]
    train_xml, eval_xml = compile_for_evaluation(design, terrain, config.compile_options())

    results = evaluate_seeds(train_xml, eval_xml, config, range(seed, seed + seeds), batch=batch)
    summary = seed_summary(results, range(seed, seed + seeds)) if seeds > 1 else None
    if json_out is not None:
        data = (
            results[0].model_dump(mode="json")
            if summary is None
            else {
                "seeds": list(range(seed, seed + seeds)),
                "summary": summary,
                "results": [r.model_dump(mode="json") for r in results],
            }
        )
        json_out.write_text(json.dumps(data, indent=2))
    from robomorph.shared.sim.result import describe_lengths

    if summary is None:
        result = results[0]
        if result.status != "ok":
            failure = result.failure
            raise RoboMorphError(f"evaluation failed: {failure.message}", code=failure.code)
        typer.echo(fitness_line(result))
        line, warning = describe_lengths(result.model_dump(mode="json"))
    else:
        typer.echo(summary_line(summary))
        line, warning = describe_lengths(merged_lengths(results, config))
    if line:
        typer.echo(line)
    if warning:
        typer.echo(f"note: {warning}")
    if summary is not None and summary["failed"]:
        failed = ", ".join(f"{f['seed']} ({f['code']})" for f in summary["failed"])
        raise RoboMorphError(
            f"evaluation failed for seed(s) {failed}; the others are above",
            code="evaluation_failed",
        )


BATCH_HELP = (
    "Train up to this many seeds at once, in one program (SAC only; 1: one at a time). "
    "On a GPU a training then costs about half the device time (H200, 8 seeds: 19.5-25.3 s "
    "each against 43.9-49.8 one at a time, docs/benchmarks.md, 'Batched SAC'); on a CPU "
    "nothing is gained. A seed trained in a batch gets its result alone up to float "
    "rounding, which training grows; the result records batch_size."
)


def check_batch(batch: int, config) -> None:
    """A typed error where `--batch` asks for a batch the settings cannot train."""
    if batch > 1 and not config.trains_in_batches():
        raise RoboMorphError(
            f"--batch {batch} trains SAC seeds together; it needs --controller sac and "
            f"model_in_state on (here: controller {config.controller}, model_in_state "
            f"{config.model_in_state})",
            code="bad_arguments",
        )


def evaluate_seeds(
    train_xml: str,
    eval_xml: str,
    config,
    seeds: range,
    prefix: str = "",
    on_result=None,
    known: Mapping[int, Any] | None = None,
    batch: int = 1,
    programs: object | None = None,
) -> list:
    """One training and evaluation per seed, each with a progress bar; over several seeds
    each seed's line is printed as it ends. `on_result(seed, result)` is called as each
    seed ends (`recheck` stores it); a seed in `known` (seed -> result) is not measured
    again, its line says so. `batch` > 1 (SAC, `check_batch`): the seeds to measure train
    `batch` at a time in one program (`evaluate_xml_batch`), the chunks of one size
    sharing their compiled programs (`programs`, a `ProgramCache`; None: one for this
    call)."""

    def label(each: int) -> str:
        return f"{prefix}seed {each}: " if len(seeds) > 1 else prefix

    by_seed: dict[int, Any] = {}
    for each in seeds:
        if known is not None and each in known:
            by_seed[each] = known[each]
            typer.echo(label(each) + "stored: " + fitness_line(known[each]))
    todo = [each for each in seeds if each not in by_seed]
    own = programs is None and batch > 1 and len(todo) > 1  # this call's programs, dropped after
    if own:
        from robomorph.shared.sim.controllers._batched_sac import ProgramCache

        programs = ProgramCache()
    chunks = [todo[i : i + batch] for i in range(0, len(todo), max(batch, 1))]
    try:
        for chunk in chunks:
            if len(chunk) == 1:
                done = [_evaluate_one(train_xml, eval_xml, config, chunk[0], label(chunk[0]))]
            else:
                done = _evaluate_together(train_xml, eval_xml, config, chunk, prefix, programs)
            for each, result in zip(chunk, done, strict=True):
                by_seed[each] = result
                if on_result is not None:
                    on_result(each, result)
                if len(seeds) > 1:
                    typer.echo(label(each) + fitness_line(result))
    finally:
        if own:
            from robomorph.shared.sim import runtime

            programs = None
            runtime.release_programs()
    return [by_seed[each] for each in seeds]


def _evaluate_together(train_xml, eval_xml, config, chunk, prefix, programs) -> list:
    """`chunk`'s seeds trained in one batch, with one progress bar (the lanes move in
    step). A launch that fails as a whole (out of memory) splits the chunk in halves,
    tried one after the other, down to single seeds, which fail alone with that failure
    (as a GPU worker splits a batch)."""
    from robomorph.shared.sim.evaluate import BatchJob, BatchLaunchError, evaluate_xml_batch
    from robomorph.shared.sim.result import EvaluationResult

    name = f"{prefix}seeds {chunk[0]}–{chunk[-1]} in one batch: "
    with _progress_bar(name, config) as progress:
        jobs = [BatchJob(train_xml, eval_xml, each, progress if i == 0 else None)
                for i, each in enumerate(chunk)]  # fmt: skip
        try:
            return evaluate_xml_batch(jobs, config, programs=programs)
        except BatchLaunchError as e:
            failed = EvaluationResult.failed(e.code, e.message, phase="train")
    if len(chunk) == 1:
        return [failed]
    typer.echo(f"{name}the launch failed ({failed.failure.code}); trying halves", err=True)
    half = len(chunk) // 2
    return [
        *_evaluate_together(train_xml, eval_xml, config, chunk[:half], prefix, programs),
        *_evaluate_together(train_xml, eval_xml, config, chunk[half:], prefix, programs),
    ]


def merged_lengths(results, config) -> dict:
    """A result-shaped dict with every seed's rollout lengths, for `describe_lengths`."""
    return {
        "config": config.model_dump(mode="json"),
        "rollouts": {"lengths": [n for r in results if r.rollouts for n in r.rollouts.lengths]},
    }


def _evaluate_one(train_xml: str, eval_xml: str, config, seed: int, label: str):
    """One training and evaluation, with a progress bar."""
    from robomorph.shared.sim.evaluate import evaluate_xml

    with _progress_bar(label, config) as progress:
        return evaluate_xml(train_xml, eval_xml, config, seed=seed, progress_fn=progress)


@contextmanager
def _progress_bar(label: str, config) -> Iterator[Callable[[dict], None]]:
    """A training's progress bar; yields the `progress_fn` that moves it."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("reward {task.fields[reward]}"), TimeElapsedColumn(), TimeRemainingColumn(),
        transient=False,
    ) as bar:  # fmt: skip
        task = bar.add_task(f"{label}compiling", total=config.num_timesteps, reward="-")

        def progress(event: dict) -> None:
            total = event.get("total_env_steps") or bar.tasks[0].total
            reward = event.get("reward")
            bar.update(
                task, description=label + str(event.get("phase", "train")), total=total,
                completed=event.get("env_steps", bar.tasks[0].completed),
                reward="-" if reward is None else f"{reward:.3f}",
            )  # fmt: skip

        yield progress


def fitness_line(result) -> str:
    if result.status != "ok":
        return f"failed: {result.failure.code}: {result.failure.message}"
    r = result.rollouts
    t = result.timings
    policy = "" if result.policy_step is None else f", the policy of step {result.policy_step:,}"
    return (
        f"fitness {result.fitness:.4f} ± {r.std:.4f} (min {r.min:.4f}, max {r.max:.4f}, {len(r.averages)} rollouts{policy}); "
        f"compile {t.xla_compile_s:.1f}s, train {t.train_s:.1f}s, evaluate {t.eval_s:.1f}s, total {t.total_s:.1f}s on {result.device}"
        + (f" (the times of its batch of {result.batch_size})" if result.batch_size else "")
    )


def seed_summary(results, seeds) -> dict:
    """One design's fitness over several seeds: mean, standard deviation, median and a 95 %
    t interval of the seeds that succeeded, and the seeds that failed."""
    import statistics

    from robomorph.shared.evolution.metrics import mean_confidence_interval

    ok = [(s, r.fitness) for s, r in zip(seeds, results, strict=True) if r.status == "ok"]
    failed = [
        {"seed": s, "code": r.failure.code, "message": r.failure.message}
        for s, r in zip(seeds, results, strict=True)
        if r.status != "ok"
    ]
    values = [f for _, f in ok]
    summary: dict = {"n": len(values), "failed": failed, "confidence": 0.95}
    if values:
        mean, low, high = mean_confidence_interval(values, 0.95)
        summary.update(
            mean=mean,
            std=statistics.stdev(values) if len(values) > 1 else None,
            median=statistics.median(values),
            min=min(values),
            max=max(values),
            ci_low=low,
            ci_high=high,
            best_seed=max(ok, key=lambda p: p[1])[0],
        )
    return summary


def summary_line(summary: dict) -> str:
    n = summary["n"]
    tried = n + len(summary["failed"])
    if not n:
        return f"over {tried} seeds: none succeeded"
    text = f"over {n} seed{'s' if n != 1 else ''}" + (f" ({tried - n} failed)" if n < tried else "")
    text += f": mean {summary['mean']:.4f}"
    if summary["std"] is not None:
        text += f", sd {summary['std']:.4f}"
    text += f", median {summary['median']:.4f}, min {summary['min']:.4f}, max {summary['max']:.4f}"
    if summary["ci_low"] is not None:
        text += f"; 95 % interval {summary['ci_low']:.4f} to {summary['ci_high']:.4f}"
    return text + f"; best seed {summary['best_seed']}"
