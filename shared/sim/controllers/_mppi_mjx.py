"""MPPI's MJX engine: batched planning rollouts and the executed episode on MJX.
Private module of `mppi` (not a controller)."""

from __future__ import annotations

from robomorph.shared.sim._mjx import mjx  # before brax: keeps mjx's warp notice quiet

# isort: split
import jax
import jax.numpy as jnp
import numpy as np

from robomorph.shared.sim import compat
from robomorph.shared.sim.controllers._mppi_planner import fall_aware, planner_health, run_episode
from robomorph.shared.sim.env import LocomotionEnv, put_model, quat_to_mat
from robomorph.shared.sim.model import LoadedModel
from robomorph.shared.sim.result import Trajectory
from robomorph.shared.sim.task import Task
from robomorph.shared.sim.trajectory import TrajectoryRecorder


class MjxRollouts:
    """Returns of open-loop plans from one state: `vmap` over plans of a `scan` over plan
    steps of a `scan` over physics steps, jitted once per sample count. Same definition
    as `NativeRollouts`: Σ_j γ^j (x_{j+1} - x_j) / timestep, x_j the head's x."""

    def __init__(
        self,
        model: LoadedModel,
        *,
        n_frames: int,
        hold: int,
        discount: float,
        health: tuple[float, np.ndarray] | None = None,
    ) -> None:
        """`health` as `NativeRollouts`' (then `falls` is set by each `returns`)."""
        self.mx = put_model(model)
        self.falls: np.ndarray | None = None
        self.health = health
        min_z, up_local = health if health is not None else (0.0, np.zeros(3))
        up_local = jnp.asarray(up_local, jnp.float32)
        m = model.mj_model
        self.k = int(hold) * int(n_frames)
        self.timestep = float(m.opt.timestep)
        self.discount = float(discount)
        head_on_root = int(m.site_bodyid[model.head_site]) == model.root_body
        offset = jnp.asarray(m.site_pos[model.head_site], jnp.float32)
        site = model.head_site

        def head_and_up(d: mjx.Data) -> tuple[jax.Array, jax.Array]:
            """The head's position and the z of the root's rest-pose up axis."""
            rot = quat_to_mat(d.qpos[3:7])
            head = (
                d.qpos[0:3] + rot @ offset
                if head_on_root
                else mjx.kinematics(self.mx, d).site_xpos[site]
            )
            return head, (rot @ up_local)[2]

        def returns(qpos, qvel, warmstart, plans):
            d0 = mjx.make_data(self.mx).replace(qpos=qpos, qvel=qvel, qacc_warmstart=warmstart)
            x0 = head_and_up(d0)[0][0]

            def one(plan):
                def plan_step(d, u):
                    d = d.replace(ctrl=u)
                    d, _ = jax.lax.scan(lambda d, _: (mjx.step(self.mx, d), None), d, None, self.k)
                    head, up_z = head_and_up(d)
                    low = head[2] < model.ground.fall_line(head[0], min_z, jnp)
                    return d, (head[0], low | (up_z < 0.0))

                _, (xs, down) = jax.lax.scan(plan_step, d0, plan)
                gains = jnp.diff(jnp.concatenate([x0[None], xs])) / self.timestep
                ret = gains @ (self.discount ** jnp.arange(plan.shape[0]))
                return jnp.where(jnp.isfinite(ret), ret, -jnp.inf), jnp.any(down)

            return jax.vmap(one)(plans)

        self._returns = jax.jit(returns)

    def returns(self, d: mjx.Data | object, plans: np.ndarray) -> np.ndarray:
        """`d` has qpos, qvel and qacc_warmstart (an mjx.Data or a native MjData)."""
        out, falls = self._returns(
            jnp.asarray(d.qpos, jnp.float32),
            jnp.asarray(d.qvel, jnp.float32),
            jnp.asarray(d.qacc_warmstart, jnp.float32),
            jnp.asarray(plans, jnp.float32),
        )
        if self.health is not None:
            self.falls = np.asarray(falls, bool)
        return np.asarray(out, np.float64)


def run_mjx_episodes(
    task: Task, *, on_plan
) -> tuple[list[float], list[int], list[bool], Trajectory | None]:
    """MPPI episodes with planning and execution on MJX (one episode at a time): returns,
    lengths, diverged flags, and the first episode's recorded qpos."""
    compat.install()
    c, cfg = task.config, task.config.mppi
    env = LocomotionEnv(task.eval_model, **c.env_kwargs())
    planner = MjxRollouts(
        task.train_model, n_frames=c.n_frames, hold=cfg.hold_steps, discount=cfg.discount,
        health=planner_health(c, task.train_model),
    )  # fmt: skip
    reset, env_step = jax.jit(env.reset), jax.jit(env.step)
    current = {}  # the episode's env state
    recorder = TrajectoryRecorder(control_dt=env.dt, episode_length=c.episode_length)

    def step(u: np.ndarray) -> tuple[float, bool, bool]:
        s = env_step(current["state"], jnp.asarray(u, jnp.float32))
        current["state"] = s
        bad = bool(s.metrics["nonfinite"] > 0)
        if recorder.recording:  # one more device-to-host copy per step, episode 0 only
            recorder.step(np.asarray(s.pipeline_state.qpos), ok=not bad)
        return float(s.reward), bool(s.done > 0), bad

    def plan_returns(plans: np.ndarray) -> np.ndarray:
        return planner.returns(current["state"].pipeline_state, plans)

    returns, lengths, bad = [], [], []
    for e in range(cfg.episodes):
        rng = np.random.default_rng([task.seed, e])
        current["state"] = reset(jax.random.PRNGKey(int(rng.integers(2**31))))
        if e == 0:  # the first scored episode is the one recorded
            recorder.reset(np.asarray(current["state"].pipeline_state.qpos))
        else:
            recorder.stop()
        ret, n, b = run_episode(
            step, fall_aware(plan_returns, planner), nu=env.action_size, cfg=cfg, episode_length=c.episode_length,
            rng=rng, on_plan=on_plan,
        )  # fmt: skip
        returns.append(ret), lengths.append(n), bad.append(b)
    return returns, lengths, bad, recorder.trajectory()
