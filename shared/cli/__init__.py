"""The `robomorph` command line.

Design tools, evaluation and embedded runs live here; `services` and `workers` add
their commands (`serve`, `worker`, ...) through the `robomorph.commands` entry-point
group, so this package never imports them. Every error is one readable line.
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import entry_points

import typer

from robomorph.shared.errors import RoboMorphError

app = typer.Typer(
    name="robomorph",
    help="Evolve robot bodies: grammar designs, MuJoCo/MJX fitness, LLM or offline search.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


FITNESS_HELP = (
    "T_i in eq. 2: 'rollout' (the paper) divides each rollout by its own length, so a fall "
    "scores the speed it had; 'episode' divides by the episode length, so a dive forward "
    "scores little; 'survival' also multiplies by the share of the episode the rollout "
    "lasted, so a lunge that falls early scores almost nothing."
)


DETERMINISTIC_HELP = (
    "Repeatable GPU trainings (XLA's deterministic ops): one design and seed train to the "
    "same fitness every time, at ~15 % more training time. CPU trainings repeat anyway."
)

SIM_HELP = (
    "A simulation setting on top of the preset, KEY=VALUE; repeat for more. KEY is a "
    "setting or section.setting of robomorph.shared.simconfig (mppi.episodes=3: fitness over three "
    "MPPI episodes; num_timesteps=200000); the API's sim_overrides."
)


SimValue = bool | int | float | str | list[int | float]


def sim_settings(pairs: list[str] | None) -> dict[str, SimValue]:
    """The `--sim KEY=VALUE` options as sim_overrides: a value is read as JSON where it
    is a number, true/false or a list of numbers (`terrain_scan=[0,0.1]`,
    `hidden_layers=[64,64]`), else kept as the word it is. Checked against a preset by
    `robomorph.shared.simconfig.checked_preset`, not here."""
    import json

    settings: dict[str, SimValue] = {}
    for pair in pairs or []:
        key, sep, raw = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise RoboMorphError(f"--sim takes KEY=VALUE, not {pair!r}", code="bad_arguments")
        if key == "fitness_per":
            raise RoboMorphError("--sim fitness_per: use --fitness", code="bad_arguments")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        numbers = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
        if not (numbers or isinstance(value, bool | int | float | str)):
            raise RoboMorphError(
                f"--sim {key}: a number, true/false, a list of numbers or a word, not {raw!r}",
                code="bad_arguments",
            )
        settings[key] = value
    return settings


def _register() -> None:
    from robomorph.shared.cli import design  # noqa: F401  (registers the `design` group)

    for optional in (
        "robomorph.shared.cli.evaluate",
        "robomorph.shared.cli.prompt",
        "robomorph.shared.cli.run",
        "robomorph.shared.cli.report",
        "robomorph.shared.cli.recheck",
        "robomorph.shared.cli.video",
    ):
        try:
            __import__(optional)
        except ModuleNotFoundError as exc:
            if exc.name != optional:
                raise
    for ep in entry_points(group="robomorph.commands"):
        ep.load()(app)


def main(argv: list[str] | None = None) -> int:
    from robomorph.shared.compiler.render import choose_gl_backend

    choose_gl_backend()  # before anything imports mujoco; child processes inherit it
    _register()
    try:
        # the exit status typer returns where a command ends early (130: Ctrl-C)
        rc = app(args=argv, standalone_mode=False)
    except RoboMorphError as exc:
        typer.echo(f"error: {exc.one_line()}", err=True)
        return 2
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 130
    except Exception as exc:  # click usage errors and the unexpected: one line, no traceback
        import click

        click_errors: tuple[type, ...] = (click.ClickException,)
        try:  # typer may bundle its own click
            from typer._click.exceptions import ClickException as TyperClickException

            click_errors += (TyperClickException,)
        except ImportError:
            pass
        if isinstance(exc, click_errors):  # a usage error: one line, like every other error
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            typer.echo(f"error: {exc.format_message()}{hint}", err=True)
            return exc.exit_code
        if os.environ.get("ROBOMORPH_DEBUG"):
            raise
        typer.echo(
            f"error: internal: {type(exc).__name__}: {exc} (set ROBOMORPH_DEBUG=1 for a traceback)",
            err=True,
        )
        return 1
    if rc == 130:
        typer.echo("interrupted", err=True)
    return rc if isinstance(rc, int) else 0


def console() -> None:
    """Console-script entry point."""
    sys.exit(main())
