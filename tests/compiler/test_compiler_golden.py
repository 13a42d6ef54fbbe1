"""Golden MJCF files: the compiler's exact output for two designs.

A change to the XML shows up here as a diff. If it is intended, regenerate with

    ROBOMORPH_UPDATE_GOLDEN=1 .venv/bin/pytest tests/compiler/test_compiler_golden.py

and review the diff of tests/compiler/golden/ before committing.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from robomorph.shared.compiler import CompileOptions, compile_links

GOLDEN = Path(__file__).parent / "golden"
CASES = {
    # The frozen-lake README design on its terrain, self-collisions on.
    "frozen_frozen_selfcoll.xml": ("frozen", "frozen", CompileOptions(self_collisions=True)),
    # The same with torque motors: byte for byte the compiler's output before joints
    # became position servos by default.
    "frozen_frozen_selfcoll_torque.xml": (
        "frozen",
        "frozen",
        CompileOptions(self_collisions=True, actuation="torque"),
    ),  # fmt: skip
    # The wheeled quadruped on ridges: wheel colliders, velocity servos, MJX numerics.
    "wheels_ridged.xml": ("wheels", "ridged", CompileOptions()),
}


@pytest.mark.parametrize("filename", sorted(CASES))
def test_golden(filename, get_links):
    design, terrain, options = CASES[filename]
    xml = compile_links(get_links(design), terrain, options)
    path = GOLDEN / filename
    if os.environ.get("ROBOMORPH_UPDATE_GOLDEN") == "1":
        path.write_text(xml, encoding="utf-8")
    assert path.exists(), f"missing {path}; run with ROBOMORPH_UPDATE_GOLDEN=1"
    expected = path.read_text(encoding="utf-8")
    assert xml == expected, f"{filename} changed; see {__name__} to regenerate"
