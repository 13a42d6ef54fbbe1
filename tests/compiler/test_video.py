"""Videos of a recorded rollout (`robomorph.shared.compiler.video.render_video`): MP4 and GIF bytes
of the compiler's XML, frames that follow the qpos rows, and the errors without an
encoder or an OpenGL backend. Rendering runs in this process (tests/conftest.py picks
the GL backend before mujoco is imported), except the no-GL check, which needs a fresh
interpreter."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robomorph.shared.compiler import CompileOptions, compile_links
from robomorph.shared.compiler import video as video_mod
from robomorph.shared.compiler.video import render_frames, render_video
from robomorph.shared.errors import CompileError
from tests.sim.designs import links_for

ROOT = Path(__file__).resolve().parents[2]
W, H = 160, 120


@pytest.fixture(scope="module")
def walker():
    """(evaluation XML, qpos rows): the flat-terrain walker striding forward, 8 frames."""
    from robomorph.shared.sim.model import load_mj_model

    links = list(links_for("flat"))
    xml = compile_links(links, "flat", CompileOptions(self_collisions=True))
    m = load_mj_model(xml)
    rows = []
    for k in range(8):
        q = m.qpos0.copy()
        q[0] += 0.05 * k  # forward: the tracking camera follows, the floor slides by
        q[7:] += 0.6 * np.sin(0.8 * k + np.arange(m.nq - 7))  # legs swing
        rows.append(q)
    return xml, np.array(rows)


def _mp4_boxes(data: bytes) -> list[bytes]:
    """Top-level ISO-BMFF box types."""
    boxes, pos = [], 0
    while pos + 8 <= len(data):
        size = int.from_bytes(data[pos : pos + 4], "big")
        boxes.append(data[pos + 4 : pos + 8])
        if size < 8:
            break
        pos += size
    return boxes


def test_frames_follow_the_qpos_rows(walker):
    xml, rows = walker
    frames = list(render_frames(xml, rows, width=W, height=H))
    assert len(frames) == len(rows)
    assert all(f.shape == (H, W, 3) and f.dtype == np.uint8 for f in frames)
    assert frames[0].std() > 5  # not blank
    diffs = [
        np.abs(a.astype(int) - b.astype(int)).mean()
        for a, b in zip(frames[:-1], frames[1:], strict=True)
    ]
    assert min(diffs) > 0.5  # every frame differs from the last: the robot moves
    same = list(render_frames(xml, rows[:1], width=W, height=H))[0]
    assert np.array_equal(same, frames[0])  # deterministic


def test_mp4_is_h264_with_one_frame_per_row(walker, tmp_path):
    xml, rows = walker
    data = render_video(xml, rows, 50.0, width=W, height=H, fmt="mp4")
    assert data[4:8] == b"ftyp"
    boxes = _mp4_boxes(data)
    assert boxes.index(b"moov") < boxes.index(b"mdat")  # +faststart: streams in a browser
    assert b"avc1" in data  # H.264
    path = tmp_path / "walk.mp4"
    path.write_bytes(data)
    try:
        import imageio_ffmpeg
    except ImportError:
        return
    n, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert n == len(rows) and seconds == pytest.approx(len(rows) / 50.0, abs=0.03)


def test_mp4_pads_odd_sizes(walker):
    xml, rows = walker
    data = render_video(xml, rows[:2], 10.0, width=W + 1, height=H - 1, fmt="mp4")
    assert data[4:8] == b"ftyp"


def test_gif_loops_in_real_time(walker):
    from PIL import Image  # a declared dependency (the mujoco extra)

    xml, rows = walker
    data = render_video(xml, rows, 50.0, width=W, height=H, fmt="gif")
    assert data[:6] == b"GIF89a"
    gif = Image.open(io.BytesIO(data))
    # 50 fps is above GIF_MAX_FPS (25): every other row, 40 ms a frame, still real time
    assert gif.n_frames == len(rows) // 2 and gif.info["duration"] == 40
    assert gif.info["loop"] == 0
    pictures = []
    for i in range(gif.n_frames):
        gif.seek(i)
        pictures.append(np.asarray(gif.convert("RGB"), dtype=int))
    assert pictures[0].shape == (H, W, 3)
    assert np.abs(pictures[0] - pictures[-1]).mean() > 0.5


def test_gif_without_pillow_uses_ffmpeg(walker, monkeypatch):
    monkeypatch.setattr(video_mod, "_pillow", lambda: None)
    xml, rows = walker
    data = render_video(xml, rows[:3], 10.0, width=W, height=H, fmt="gif")
    assert data[:6] == b"GIF89a"


def test_no_encoder_is_a_clear_error(walker, monkeypatch):
    monkeypatch.setattr(video_mod, "ffmpeg_exe", lambda: None)
    monkeypatch.setattr(video_mod, "_pillow", lambda: None)
    xml, rows = walker
    for fmt in ("mp4", "gif"):
        with pytest.raises(CompileError) as e:
            render_video(xml, rows, 50.0, fmt=fmt)
        assert e.value.code == "no_video_encoder" and "imageio-ffmpeg" in e.value.message


def test_bad_arguments(walker):
    xml, rows = walker
    with pytest.raises(CompileError) as e:
        render_video(xml, rows[:, :-1], 50.0, fmt="gif")
    assert e.value.code == "bad_trajectory" and "nq=" in e.value.message
    with pytest.raises(CompileError) as e:
        render_video(xml, np.full_like(rows, np.nan), 50.0, fmt="gif")
    assert e.value.code == "bad_trajectory"
    with pytest.raises(CompileError) as e:
        render_video("<mujoco><worldbody>", rows, 50.0, fmt="gif")
    assert e.value.code == "mujoco_rejected"
    with pytest.raises(ValueError, match="format"):
        render_video(xml, rows, 50.0, fmt="webm")
    with pytest.raises(ValueError, match="fps"):
        render_video(xml, rows, 0.0)


SCRIPT = """
import json, sys
import numpy as np
from robomorph.shared.compiler import compile_links
from robomorph.shared.compiler.video import render_video
from robomorph.shared.errors import CompileError
from robomorph.shared.sim.model import load_mj_model
from tests.sim.designs import links_for
xml = compile_links(list(links_for("wheels")), "flat")
rows = np.stack([load_mj_model(xml).qpos0] * 2)
try:
    render_video(xml, rows, 10.0, fmt=sys.argv[1])
    print(json.dumps({"ok": True}))
except CompileError as e:
    print(json.dumps({"ok": False, "code": e.code, "message": e.message}))
"""


def test_missing_gl_backend_raises_no_gl():
    """GLFW without a display: `no_gl` (MuJoCo would abort the process if it tried)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "glfw"
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        env.pop(var, None)
    fmt = "gif"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, fmt], cwd=ROOT, env=env, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not result["ok"] and result["code"] == "no_gl", result
    assert "MUJOCO_GL=egl" in result["message"]
