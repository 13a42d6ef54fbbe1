"""Offscreen pictures. Rendering needs an OpenGL backend chosen before `mujoco` is
imported, so the GL paths run in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from robomorph.shared.compiler.render import encode_png

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import json, sys
from robomorph.shared.compiler import compile_links
from robomorph.shared.compiler.render import render_png
from robomorph.shared.errors import CompileError
from robomorph.shared.grammar import applicable_matches, apply_rule, build_links, initial_graph, load_grammar
g = load_grammar(); gr = initial_graph(g)
for i in [0, 7, 1, 1, 6, 10, 10, 2, 3, 2, 16, 8, 20, 16, 8, 20]:
    r = g.rules[i]; gr = apply_rule(g, r, gr, applicable_matches(r, gr)[0])
xml = compile_links(build_links(gr), "ridged")
try:
    png = render_png(xml, width=160, height=120)
    open(sys.argv[1], "wb").write(png)
    print(json.dumps({"ok": True}))
except CompileError as e:
    print(json.dumps({"ok": False, "code": e.code, "message": e.message}))
"""


def _render_in_subprocess(tmp_path, mujoco_gl: str | None) -> tuple[dict, Path]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if mujoco_gl is not None:
        env["MUJOCO_GL"] = mujoco_gl
    env.pop("DISPLAY", None)
    out = tmp_path / "robot.png"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out)], cwd=ROOT, env=env, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), out


def _decode_png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        n = int.from_bytes(data[pos : pos + 4], "big")
        tag, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        if tag == b"IHDR":
            size = (int.from_bytes(body[4:8], "big"), int.from_bytes(body[:4], "big"))
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    h, w = size
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(raw[:, 0] == 0)  # filter type none
    return raw[:, 1:].reshape(h, w, 3)


def test_encode_png_roundtrip():
    img = (np.arange(4 * 5 * 3) % 256).astype(np.uint8).reshape(4, 5, 3)
    assert np.array_equal(_decode_png(encode_png(img)), img)


@pytest.mark.parametrize("backend", [None, "egl"], ids=["auto", "egl"])
def test_render_png(tmp_path, backend):
    result, out = _render_in_subprocess(tmp_path, backend)
    # scripts/test provides a backend (EGL, or OSMesa from libosmesa6): rendering must work
    assert result["ok"], result
    img = _decode_png(out.read_bytes())
    assert img.shape == (120, 160, 3)
    assert img.std() > 5  # not a blank frame


@pytest.mark.parametrize("backend", ["glfw"])
def test_missing_backend_raises_no_gl(tmp_path, backend, monkeypatch):
    """GLFW without a display: the error says what to set or install."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result, out = _render_in_subprocess(tmp_path, backend)
    assert not result["ok"]
    assert result["code"] == "no_gl"
    for hint in ("MUJOCO_GL=egl", "MUJOCO_GL=osmesa", "libosmesa6"):
        assert hint in result["message"]
