"""Offscreen pictures of a compiled model: `render_png(xml) -> bytes`.

Headless rendering needs an OpenGL backend chosen through the `MUJOCO_GL` environment
variable *before* `mujoco` is first imported:

- `MUJOCO_GL=egl`: EGL (a GPU driver, or Mesa's software EGL, `libegl1` +
  `libgl1-mesa-dri` on Debian). Works on this project's machines.
- `MUJOCO_GL=osmesa`: OSMesa software rendering; needs the Debian package `libosmesa6`.
- `MUJOCO_GL=glfw` (MuJoCo's default): needs a display.

With `MUJOCO_GL=osmesa` but no libOSMesa, even `import mujoco` fails (PyOpenGL raises
AttributeError); `render_png` reports that as `no_gl` too. If `mujoco` has not been
imported yet, `MUJOCO_GL` is unset and there is no display
(`DISPLAY`/`WAYLAND_DISPLAY`), `render_png` sets `MUJOCO_GL=egl` for this process before
importing it. A missing or failing backend raises `CompileError` with code `no_gl`.
"""

from __future__ import annotations

import os
import struct
import sys
import zlib

import numpy as np

from robomorph.shared.errors import CompileError

_GL_HINT = (
    "set MUJOCO_GL=egl (EGL: a GPU driver or Mesa's libegl1) or MUJOCO_GL=osmesa "
    "(software rendering, Debian package libosmesa6) before mujoco is imported"
)


def _no_gl(e: BaseException) -> CompileError:
    backend = os.environ.get("MUJOCO_GL", "") or "glfw (default)"
    return CompileError(
        f"no OpenGL backend for offscreen rendering (MUJOCO_GL={backend}: "
        f"{type(e).__name__}: {e}); {_GL_HINT}",
        code="no_gl",
    )


def choose_gl_backend() -> None:
    """Headless Linux: default MuJoCo to EGL. Must run before `mujoco` is imported (the
    CLI calls it first thing), because MuJoCo picks its GL backend at import."""
    if "mujoco" in sys.modules or os.environ.get("MUJOCO_GL"):
        return
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        os.environ["MUJOCO_GL"] = "egl"


def default_camera(mujoco, model) -> str | int:
    """The compiler's tracking camera where the model has one, else the free camera."""
    return "track" if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0 else -1


def open_renderer(mujoco, model, *, width: int, height: int):
    """An offscreen `mujoco.Renderer`, or CompileError("no_gl") saying what to set."""
    backend = os.environ.get("MUJOCO_GL", "") or "glfw"
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # GLFW without a display makes MuJoCo abort the process: refuse before trying
        raise _no_gl(RuntimeError("GLFW needs a display and there is none"))
    try:
        return mujoco.Renderer(model, height=int(height), width=int(width))
    except ValueError:
        raise  # image larger than the offscreen buffer: a caller error, not a GL problem
    except Exception as e:  # ImportError, RuntimeError, mujoco.FatalError, AttributeError
        raise _no_gl(e) from e


def encode_png(rgb: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 image as PNG bytes (no dependency beyond zlib)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {rgb.shape}")
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )


def render_rgb(
    xml: str,
    *,
    width: int = 640,
    height: int = 480,
    camera: str | int | None = None,
    qpos: np.ndarray | None = None,
) -> np.ndarray:
    """Render the model's rest pose (or `qpos`) to an (H, W, 3) uint8 array.

    `camera`: a camera name or id; None uses the compiler's `track` camera when the model
    has one, else MuJoCo's free camera.
    """
    choose_gl_backend()
    try:
        import mujoco
    except ImportError:
        raise
    except Exception as e:  # e.g. MUJOCO_GL=osmesa without libOSMesa: PyOpenGL fails
        raise _no_gl(e) from e

    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except Exception as e:
        raise CompileError(f"MuJoCo rejected the model: {e}", code="mujoco_rejected") from e
    data = mujoco.MjData(model)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    if camera is None:
        camera = default_camera(mujoco, model)
    renderer = open_renderer(mujoco, model, width=width, height=height)
    try:
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()
    finally:
        renderer.close()


def render_png(
    xml: str,
    *,
    width: int = 640,
    height: int = 480,
    camera: str | int | None = None,
    qpos: np.ndarray | None = None,
) -> bytes:
    """A PNG picture of the model (see `render_rgb`). Raises CompileError `no_gl` when no
    OpenGL backend works, `mujoco_rejected` when MuJoCo cannot load the XML."""
    return encode_png(render_rgb(xml, width=width, height=height, camera=camera, qpos=qpos))
