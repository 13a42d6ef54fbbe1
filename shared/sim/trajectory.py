"""Recording one evaluation rollout's joint positions, for a video of the controller.

Every controller records rollout 0 of its fitness rollouts (MPPI: its first episode) on
the evaluation model while it scores it, and hands it back as a `Trajectory`
(`robomorph.shared.sim.result`): the reset pose, then the qpos every `stride` control steps while
the rollout is alive, at most `MAX_FRAMES` frames. A non-finite state ends the recording
(the frames before it stay). No JAX, no MuJoCo here: the MJX fitness program keeps its
own buffer (`robomorph.shared.sim.fitness`) and converts it with `trajectory_from_rows`.

The qpos rows belong to the model `robomorph.shared.sim.model.load_mj_model(eval_xml)` compiles;
see `Trajectory` for why a renderer must load the XML that way.
"""

from __future__ import annotations

import math

import numpy as np

from robomorph.shared.sim.result import Trajectory

MAX_FRAMES = 250  # frames per trajectory, the reset pose included
DECIMALS = 5  # qpos rounding: 10 µm, 1e-5 of a quaternion; keeps the JSON small


def stride_for(episode_length: int, max_frames: int = MAX_FRAMES) -> int:
    """Control steps between frames so that an episode of `episode_length` steps, reset
    pose included (episode_length + 1 states), gives at most `max_frames` frames."""
    if max_frames < 1:
        raise ValueError("max_frames must be >= 1")
    return max(1, math.ceil((int(episode_length) + 1) / int(max_frames)))


def frame_count(episode_length: int, stride: int) -> int:
    """Frames of a full-length episode recorded every `stride` steps (t = 0, stride, ...)."""
    return int(episode_length) // int(stride) + 1


def trajectory_from_rows(rows: np.ndarray, *, control_dt: float, stride: int) -> Trajectory | None:
    """A `Trajectory` from (F, nq) qpos rows taken every `stride` control steps; rows from
    the first non-finite one on are dropped (NaN marks "not recorded"). None if no row
    is left."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2:
        raise ValueError(f"expected (frames, nq) qpos rows, got shape {rows.shape}")
    finite = np.all(np.isfinite(rows), axis=1)
    end = int(np.argmin(finite)) if not finite.all() else len(rows)
    rows = np.round(rows[:end], DECIMALS) + 0.0  # + 0.0: no "-0.0" in the JSON
    if len(rows) == 0:
        return None
    return Trajectory(
        fps=1.0 / (float(control_dt) * int(stride)),
        nq=int(rows.shape[1]),
        stride=int(stride),
        qpos=tuple(tuple(float(x) for x in row) for row in rows),
    )


class TrajectoryRecorder:
    """Host-side recorder for one episode stepped from Python (native MuJoCo, MPPI on
    MJX): `reset(qpos)` once, then `step(qpos, ok=...)` after every control step;
    `trajectory()` at the end. A step with `ok=False` (a diverged or non-finite state)
    ends the recording; so does `stop()` (the episode is over)."""

    def __init__(
        self, *, control_dt: float, episode_length: int, max_frames: int = MAX_FRAMES
    ) -> None:
        self.control_dt = float(control_dt)
        self.stride = stride_for(episode_length, max_frames)
        self.max_frames = frame_count(episode_length, self.stride)
        self._rows: list[np.ndarray] = []
        self._t = 0
        self._open = False

    @property
    def recording(self) -> bool:
        return self._open

    def reset(self, qpos: np.ndarray) -> None:
        self._rows, self._t, self._open = [], 0, True
        self._add(qpos)

    def step(self, qpos: np.ndarray, *, ok: bool = True) -> None:
        if not self._open:
            return
        if not ok:
            self._open = False
            return
        self._t += 1
        if self._t % self.stride == 0:
            self._add(qpos)

    def stop(self) -> None:
        self._open = False

    def _add(self, qpos: np.ndarray) -> None:
        row = np.array(qpos, dtype=np.float64, copy=True).ravel()
        if not np.all(np.isfinite(row)) or len(self._rows) >= self.max_frames:
            self._open = False
            return
        self._rows.append(row)

    def trajectory(self) -> Trajectory | None:
        if not self._rows:
            return None
        return trajectory_from_rows(
            np.stack(self._rows), control_dt=self.control_dt, stride=self.stride
        )
