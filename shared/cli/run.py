"""`robomorph run`: a whole evolution in one process (SQLite, no broker) — the main job.

With no LLM key it uses the offline mutation generator, and without a GPU a CPU-sized
budget (MPPI on native MuJoCo, the `smoke` preset); it says so. `--llm-base-url` points
the LLM generator at a server of the user's choice, with the user's `OPENAI_API_KEY`; the
endpoint is decided the service's way (`robomorph.shared.llm.endpoints`), the URL allowed besides
the settings' endpoints. `robomorph serve --db FILE` shows the finished run through the
API and dashboard.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from robomorph.shared.cli import DETERMINISTIC_HELP, FITNESS_HELP, SIM_HELP, app, sim_settings
from robomorph.shared.cli.options import field_option, model_field
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution.config import EvolutionConfig, GeneratorName
from robomorph.shared.runconfig import (
    CPU_RUN,
    Controller,
    Preset,
    RunConfig,
    Seeds,
    Slots,
    Terrain,
    default_machine_options,
)
from robomorph.shared.settings import get_settings
from robomorph.shared.simconfig import FitnessPer

if TYPE_CHECKING:
    from robomorph.shared.llm.endpoints import LLMEndpoint

RUN = RunConfig.model_fields
EVOLUTION = EvolutionConfig.model_fields


@app.command("run")
def run(
    ctx: typer.Context,
    terrain: Annotated[Terrain, field_option(RUN["terrain"])] = RUN["terrain"].default,
    generator: Annotated[
        GeneratorName | None,
        field_option(
            EVOLUTION["generator"],
            help=f"{EVOLUTION['generator'].description} Default: llm with OPENAI_API_KEY, "
            "else mutation.",
            show_default=False,
        ),
    ] = None,
    generations: Annotated[
        int | None, field_option(EVOLUTION["generations"], machine_default="generations")
    ] = None,
    population: Annotated[
        int | None, field_option(EVOLUTION["population"], machine_default="population")
    ] = None,
    k: Annotated[int, field_option(EVOLUTION["k"])] = EVOLUTION["k"].default,
    controller: Annotated[
        Controller | None, field_option(RUN["controller"], machine_default="controller")
    ] = None,
    preset: Annotated[Preset | None, field_option(RUN["preset"], machine_default="preset")] = None,
    seed: Annotated[
        int,
        field_option(
            EVOLUTION["seed"], help=f"{EVOLUTION['seed'].description} With --seeds: the first's."
        ),
    ] = EVOLUTION["seed"].default,
    seeds: Annotated[int, field_option(model_field(Seeds))] = model_field(Seeds).default,
    db: Annotated[Path, typer.Option(help="SQLite file that keeps every result.")] = Path(
        "robomorph.db"
    ),
    model: Annotated[str, field_option(EVOLUTION["llm_model"])] = EVOLUTION["llm_model"].default,
    llm_base_url: Annotated[
        str | None,
        typer.Option(
            help="OpenAI-compatible endpoint root for the LLM generator (e.g. "
            "http://127.0.0.1:8080/v1); it gets OPENAI_API_KEY. Default: OPENAI_BASE_URL, "
            "else OpenAI. Give it again with --resume."
        ),
    ] = None,
    experiment: Annotated[
        str | None,
        field_option(
            RUN["experiment"],
            help=f"{RUN['experiment'].description} Default with --seeds above 1: run-TIME.",
        ),
    ] = None,
    fitness: Annotated[FitnessPer, typer.Option(help=FITNESS_HELP)] = "rollout",
    sim: Annotated[
        list[str] | None, typer.Option("--sim", metavar="KEY=VALUE", help=SIM_HELP)
    ] = None,
    slots: Annotated[int | None, field_option(model_field(Slots), machine_default="slots")] = None,
    deterministic: Annotated[bool, typer.Option(help=DETERMINISTIC_HELP)] = False,
    elite_draws: Annotated[int, field_option(EVOLUTION["elite_draws"])] = EVOLUTION[
        "elite_draws"
    ].default,
    proposals_in_flight: Annotated[int, field_option(EVOLUTION["proposals_in_flight"])] = EVOLUTION[
        "proposals_in_flight"
    ].default,
    resume: Annotated[
        str | None,
        typer.Option(
            metavar="RUN",
            help="Continue a run of --db that stopped before its end (killed, interrupted, "
            "cancelled, failed), with its stored settings.",
        ),
    ] = None,
) -> None:
    """Run an evolution (the paper's Algorithm 1) on this machine."""
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.db.engine import sqlite_url

    endpoints = llm_endpoints(llm_base_url)
    if resume is not None:
        _refuse_settings_with_resume(ctx)
        _resume(resume, db=db, slots=slots, deterministic=deterministic, endpoints=endpoints)
        return
    notes = []
    if generator is None:
        generator = "llm" if os.environ.get("OPENAI_API_KEY") else "mutation"
        if generator == "mutation":
            notes.append(
                "no OPENAI_API_KEY: using the offline mutation generator (grammar mutation + crossover)"
            )
    elif (
        generator == "llm"
        and not os.environ.get("OPENAI_API_KEY")
        and not os.environ.get("OPENAI_BASE_URL")
        and llm_base_url is None
    ):
        raise RoboMorphError(
            "--generator llm needs OPENAI_API_KEY (and --llm-base-url or OPENAI_BASE_URL for "
            "a local server)",
            code="no_api_key",
        )
    overrides = sim_settings(sim)
    if fitness != "rollout":
        overrides["fitness_per"] = fitness
    gpu, slots = _local_setup(slots, deterministic)
    machine = default_machine_options(gpu=gpu, preset=preset)
    controller = controller or machine["controller"]
    preset = machine["preset"]
    if not gpu and {"controller": controller, "preset": preset} == CPU_RUN:
        notes.append(
            f"no GPU: CPU-sized budget ({CPU_RUN['controller']} on native MuJoCo, "
            f"{CPU_RUN['preset']} preset)"
        )
    from robomorph.shared.sim.config import checked_preset

    checked_preset(preset, controller=controller, **overrides)  # a typed error, before the run
    generations = generations or machine["generations"]
    population = population or machine["population"]
    experiment = experiment or (f"run-{int(time.time())}" if seeds > 1 else None)
    configs = [
        RunConfig(
            terrain=terrain,
            controller=controller,
            preset=preset,
            experiment=experiment,
            name=f"{terrain} {generator} seed {seed + i}",
            sim_overrides=overrides,
            evolution=EvolutionConfig(
                generator=generator,
                generations=generations,
                population=population,
                k=k,
                elite_draws=elite_draws,
                proposals_in_flight=proposals_in_flight,
                seed=seed + i,
                llm_model=model,
                llm_base_url=llm_base_url,
            ),
        )  # fmt: skip
        for i in range(seeds)
    ]
    for note in notes:
        typer.echo(f"note: {note}", err=True)
    typer.echo(
        f"{seeds} run(s): {terrain}, {generator}, {generations} generations x {population} designs, "
        f"K={k}, {controller}/{preset}, {slots} at once; results in {db}",
        err=True,
    )
    from robomorph.shared.cli.progress import RunProgress

    progress = RunProgress(generations=generations, population=population, runs=seeds)
    runner = EmbeddedRunner(
        sqlite_url(db), on_event=progress.event, slots=slots, endpoints=endpoints,
        proposals_in_flight_max=get_settings().proposals_in_flight_max,
    )  # fmt: skip
    try:
        ids = runner.create(configs)
        with progress:
            runner.run(ids)
    finally:
        runner.close()
    _summary(sqlite_url(db), ids, db=db)


# What --resume takes besides the run: this machine's side of it. Every other option of
# `run` is a setting the run's stored configuration fixes, refused with --resume.
RESUME_OPTIONS = ("resume", "db", "slots", "deterministic", "llm_base_url")


COMMAND_LINE_ENDPOINT = "command-line"


def llm_endpoints(llm_base_url: str | None) -> dict[str, LLMEndpoint]:
    """The LLM endpoints a run of this command may call: the settings' (as a service's
    workers have them) and the user's own `--llm-base-url`, with `OPENAI_API_KEY`."""
    from robomorph.shared.llm.endpoints import LLMEndpoint, same_url

    endpoints = dict(get_settings().llm_endpoints)
    if llm_base_url is not None and not any(
        same_url(llm_base_url, e.base_url) for e in endpoints.values()
    ):
        try:
            endpoints[COMMAND_LINE_ENDPOINT] = LLMEndpoint(base_url=llm_base_url)
        except ValueError as exc:
            message = exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)
            raise RoboMorphError(f"--llm-base-url {message}", code="bad_arguments") from None
    return endpoints


