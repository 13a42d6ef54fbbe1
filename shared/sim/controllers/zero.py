"""The passive baseline: every actuator at 0 for the whole episode, no learning.

What a design scores by falling, sliding or rolling on its own: the floor any controller
has to beat. Runs `eval_rollouts` episodes (eq. 2's N) of native MuJoCo on the evaluation
model; no JAX, no compilation. Rollout 0 is recorded (`ControllerRun.trajectory`).
"""

from __future__ import annotations

import time

import numpy as np

from robomorph.shared.sim.native import NativeEnv
from robomorph.shared.sim.task import ControllerRun, Task
from robomorph.shared.sim.trajectory import TrajectoryRecorder


def run(task: Task) -> ControllerRun:
    c = task.config
    task.on_phase("evaluate")
    env = NativeEnv(task.eval_model, **c.env_kwargs())
    zero = np.zeros(env.m.nu)
    t0 = time.monotonic()
    returns, lengths, bad = [], [], []
    recorder = TrajectoryRecorder(control_dt=env.dt, episode_length=c.episode_length)
    for i in range(c.eval_rollouts):
        env.reset(np.random.default_rng([task.seed, i]))
        if i == 0:  # rollout 0 is the one recorded
            recorder.reset(env.d.qpos)
        else:
            recorder.stop()
        total, n, diverged = 0.0, 0, False
        while n < c.episode_length:
            r = env.step(zero)
            recorder.step(env.d.qpos, ok=not r.nonfinite)
            total, n = total + r.reward, n + 1
            if r.done:
                diverged = r.nonfinite
                break
        returns.append(total), lengths.append(n), bad.append(diverged)
        task.check_deadline("evaluate")
        task.report("evaluate", (i + 1) * c.episode_length, c.eval_rollouts * c.episode_length)
    return ControllerRun(
        returns=np.asarray(returns, np.float64),
        lengths=np.asarray(lengths, np.int64),
        nonfinite=np.asarray(bad, bool),
        eval_s=time.monotonic() - t0,
        eval_seed=task.seed,
        device="cpu:native-mujoco",
        trajectory=recorder.trajectory(),
    )
