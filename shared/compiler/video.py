"""Videos of a recorded rollout: `render_video(xml, qpos_frames, fps) -> bytes`.

The frames are the `qpos` rows of a `robomorph.shared.sim.result.Trajectory`, which belong to the
model `robomorph.shared.sim.model.load_mj_model` compiles from the *evaluation* XML (MuJoCo's
compiler with `fusestatic`): this module loads the XML the same way, so the rows land on
the right joints. Each frame: qpos written, `mj_forward`, one offscreen render with the
compiler's `track` camera (when the model has one, else the free camera).

Encoders:
- MP4 (H.264, yuv420p, `+faststart`, plays in browsers) needs an `ffmpeg` executable:
  the one bundled with the `imageio-ffmpeg` wheel, else `$IMAGEIO_FFMPEG_EXE`, else
  `ffmpeg` on PATH. Without one `render_video(fmt="mp4")` raises CompileError
  `no_video_encoder`; callers then ask for a GIF.
- GIF (looping) with Pillow when installed, else with ffmpeg; with neither, CompileError
  `no_video_encoder`. Above `GIF_MAX_FPS` frames are dropped (real time kept): GIFs are
  ~10 kB a frame at 320x240, MP4s ~0.2 kB.

The GL backend is chosen as in `robomorph.shared.compiler.render` (EGL when headless; CompileError
`no_gl` when none works). MuJoCo is imported on first use. Nothing is written to the
current directory: ffmpeg writes its MP4 into a private temporary directory that is
removed before returning.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from typing import Literal

import numpy as np

from robomorph.shared.compiler.render import (
    _no_gl,
    choose_gl_backend,
    default_camera,
    open_renderer,
)
from robomorph.shared.errors import CompileError

VideoFormat = Literal["mp4", "gif"]
GIF_MAX_FPS = 25.0  # frames dropped above it: half the size at 50 fps, still smooth
GIF_COLORS = 128
_FFMPEG_TIMEOUT_S = 300


def ffmpeg_exe() -> str | None:
    """The ffmpeg executable MP4 encoding uses, or None (see module docstring)."""
    try:
        import imageio_ffmpeg
    except ImportError:
        pass
    else:
        try:
            return imageio_ffmpeg.get_ffmpeg_exe()
        except RuntimeError:  # no bundled binary for this platform, none on PATH
            pass
    env = os.environ.get("IMAGEIO_FFMPEG_EXE")
    if env and shutil.which(env):
        return shutil.which(env)
    return shutil.which("ffmpeg")


def _pillow():
    try:
        from PIL import Image
    except ImportError:
        return None
    return Image


def _no_encoder(what: str) -> CompileError:
    return CompileError(
        f"cannot encode {what}: no ffmpeg executable found (pip install imageio-ffmpeg, "
        "which bundles one, or put ffmpeg on PATH)"
        + (" and Pillow is not installed (pip install Pillow)" if what == "a GIF" else ""),
        code="no_video_encoder",
    )


def _import_mujoco():
    choose_gl_backend()
    try:
        import mujoco
    except ImportError:
        raise
    except Exception as e:  # e.g. MUJOCO_GL=osmesa without libOSMesa: PyOpenGL fails
        raise _no_gl(e) from e
    return mujoco


def _as_frames(qpos_frames, nq: int) -> np.ndarray:
    frames = np.asarray(qpos_frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[0] == 0 or frames.shape[1] != nq:
        raise CompileError(
            f"qpos frames must be a non-empty (frames, nq={nq}) array for this model, got "
            f"shape {frames.shape}; record them on the evaluation XML's model "
            "(robomorph.shared.sim.model.load_mj_model)",
            code="bad_trajectory",
        )
    if not np.all(np.isfinite(frames)):
        raise CompileError("qpos frames contain non-finite values", code="bad_trajectory")
    return frames


def render_frames(
    xml: str,
    qpos_frames: Sequence[Sequence[float]] | np.ndarray,
    *,
    width: int = 320,
    height: int = 240,
    camera: str | int | None = None,
) -> Iterator[np.ndarray]:
    """(height, width, 3) uint8 pictures of `xml`'s model at each qpos row, one by one.

    Raises (on the first `next`) CompileError `no_gl` (no OpenGL backend),
    `mujoco_rejected` (MuJoCo cannot load the XML) or `bad_trajectory` (rows that do not
    have the model's nq values, or non-finite values).
    """
    mujoco = _import_mujoco()
    from robomorph.shared.sim.model import load_mj_model

    try:
        model = load_mj_model(xml)
    except Exception as e:
        raise CompileError(f"MuJoCo rejected the model: {e}", code="mujoco_rejected") from e
    frames = _as_frames(qpos_frames, int(model.nq))
    if camera is None:
        camera = default_camera(mujoco, model)
    # our own model: make the offscreen buffer large enough for the requested size
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
    data = mujoco.MjData(model)
    renderer = open_renderer(mujoco, model, width=width, height=height)
    try:
        for row in frames:
            data.qpos[:] = row
            data.qvel[:] = 0.0
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            yield renderer.render().copy()
    finally:
        renderer.close()


def render_video(
    xml: str,
    qpos_frames: Sequence[Sequence[float]] | np.ndarray,
    fps: float,
    *,
    width: int = 320,
    height: int = 240,
    fmt: VideoFormat = "mp4",
    camera: str | int | None = None,
) -> bytes:
    """A video of `xml`'s model through the qpos rows `qpos_frames`, played at `fps`.

    `xml`: the evaluation XML the trajectory was recorded on (see module docstring).
    `fmt`: "mp4" (H.264; an odd width or height is padded by one pixel, as yuv420p needs
    even sizes) or "gif". Raises CompileError `no_video_encoder` (see module docstring),
    `no_gl`, `mujoco_rejected`, `bad_trajectory` (see `render_frames`),
    `video_encode_failed` (ffmpeg exited with an error: its message is included), or
    ValueError for bad arguments.
    """
    if fmt not in ("mp4", "gif"):
        raise ValueError(f"unknown video format {fmt!r}; valid: mp4, gif")
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if int(width) < 2 or int(height) < 2:
        raise ValueError(f"width and height must be at least 2, got {width}x{height}")
    ffmpeg = ffmpeg_exe()
    image = _pillow() if fmt == "gif" else None
    if ffmpeg is None and image is None:  # before any rendering is paid for
        raise _no_encoder("an MP4" if fmt == "mp4" else "a GIF")
    if fmt == "gif":
        keep = max(1, int(np.ceil(fps / GIF_MAX_FPS - 1e-9)))  # render every keep-th row
        qpos_frames, fps = list(qpos_frames)[::keep], fps / keep
    frames = render_frames(xml, qpos_frames, width=width, height=height, camera=camera)
    if fmt == "gif" and image is not None:
        return _gif_pillow(image, frames, fps)
    return _ffmpeg(ffmpeg, frames, fps, int(width), int(height), fmt)


def _gif_pillow(image, frames: Iterator[np.ndarray], fps: float) -> bytes:
    """A looping GIF, every frame on one palette (from the first, middle and last
    frames): smaller than per-frame palettes, and no colour flicker."""
    rgb = list(frames)
    sample = np.concatenate([rgb[0], rgb[len(rgb) // 2], rgb[-1]], axis=0)
    palette = image.fromarray(sample).quantize(colors=GIF_COLORS, dither=image.Dither.NONE)
    pictures = [image.fromarray(f).quantize(palette=palette, dither=image.Dither.NONE) for f in rgb]
    out = io.BytesIO()
    duration = max(20, int(round(100.0 / fps)) * 10)  # GIF delays are in centiseconds
    pictures[0].save(
        out, format="GIF", save_all=True, append_images=pictures[1:], duration=duration, loop=0
    )
    return out.getvalue()


def _ffmpeg(exe: str, frames: Iterator[np.ndarray], fps: float, w: int, h: int, fmt: str) -> bytes:
    """Pipe raw RGB frames into ffmpeg; read the file it wrote in a private temp dir."""
    if fmt == "mp4":
        codec = [
            "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-c:v", "libx264", "-preset", "veryfast", "-crf", "23",
            "-pix_fmt", "yuv420p", "-movflags", "+faststart",
        ]  # fmt: skip
    else:
        palette = f"palettegen=max_colors={GIF_COLORS}[p];[b][p]paletteuse=dither=none"
        codec = ["-vf", f"split[a][b];[a]{palette}", "-loop", "0"]
    with tempfile.TemporaryDirectory(prefix="robomorph-video-") as tmp:
        path = os.path.join(tmp, f"video.{fmt}")
        log_path = os.path.join(tmp, "ffmpeg.log")
        cmd = [
            exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:.6g}",
            "-i", "pipe:0", "-an", *codec, path,
        ]  # fmt: skip
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log, cwd=tmp
            )
            try:
                try:
                    for f in frames:
                        proc.stdin.write(np.ascontiguousarray(f, np.uint8).tobytes())
                except BrokenPipeError:
                    pass  # ffmpeg died: its log says why
                finally:
                    proc.stdin.close()
                rc = proc.wait(timeout=_FFMPEG_TIMEOUT_S)
            except BaseException:
                proc.kill()
                proc.wait()
                raise
        if rc != 0 or not os.path.exists(path):
            with open(log_path, "rb") as log:
                message = log.read().decode(errors="replace").strip()[-1500:]
            raise CompileError(
                f"ffmpeg could not encode the {fmt} (exit code {rc}): {message}",
                code="video_encode_failed",
            )
        with open(path, "rb") as f:
            return f.read()