def _local_setup(slots: int | None, deterministic: bool) -> tuple[bool, int]:
    """This machine's side of a run: whether it has a GPU, and how many designs to
    evaluate at once."""
    from robomorph.shared.sim import deterministic_gpu_ops, gpu_in_a_child

    if deterministic:  # in this process's environment: the evaluator processes inherit it
        deterministic_gpu_ops()
    # asked in a child: with slots, this process must not start JAX (it would hold most
    # of the GPU's memory); with one slot it starts it at the first evaluation
    gpu = gpu_in_a_child()
    slots = slots or default_machine_options(gpu=gpu)["slots"]
    if slots > 1:  # the evaluator processes share the card
        os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    return gpu, slots


def _refuse_settings_with_resume(ctx: typer.Context) -> None:
    # by name: typer's context may come from its own copy of click
    given = [
        "--" + param.name.replace("_", "-")
        for param in ctx.command.params
        if param.name not in RESUME_OPTIONS
        and getattr(ctx.get_parameter_source(param.name), "name", None) == "COMMANDLINE"
    ]
    if given:
        raise RoboMorphError(
            f"--resume continues a run with the settings it was started with; drop "
            f"{', '.join(given)}",
            code="bad_arguments",
        )


def _resume(
    given: str,
    *,
    db: Path,
    slots: int | None,
    deterministic: bool,
    endpoints: dict[str, LLMEndpoint],
) -> None:
    from robomorph.shared.cli.progress import RunProgress
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.db.engine import make_engine, make_session_factory, sqlite_url
    from robomorph.shared.db.models import Run, RunStatus
    from robomorph.shared.report.load import check_database, resolve_runs

    url = sqlite_url(db)
    check_database(url)
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as s:
            [run_id] = resolve_runs(s, [given])
            run = s.get(Run, run_id)
            evolution = RunConfig.model_validate(run.config).evolution
            population = evolution.population
            left = run.generations_total - max(run.current_generation, 1) + 1
            status = run.status
            where = f"{status}, generation {run.current_generation} of {run.generations_total}"
    finally:
        engine.dispose()
    if status == RunStatus.COMPLETED:
        raise RoboMorphError(f"run {run_id} is completed; nothing to resume", code="conflict")
    _check_endpoint(run_id, evolution, endpoints)
    _, slots = _local_setup(slots, deterministic)
    progress = RunProgress(generations=left, population=population, runs=1)
    # refuses a file that another process is running; completed runs are refused too
    runner = EmbeddedRunner(
        url, on_event=progress.event, slots=slots, endpoints=endpoints,
        proposals_in_flight_max=get_settings().proposals_in_flight_max,
    )  # fmt: skip
    try:
        typer.echo(f"resuming run {run_id} ({where}), {slots} at once; results in {db}", err=True)
        with progress:
            runner.resume([run_id])
    finally:
        runner.close()
    _summary(url, [run_id], db=db)


