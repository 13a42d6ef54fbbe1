"""The names of the controllers, read from the `controllers` package's directory.

Listing them imports nothing from that package (its modules import JAX, and its `__init__`
imports `task`, which imports `config`): `SimConfig` validates a controller's name through
this module without an import circle, and `controllers.get_controller` uses the same list.
"""

from __future__ import annotations

import pkgutil
from pathlib import Path

CONTROLLERS_DIR = Path(__file__).with_name("controllers")


def controller_names() -> tuple[str, ...]:
    """Every public module of `controllers/` (a leading underscore marks a helper)."""
    modules = pkgutil.iter_modules([str(CONTROLLERS_DIR)])
    return tuple(sorted(m.name for m in modules if not m.name.startswith("_")))
