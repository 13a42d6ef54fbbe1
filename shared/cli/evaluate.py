"""`robomorph evaluate`: one design's fitness (paper eq. 2) with a progress bar."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from shared.cli import DETERMINISTIC_HELP, FITNESS_HELP, SIM_HELP, app, fitness_per, sim_settings
from shared.errors import RoboMorphError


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
    terrain: Annotated[str, typer.Option("--terrain", "-t", help="Terrain name.")] = "flat",
    controller: Annotated[str, typer.Option(help="sac, ppo or mppi.")] = "sac",
    preset: Annotated[str, typer.Option(help="paper, fast or smoke.")] = "smoke",
    seed: Annotated[int, typer.Option(min=0, help="Training and evaluation seed.")] = 0,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Write the whole result as JSON.")
    ] = None,
    fitness: Annotated[str, typer.Option(help=FITNESS_HELP)] = "rollout",
    sim: Annotated[
        list[str] | None, typer.Option("--sim", metavar="KEY=VALUE", help=SIM_HELP)
    ] = None,
    deterministic: Annotated[bool, typer.Option(help=DETERMINISTIC_HELP)] = False,
) -> None:
    """Train a controller for a design and print its fitness with the spread over rollouts."""
    if deterministic:  # before anything starts JAX
        from shared.sim import deterministic_gpu_ops

        deterministic_gpu_ops()
    from shared.cli.design import load_design_file
    from shared.compiler import CompileOptions, compile_design
    from shared.design import from_rule_indices, parse_rule_indices, validate_design
    from shared.sim.config import checked_preset

    config = checked_preset(
        preset, controller=controller, fitness_per=fitness_per(fitness), **sim_settings(sim)
    )  # before the design is read: a bad setting is the first error
    if (path is None) == (rules is None):
        raise RoboMorphError("give either a design FILE or --rules", code="bad_arguments")
    if rules is not None:
        design = from_rule_indices(parse_rule_indices(rules))
        validate_design(design)
    else:
        design, _ = load_design_file(path)  # type: ignore[arg-type]
    train_xml = compile_design(design, terrain, CompileOptions(self_collisions=False))
    eval_xml = compile_design(design, terrain, CompileOptions(self_collisions=True))

    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from shared.sim.evaluate import evaluate_xml

    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
        TextColumn("reward {task.fields[reward]}"), TimeElapsedColumn(), TimeRemainingColumn(),
        transient=False,
    ) as bar:  # fmt: skip
        task = bar.add_task("compiling", total=config.num_timesteps, reward="-")

        def progress(event: dict) -> None:
            total = event.get("total_env_steps") or bar.tasks[0].total
            reward = event.get("reward")
            bar.update(
                task, description=str(event.get("phase", "train")), total=total,
                completed=event.get("env_steps", bar.tasks[0].completed),
                reward="-" if reward is None else f"{reward:.3f}",
            )  # fmt: skip

        result = evaluate_xml(train_xml, eval_xml, config, seed=seed, progress_fn=progress)
    if json_out is not None:
        json_out.write_text(json.dumps(result.model_dump(mode="json"), indent=2))
    if result.status != "ok":
        failure = result.failure
        raise RoboMorphError(f"evaluation failed: {failure.message}", code=failure.code)
    r = result.rollouts
    t = result.timings
    typer.echo(
        f"fitness {result.fitness:.4f} ± {r.std:.4f} (min {r.min:.4f}, max {r.max:.4f}, {len(r.averages)} rollouts); "
        f"compile {t.xla_compile_s:.1f}s, train {t.train_s:.1f}s, evaluate {t.eval_s:.1f}s, total {t.total_s:.1f}s on {result.device}"
    )
    from shared.sim.result import describe_lengths

    line, warning = describe_lengths(result.model_dump(mode="json"))
    typer.echo(line)
    if warning:
        typer.echo(f"note: {warning}")