def _check_endpoint(
    run_id: str, evolution: EvolutionConfig, endpoints: dict[str, LLMEndpoint]
) -> None:
    """Before resuming: the run's LLM endpoint must be one this command may call."""
    from robomorph.shared.llm.endpoints import EndpointNotAllowed, resolve_endpoint

    if evolution.generator != "llm":
        return
    try:
        resolve_endpoint(endpoints, name=evolution.llm_endpoint, base_url=evolution.llm_base_url)
    except EndpointNotAllowed as exc:
        url = evolution.llm_base_url
        hint = f"; give --llm-base-url {url} to call it again" if url else ""
        raise RoboMorphError(f"run {run_id}: {exc.message}{hint}", code=exc.code) from None


def _summary(url: str, ids: list[str], *, db: Path) -> None:
    from sqlalchemy import select

    from robomorph.shared.db.engine import make_engine, make_session_factory
    from robomorph.shared.db.models import DesignRow, DesignStatus, Evaluation, Generation, Run
    from robomorph.shared.sim.result import describe_lengths

    engine = make_engine(url)
    with make_session_factory(engine)() as s:
        for run_id in ids:
            run = s.get(Run, run_id)
            gens = s.scalars(
                select(Generation).where(Generation.run_id == run_id).order_by(Generation.number)
            ).all()
            curve = [g.stats.get("best_fitness") if g.stats else None for g in gens]
            first = gens[0].stats if gens and gens[0].stats else {}
            typer.echo(
                f"run {run.id} {run.status}: best fitness {run.best_fitness} "
                f"(generation 1: median {first.get('median_fitness')}, max {first.get('max_fitness')})"
            )
            typer.echo(
                "  best per generation: "
                + ", ".join("-" if c is None else f"{c:.4f}" for c in curve)
            )
            if run.best_design is not None:
                best = s.get(DesignRow, run.best_design)
                typer.echo(
                    f"  best design: row {best.id}, id {best.design_id}, generation {best.generation}"
                )
                draws = s.scalars(
                    select(DesignRow.fitness)
                    .where(DesignRow.run_id == run_id, DesignRow.design_id == best.design_id,
                           DesignRow.status == DesignStatus.EVALUATED)
                    .order_by(DesignRow.generation, DesignRow.slot)
                ).all()  # fmt: skip
                if len(draws) > 1:
                    typer.echo(
                        f"  its fitness is the mean of {len(draws)} evaluations: "
                        + ", ".join(f"{d:.4f}" for d in draws)
                    )
                wanted = RunConfig.model_validate(run.config).evolution.elite_draws
                if len(draws) < wanted:  # it entered Q too late to be drawn again
                    typer.echo(
                        f"  note: it has {len(draws)} of the {wanted} evaluations --elite-draws "
                        f"asks (it entered Q in generation {best.generation} of "
                        f"{run.generations_total}); `robomorph recheck {run.id[:8]} --db {db}` measures "
                        "the run's top designs on fresh seeds"
                    )
                evaluation = s.scalars(
                    select(Evaluation).where(Evaluation.design_row == best.id)
                ).first()
                line, warning = describe_lengths((evaluation.result or {}) if evaluation else {})
                if line:
                    typer.echo(f"  its evaluation: {line}")
                if warning:
                    typer.echo(f"  note: {warning}")
    engine.dispose()
