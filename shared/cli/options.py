"""Command-line options made from the run configuration's pydantic fields.

A run option is defined once, as a field of `RunConfig`, `EvolutionConfig` or an
annotated type of `robomorph.shared.runconfig` (`Slots`, `Seeds`): its description is the option's
help, its bounds the option's `min`/`max`, its default the option's. Where the default is
the machine's (`robomorph.shared.runconfig.default_machine_options`), the help says both values.
Choices (terrains, controllers, presets, generators) come from the field's `Literal`
type, which the registries build, and the option's annotation is that type.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Annotated, Any, Optional

import annotated_types
import typer
from pydantic import BaseModel
from pydantic.fields import FieldInfo


def model_field(source: type[BaseModel] | Any, name: str | None = None) -> FieldInfo:
    """`source.model_fields[name]`, or the field an annotated type (`Slots`) declares."""
    if name is not None:
        return source.model_fields[name]
    return FieldInfo.from_annotation(source)


def field_bounds(field: FieldInfo) -> tuple[float | None, float | None]:
    """The field's inclusive bounds (an exclusive bound of an integer field moved by one)."""
    low = high = None
    integer = field.annotation is int or field.annotation == int | None
    for m in field.metadata:
        if isinstance(m, annotated_types.Ge):
            low = m.ge
        elif isinstance(m, annotated_types.Gt):
            low = m.gt + 1 if integer else m.gt
        elif isinstance(m, annotated_types.Le):
            high = m.le
        elif isinstance(m, annotated_types.Lt):
            high = m.lt - 1 if integer else m.lt
    return low, high


def machine_default_help(name: str) -> str:
    """'Default: sac on a GPU, mppi on a CPU.', from `default_machine_options`."""
    from robomorph.shared.runconfig import CPU_EVOLUTION, CPU_RUN, default_machine_options

    gpu = default_machine_options(gpu=True)[name]
    cpu = default_machine_options(gpu=False)[name]
    where = f" at the {CPU_RUN['preset']} preset" if name in CPU_EVOLUTION else ""
    return f"Default: {gpu} on a GPU, {cpu} on a CPU{where}."


def field_option(
    field: FieldInfo,
    *param_decls: str,
    help: str | None = None,
    machine_default: str | None = None,
    **option: Any,
) -> Any:
    """A `typer.Option` for `field`: its description (or `help`) and bounds.

    `machine_default`: the name of a `default_machine_options` value, whose rule the help
    states (the option's own default is then None: the machine decides)."""
    low, high = field_bounds(field)
    text = help if help is not None else (field.description or "")
    if machine_default is not None:
        text = f"{text} {machine_default_help(machine_default)}".strip()
        option.setdefault("show_default", False)
    return typer.Option(*param_decls, help=text, min=low, max=high, **option)


# The options that set a field of the run's configuration, as `run` names them: CLI name
# -> (group, field); group "run" is a RunConfig field, "evolution" an EvolutionConfig one.
CONFIG_OPTIONS: dict[str, tuple[str, str]] = {
    "terrain": ("run", "terrain"),
    "generator": ("evolution", "generator"),
    "generations": ("evolution", "generations"),
    "population": ("evolution", "population"),
    "k": ("evolution", "k"),
    "controller": ("run", "controller"),
    "preset": ("run", "preset"),
    "seed": ("evolution", "seed"),
    "model": ("evolution", "llm_model"),
    "llm_base_url": ("evolution", "llm_base_url"),
    "experiment": ("run", "experiment"),
    "elite_draws": ("evolution", "elite_draws"),
    "proposals_in_flight": ("evolution", "proposals_in_flight"),
}


def config_field(group: str, name: str) -> FieldInfo:
    from robomorph.shared.evolution.config import EvolutionConfig
    from robomorph.shared.runconfig import RunConfig

    return (RunConfig if group == "run" else EvolutionConfig).model_fields[name]


def config_parameters() -> list[inspect.Parameter]:
    """`CONFIG_OPTIONS` as a command's keyword parameters, each None unless given (the
    value then comes from elsewhere: a config file, else the field's default)."""
    params = []
    for cli, (group, name) in CONFIG_OPTIONS.items():
        field = config_field(group, name)
        default = "none" if field.default is None else field.default
        text = f"{field.description or ''} Default: the config file's, else {default}.".strip()
        option = field_option(field, help=text, show_default=False)
        annotation = Annotated[Optional[field.annotation], option]  # noqa: UP045 (a runtime type)
        params.append(
            inspect.Parameter(
                cli, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=annotation
            )
        )
    return params


def with_config_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """`command` with the `CONFIG_OPTIONS` added to its options; it receives those given as
    `config={"run": {field: value}, "evolution": {field: value}}`."""

    @functools.wraps(command)
    def wrapper(**kwargs: Any) -> Any:
        config: dict[str, dict[str, Any]] = {"run": {}, "evolution": {}}
        for cli, (group, name) in CONFIG_OPTIONS.items():
            value = kwargs.pop(cli, None)
            if value is not None:
                config[group][name] = value
        return command(**kwargs, config=config)

    own = [p for p in inspect.signature(command).parameters.values() if p.name != "config"]
    wrapper.__signature__ = inspect.Signature(own + config_parameters())  # type: ignore[attr-defined]
    return wrapper
