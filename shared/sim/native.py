"""The locomotion task on native MuJoCo (C), for controllers that run on a CPU.

`NativeEnv` mirrors `robomorph.shared.sim.env.LocomotionEnv` step for step: the same action
clipping, n_frames physics steps per control step, head-velocity reward (eq. 1) and
termination rules, on one `MjData`. `NativeRollouts` evaluates many open-loop control
sequences from one state with `mujoco.rollout` in a thread pool (MPPI's planner on a CPU).
No JAX here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from robomorph.shared.sim.config import HealthRule
from robomorph.shared.sim.exact import dot3, ordered_dot
from robomorph.shared.sim.model import LoadedModel, min_head_height

FREE_QPOS, FREE_QVEL = 7, 6
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass
class StepResult:
    obs: np.ndarray
    reward: float
    done: bool
    nonfinite: bool


class NativeEnv:
    """One native episode at a time (see module docstring). Not thread-safe."""

    def __init__(
        self,
        model: LoadedModel,
        *,
        n_frames: int = 4,
        reset_noise_scale: float = 0.05,
        min_head_height_ratio: float = 0.25,
        health_rule: HealthRule = "height",
        min_up_z: float = 0.0,
    ) -> None:
        self.model = model
        self.m = model.mj_model
        self.d = mujoco.MjData(self.m)
        self.n_frames = int(n_frames)
        self.reset_noise_scale = float(reset_noise_scale)
        self.min_head_z = min_head_height(model, min_head_height_ratio, health_rule)
        self.min_up_z = float(min_up_z)
        self.dt = float(self.m.opt.timestep) * self.n_frames

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Rest pose plus uniform noise on hinge angles and all velocities (as the MJX env;
        the random streams differ)."""
        s = self.reset_noise_scale
        qpos = self.m.qpos0.copy()
        qpos[FREE_QPOS:] += rng.uniform(-s, s, self.m.nq - FREE_QPOS)
        qvel = rng.uniform(-s, s, self.m.nv)
        return self.set_state(qpos, qvel)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:] = qpos
        self.d.qvel[:] = qvel
        mujoco.mj_kinematics(self.m, self.d)
        return self.obs()

    def head(self) -> np.ndarray:
        return self.d.site_xpos[self.model.head_site].copy()

    def obs(self) -> np.ndarray:
        rot = self.d.xmat[self.model.root_body].reshape(3, 3)
        d = self.d
        return np.concatenate(
            [
                d.qpos[2:3],
                rot.T @ np.array([0.0, 0.0, -1.0]),
                rot.T @ d.qvel[0:3],
                d.qvel[3:6],
                d.qpos[FREE_QPOS:],
                d.qvel[FREE_QVEL:],
            ]
        )

    def step(self, action: np.ndarray) -> StepResult:
        m, d = self.m, self.d
        x0 = d.site_xpos[self.model.head_site, 0]
        d.ctrl[:] = np.clip(action, -1.0, 1.0)
        bad0 = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
        for _ in range(self.n_frames):
            mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)  # positions of the new state
        # MuJoCo C resets diverging data by itself; the warning counter gives it away.
        diverged = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > bad0
        finite = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))) and not diverged
        head = d.site_xpos[self.model.head_site]
        vx = (head[0] - x0) / self.dt if finite else 0.0
        up_z = dot3(d.xmat[self.model.root_body][6:9], self.model.up_local)  # row z of R
        fallen = head[2] < self.model.ground.fall_line(head[0], self.min_head_z)
        done = (not finite) or fallen or up_z < self.min_up_z
        obs = self.obs() if finite else np.zeros(self.m.nq + self.m.nv - 3)
        return StepResult(obs=obs, reward=float(vx), done=bool(done), nonfinite=not finite)


class NativeRollouts:
    """Returns of open-loop plans from one state, on native MuJoCo threads.

    A plan is (horizon, nu) inputs, each held for `hold` control steps of n_frames
    physics steps. Its return is RoboGrammar's: the head's forward velocity summed over
    physics steps, discounted per plan step, i.e. Σ_j γ^j (x_{j+1} - x_j) / timestep with
    x_j the head's x after j plan steps.
    """

    def __init__(
        self,
        model: LoadedModel,
        *,
        n_frames: int,
        hold: int,
        discount: float,
        threads: int | None = None,
        health: tuple[float, np.ndarray] | None = None,
    ) -> None:
        """`health` = (min head height above the ground, the root's rest-pose up axis):
        with it, `falls`
        says which rollouts of the last `returns` call ended unhealthy (flipped, or the
        head under that height, at the end of a plan step), as `NativeEnv` decides."""
        self.m = model.fresh_model(head_sensor=True)
        self.ground = model.ground
        self.health = health
        self.falls: np.ndarray | None = None
        self.k = int(hold) * int(n_frames)  # physics steps per plan step
        self.discount = float(discount)
        self.timestep = float(self.m.opt.timestep)
        self.nthread = int(threads or os.cpu_count() or 1)
        self.datas = [mujoco.MjData(self.m) for _ in range(self.nthread)]
        self.pool = mj_rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._state = np.zeros(mujoco.mj_stateSize(self.m, _FULL))

    def close(self) -> None:
        self.pool.close()

    def _discounts(self, horizon: int) -> np.ndarray:
        """γ^j, j < horizon, by Python's pow (`robomorph.shared.sim.exact`)."""
        return np.array([self.discount**j for j in range(horizon)])

    def returns(self, m: mujoco.MjModel, d: mujoco.MjData, plans: np.ndarray) -> np.ndarray:
        """(S,) returns of plans (S, H, nu) from the state `d` of model `m` (same dofs as
        the planning model); a diverging rollout gets -inf."""
        mujoco.mj_getState(m, d, self._state, _FULL)
        n, horizon, _ = plans.shape
        nstep = horizon * self.k + 1  # one extra step: sensors report the pre-step state
        control = np.repeat(plans, self.k, axis=1)
        control = np.concatenate([control, control[:, -1:]], axis=1)
        state, sensor = self.pool.rollout(
            self.m,
            self.datas,
            np.repeat(self._state[None], n, 0),
            np.ascontiguousarray(control),
            nstep=nstep,
            initial_warmstart=np.repeat(d.qacc_warmstart[None], n, 0),
        )
        x = sensor[:, :: self.k, 0]  # (S, H+1): head x after 0, K, 2K, ... physics steps
        if self.health is not None:
            min_z, up_local = self.health
            z = sensor[:, self.k :: self.k, 2]  # (S, H): head z after each plan step
            line = self.ground.fall_line(sensor[:, self.k :: self.k, 0], min_z)
            q = state[
                :, self.k - 1 :: self.k, 4:8
            ]  # root quaternion after each (state[t]: after step t+1)
            w, qx, qy, qz = (q[..., i] for i in range(4))
            row_z = np.stack([2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx),
                              1 - 2 * (qx * qx + qy * qy)], axis=-1)  # fmt: skip
            up_z = row_z @ up_local / np.maximum(np.sum(q * q, axis=-1), 1e-12)
            self.falls = np.any((z < line) | (up_z < 0.0), axis=1)
        gains = np.diff(x, axis=1) / self.timestep
        ret = ordered_dot(self._discounts(horizon), gains.T)  # robomorph.shared.sim.exact
        t_end = state[:, -1, 0]  # time stops advancing in a diverged rollout
        diverged = t_end < self._state[0] + (nstep - 0.5) * self.timestep
        return np.where(diverged | ~np.isfinite(ret), -np.inf, ret)
