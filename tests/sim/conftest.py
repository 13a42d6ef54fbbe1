"""Simulation test fixtures. Importing `shared.sim` first sets its XLA CPU flag before any
JAX computation starts; the persistent compilation cache is off so timings are cold and
nothing is written to ~/.cache (tests/sim/test_runtime.py checks the cache itself)."""

from __future__ import annotations

import os

os.environ.setdefault("ROBOMORPH_JAX_CACHE", "off")

import pytest  # noqa: E402

import shared.sim  # noqa: E402,F401  (XLA flags before JAX starts)
from tests.sim.designs import design_xml  # noqa: E402

REFERENCE = ("flat", "flat")  # RoboGrammar's best flat-terrain walker, on flat ground


@pytest.fixture(scope="session")
def reference_xmls() -> tuple[str, str]:
    """(training XML: self-collisions off, evaluation XML: on) of the reference design."""
    name, terrain = REFERENCE
    return (
        design_xml(name, terrain, self_collisions=False),
        design_xml(name, terrain, self_collisions=True),
    )
