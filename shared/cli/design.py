"""`robomorph design ...`: sample, check, convert, compile and show designs."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from robomorph.shared.cli import app
from robomorph.shared.compiler.terrains import terrain_names
from robomorph.shared.design import (
    body_plan,
    canonical_text,
    design_id,
    from_rule_indices,
    parse_design,
    parse_rule_indices,
    sample_designs,
    to_rule_indices,
    validate_design,
)
from robomorph.shared.errors import RoboMorphError

design_app = typer.Typer(
    help="Design tools: sample, check, convert, compile, show.", no_args_is_help=True
)
app.add_typer(design_app, name="design")

FileArg = Annotated[str, typer.Argument(help="Design file, or '-' for standard input.")]
TerrainOpt = Annotated[
    str,
    typer.Option("--terrain", "-t", help=f"Terrain name ({', '.join(terrain_names())})."),
]


def read_design_input(path: str) -> bytes:
    if path == "-":
        return sys.stdin.buffer.read()
    p = Path(path)
    if not p.is_file():
        raise RoboMorphError(f"no such design file: {path}", code="not_found")
    return p.read_bytes()


def load_design_file(path: str):
    """Parse and validate a design file; returns (design, derivation)."""
    design = parse_design(read_design_input(path))
    return design, validate_design(design)


@design_app.command("sample")
def sample(
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    count: Annotated[int, typer.Option(min=1, max=1000, help="How many designs.")] = 1,
    rules: Annotated[
        bool, typer.Option("--rules", help="Also print each design as RoboGrammar rule indices.")
    ] = False,
) -> None:
    """Sample complete designs at random from the grammar (RoboGrammar's random search)."""
    for i, design in enumerate(sample_designs(seed, count)):
        derivation = validate_design(design)
        if i:
            typer.echo("")
        typer.echo(f"# design {design_id(derivation.graph)}")
        if rules:
            typer.echo(f"# rules: {', '.join(map(str, to_rule_indices(design)))}")
        typer.echo(canonical_text(design), nl=False)


@design_app.command("check")
def check(path: FileArg) -> None:
    """Check a design: every step applicable, derivation complete, limits."""
    _, derivation = load_design_file(path)
    plan = body_plan(derivation.graph)
    typer.echo(
        f"ok {design_id(derivation.graph)}: {plan.describe()}; {plan.hinges} actuated joints"
    )


@design_app.command("convert")
def convert(
    path: Annotated[
        str | None, typer.Argument(help="Design file ('-' for stdin) to turn into rule indices.")
    ] = None,
    rules: Annotated[
        str | None, typer.Option("--rules", help='RoboGrammar rule indices, e.g. "0, 7, 1, ...".')
    ] = None,
) -> None:
    """Convert RoboGrammar rule indices to the design language, or a design back."""
    if (path is None) == (rules is None):
        raise RoboMorphError("give either a design FILE or --rules, not both", code="bad_arguments")
    if rules is not None:
        design = from_rule_indices(parse_rule_indices(rules))
        typer.echo(canonical_text(design), nl=False)
        return
    design, _ = load_design_file(path)  # type: ignore[arg-type]
    typer.echo(", ".join(map(str, to_rule_indices(design))))


@design_app.command("compile")
def compile_(
    path: FileArg,
    terrain: TerrainOpt = "flat",
    self_collisions: Annotated[
        bool, typer.Option("--self-collisions", help="Robot parts collide with each other.")
    ] = False,
    output: Annotated[
        str, typer.Option("-o", "--output", help="Output XML file ('-' for stdout).")
    ] = "-",
    sim: Annotated[
        list[str] | None,
        typer.Option(
            "--sim",
            metavar="KEY=VALUE",
            help="Simulation settings that shape the model: actuation=torque, servo.kp=10, ...",
        ),
    ] = None,  # fmt: skip
) -> None:
    """Compile a design to MuJoCo MJCF XML."""
    from robomorph.shared.cli import sim_settings
    from robomorph.shared.compiler.design import compile_design
    from robomorph.shared.sim.config import checked_preset

    options = checked_preset("paper", **sim_settings(sim)).compile_options(
        self_collisions=self_collisions
    )
    design, _ = load_design_file(path)
    xml = compile_design(design, terrain, options)
    if output == "-":
        typer.echo(xml, nl=False)
    else:
        Path(output).write_text(xml, encoding="utf-8")
        typer.echo(f"wrote {output}", err=True)


@design_app.command("show")
def show(
    path: FileArg,
    terrain: TerrainOpt = "flat",
    output: Annotated[str, typer.Option("-o", "--output", help="Output PNG file.")] = "robot.png",
    width: int = 640,
    height: int = 480,
) -> None:
    """Render a design on its terrain to a PNG (offscreen MuJoCo)."""
    from robomorph.shared.compiler import CompileOptions
    from robomorph.shared.compiler.design import compile_design
    from robomorph.shared.compiler.render import render_png

    design, _ = load_design_file(path)
    xml = compile_design(design, terrain, CompileOptions())
    Path(output).write_bytes(render_png(xml, width=width, height=height))
    typer.echo(f"wrote {output}", err=True)
