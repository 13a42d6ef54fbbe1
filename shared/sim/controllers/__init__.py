"""Controller registry: every public module in this package is a controller.

A controller module has one public verb, `run(task: Task) -> ControllerRun`
(`robomorph.shared.sim.task`); its module name is the controller's name in `SimConfig.controller`.
Adding a controller is adding a file here: nothing else changes. Listing the names
(`robomorph.shared.simconfig.controller_names`) reads this directory and imports none of its modules,
so validating a config imports neither JAX nor `robomorph.shared.sim`.
"""

from __future__ import annotations

import importlib

from robomorph.shared.errors import NotFoundError
from robomorph.shared.sim.task import Controller
from robomorph.shared.simconfig import controller_names

__all__ = ["controller_names", "get_controller"]


def get_controller(name: str) -> Controller:
    """The `run` function of controller `name`; NotFoundError lists the valid names."""
    names = controller_names()
    if name not in names:
        raise NotFoundError(
            f"unknown controller {name!r}; valid: {', '.join(names)}", code="unknown_controller"
        )
    module = importlib.import_module(f"{__name__}.{name}")
    return module.run
