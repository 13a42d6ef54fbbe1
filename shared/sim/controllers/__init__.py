"""Controller registry: every public module in this package is a controller.

A controller module has one public verb, `run(task: Task) -> ControllerRun`
(`shared.sim.task`); its module name is the controller's name in `SimConfig.controller`.
Adding a controller is adding a file here: nothing else changes. Listing the names does
not import the modules (so no JAX is imported by config validation).
"""

from __future__ import annotations

import importlib
import pkgutil

from shared.errors import NotFoundError
from shared.sim.task import Controller


def controller_names() -> tuple[str, ...]:
    return tuple(
        sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))
    )


def get_controller(name: str) -> Controller:
    """The `run` function of controller `name`; NotFoundError lists the valid names."""
    names = controller_names()
    if name not in names:
        raise NotFoundError(
            f"unknown controller {name!r}; valid: {', '.join(names)}", code="unknown_controller"
        )
    module = importlib.import_module(f"{__name__}.{name}")
    return module.run
