"""`mujoco.mjx`, imported with its optional-backend notice kept off standard output.

`mujoco.mjx.warp` (mujoco 3.3 and later) prints "Failed to import warp: ..." and
"Failed to import mujoco_warp: ..." with a bare `print` whenever the optional NVIDIA Warp
backend is not installed. RoboMorph runs MJX's JAX backend only, so those two lines are
noise that reads like an error at the top of every command's output. Each module of
`shared.sim` that imports brax or `mujoco.mjx` (brax imports mjx itself) imports this one
first. Anything else printed during the import is passed through unchanged.
"""

from __future__ import annotations

import contextlib
import io
import sys

_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_quietly():
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        from mujoco import mjx
    kept = [line for line in captured.getvalue().splitlines(True) if not line.startswith(_NOTICES)]
    if kept:
        sys.stdout.write("".join(kept))
    return mjx


mjx = _import_quietly()

__all__ = ["mjx"]
