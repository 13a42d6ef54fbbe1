"""`mujoco.mjx`, imported with its optional-backend notice kept off standard output.

`mujoco.mjx.warp` (seen with mujoco-mjx 3.17 and mujoco 4.0) prints "Failed to import
warp: ..." and "Failed to import mujoco_warp: ..." with a bare `print` whenever the
optional NVIDIA Warp backend is not installed. RoboMorph runs MJX's JAX backend only, so
those two lines are noise that reads like an error at the top of every command's output.
Each module of `robomorph.shared.sim` that imports brax or `mujoco.mjx` (brax imports mjx itself)
imports this one first. Anything else printed during the import, failed or not, is passed
through unchanged.
"""

from __future__ import annotations

import contextlib
import io
import sys

_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_quietly():
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            from mujoco import mjx
    finally:  # what the import said is passed on even when it fails
        lines = captured.getvalue().splitlines(True)
        sys.stdout.write("".join(line for line in lines if not line.startswith(_NOTICES)))
    return mjx


mjx = _import_quietly()

__all__ = ["mjx"]
