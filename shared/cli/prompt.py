"""`robomorph prompt`: the exact prompt generation 1 of a run would send."""

from __future__ import annotations

from typing import Annotated

import typer

from robomorph.shared.cli import app
from robomorph.shared.sim.config import Actuation


@app.command("prompt")
def prompt(
    terrain: Annotated[
        str, typer.Option(help="Terrain of the run (shown as a comment only).")
    ] = "flat",
    seed: Annotated[
        int, typer.Option(min=0, help="Run seed: decides the initial random few-shots.")
    ] = 0,
    k: Annotated[int, typer.Option(min=1, max=64, help="Few-shot examples.")] = 3,
    with_fitness: Annotated[
        bool, typer.Option("--with-fitness", help="The ablation that shows fitness values.")
    ] = False,
    actuation: Annotated[
        Actuation,
        typer.Option(help="How the run drives its joints (the prompt says so): position, torque."),
    ] = "position",
) -> None:
    """Print the system prompt, user prompt and few-shots of generation 1."""
    from robomorph.shared.evolution import EvolutionConfig, render_prompt

    config = EvolutionConfig(seed=seed, k=k, fitness_in_prompt=with_fitness)
    typer.echo(render_prompt(terrain, seed, config=config, actuation=actuation), nl=False)
