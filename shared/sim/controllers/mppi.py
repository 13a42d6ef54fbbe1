"""RoboGrammar's MPPI model-predictive controller (ROBOGRAMMAR.md §4), no learning.

Each plan step (one input held for `hold_steps` control steps) the planner samples input
sequences around its current plan, rolls every one out from the current state for
`horizon` plan steps, and replaces the plan by the average of the samples weighted by
exp(kappa (R_k - max R)); the first input is applied, then plan and history shift left
(a zero input enters at the end). As RoboGrammar: 512 samples for the first plan, then 64;
kappa 1; discount 0.99 per plan step; no value function; returns are the head's forward
velocity summed over physics steps (RoboGrammar sums its reward per simulation step).

Sampler (RoboGrammar's DefaultInputSampler): even-indexed samples continue the last
`horizon` applied inputs periodically, with period (k/2) mod (H/2) + H/2 + 1, blended in
linearly (t = (j+1)/H) over the current plan, plus noise of std `history_noise`; odd ones
are the current plan plus noise of std `warm_start_noise`. The i.i.d. Gaussian noise is
smoothed by RoboGrammar's 5-tap FIR filter (passband < 2 Hz at 15 Hz). The inputs are
the actuators' controls, the learners' action space: joint-angle targets of the position
servos by default (`SimConfig.actuation`; RoboGrammar plans targets too), normalised
torques under `torque`; samples are clipped to [-1, 1] (RoboGrammar's joint targets were
unbounded).

Beyond RoboGrammar (`mppi.avoid_falls`, on by default): a sampled plan whose rollout ends
the episode by the task's health rule (a flip, or the head under its threshold, checked
at the end of each plan step) gets no weight, unless every sample does; RoboGrammar's
episodes never end, ours do, and without it the frozen design planned itself onto its
back (docs/results.md, "Joint actuation").

Two rollout engines behind one planner: batched MJX rollouts (`vmap` over samples of a
`scan` over physics steps, jitted: the accelerator path) and, on a CPU, native MuJoCo
(`mujoco.rollout` in a thread pool), much faster there. `backend="auto"` picks native when
JAX's default device is a CPU. Planning uses the training model (self-collisions off, as
the learners train); the executed episodes that make up the fitness run on the evaluation
model. The fitness is eq. 2 over `mppi.episodes` closed-loop episodes; the first one's
qpos is recorded for a video (`ControllerRun.trajectory`).
"""

from __future__ import annotations

import time

import numpy as np

from robomorph.shared.sim.config import MPPIConfig
from robomorph.shared.sim.controllers._mppi_planner import fall_aware, planner_health, run_episode
from robomorph.shared.sim.native import NativeEnv, NativeRollouts
from robomorph.shared.sim.task import ControllerRun, Task
from robomorph.shared.sim.trajectory import TrajectoryRecorder


def resolve_backend(cfg: MPPIConfig) -> str:
    if cfg.backend != "auto":
        return cfg.backend
    import jax

    return "native" if jax.default_backend() == "cpu" else "mjx"


def run(task: Task) -> ControllerRun:
    c, cfg = task.config, task.config.mppi
    task.on_phase("evaluate")  # nothing to train: planning happens inside the episodes
    backend = resolve_backend(cfg)
    total_steps = cfg.episodes * c.episode_length
    done_steps = 0

    def on_plan(t: int) -> None:
        task.check_deadline("evaluate")
        task.report("evaluate", done_steps + t, total_steps)

    t0 = time.monotonic()
    returns, lengths, bad = [], [], []
    if backend == "native":
        env = NativeEnv(task.eval_model, **c.env_kwargs())
        planner = NativeRollouts(
            task.train_model, n_frames=c.n_frames, hold=cfg.hold_steps, discount=cfg.discount,
            threads=cfg.threads, health=planner_health(c, task.train_model),
        )  # fmt: skip
        recorder = TrajectoryRecorder(control_dt=env.dt, episode_length=c.episode_length)
        try:
            for e in range(cfg.episodes):
                rng = np.random.default_rng([task.seed, e])
                env.reset(rng)
                if e == 0:  # the first scored episode is the one recorded
                    recorder.reset(env.d.qpos)
                else:
                    recorder.stop()

                def step(u: np.ndarray) -> tuple[float, bool, bool]:
                    r = env.step(u)
                    # MuJoCo C resets diverged data to qpos0: record finite steps only
                    recorder.step(env.d.qpos, ok=not r.nonfinite)
                    return r.reward, r.done, r.nonfinite

                ret, n, b = run_episode(
                    step, fall_aware(lambda plans: planner.returns(env.m, env.d, plans), planner),
                    nu=env.m.nu,
                    cfg=cfg, episode_length=c.episode_length, rng=rng, on_plan=on_plan,
                )  # fmt: skip
                returns.append(ret), lengths.append(n), bad.append(b)
                done_steps += n
        finally:
            planner.close()
        device = f"cpu:native-mujoco({planner.nthread} threads)"
        trajectory = recorder.trajectory()
    else:
        from robomorph.shared.sim.controllers._mppi_mjx import run_mjx_episodes

        returns, lengths, bad, trajectory = run_mjx_episodes(task, on_plan=on_plan)
        device = None
    return ControllerRun(
        returns=np.asarray(returns, np.float64),
        lengths=np.asarray(lengths, np.int64),
        nonfinite=np.asarray(bad, bool),
        eval_s=time.monotonic() - t0,
        eval_seed=task.seed,
        device=device,
        trajectory=trajectory,
    )
