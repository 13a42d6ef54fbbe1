"""Simulation test fixtures. Importing `robomorph.shared.sim` first sets its XLA CPU flag before any
JAX computation starts. The persistent compilation cache is the test run's own
(tests/conftest.py): nothing is read from or written to ~/.cache
(tests/sim/test_runtime.py and test_model_in_state.py check the cache itself, each in a
directory of its own)."""

from __future__ import annotations

import pytest

import robomorph.shared.sim  # noqa: F401  (XLA flags before JAX starts)
from tests.sim.designs import design_xml

REFERENCE = ("flat", "flat")  # RoboGrammar's best flat-terrain walker, on flat ground


@pytest.fixture(scope="session")
def reference_xmls() -> tuple[str, str]:
    """(training XML: self-collisions off, evaluation XML: on) of the reference design."""
    name, terrain = REFERENCE
    return (
        design_xml(name, terrain, self_collisions=False),
        design_xml(name, terrain, self_collisions=True),
    )
