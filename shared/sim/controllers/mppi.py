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
smoothed by RoboGrammar's 5-tap FIR filter (passband < 2 Hz at 15 Hz). Our inputs are
normalised torques, so samples are clipped to [-1, 1] (RoboGrammar's joint targets were
unbounded).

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
from collections.abc import Callable

import numpy as np

from shared.sim.config import MPPIConfig
from shared.sim.native import NativeEnv, NativeRollouts
from shared.sim.task import ControllerRun, Task
from shared.sim.trajectory import TrajectoryRecorder

# RoboGrammar's FIR low-pass filter for the sampling noise.
FIR = np.array(
    [
        0.10422766377112629,
        0.3239870556899027,
        0.3658903830367387,
        0.3239870556899027,
        0.10422766377112629,
    ]
)

ReturnsFn = Callable[[np.ndarray], np.ndarray]  # plans (S, H, nu) -> returns (S,)
StepFn = Callable[[np.ndarray], tuple[float, bool, bool]]  # action -> reward, done, nonfinite


def sample_plans(
    rng: np.random.Generator, plan: np.ndarray, history: np.ndarray, n: int, cfg: MPPIConfig
) -> np.ndarray:
    """(n, H, nu) input sequences around `plan` (H, nu), given the last H applied inputs."""
    horizon, nu = plan.shape
    samples = np.repeat(plan[None], n, axis=0)
    std = np.full(n, cfg.warm_start_noise)
    t = ((np.arange(horizon) + 1) / horizon)[:, None]
    for k in range(0, n, 2):
        period = (k // 2) % (horizon // 2) + horizon // 2 + 1
        periodic = history[horizon - period + np.arange(horizon) % period]
        samples[k] = t * periodic + (1.0 - t) * plan
        std[k] = cfg.history_noise
    noise = rng.standard_normal((n, horizon + len(FIR) - 1, nu)) * std[:, None, None]
    smooth = sum(c * noise[:, i : i + horizon] for i, c in enumerate(FIR))
    return np.clip(samples + smooth, -1.0, 1.0)


def mppi_update(samples: np.ndarray, returns: np.ndarray, kappa: float) -> np.ndarray:
    """The exp(kappa (R - max R))-weighted mean of the samples (diverged ones weigh 0)."""
    finite = np.isfinite(returns)
    if not finite.any():
        return np.zeros(samples.shape[1:])
    w = np.where(finite, np.exp(kappa * (returns - returns[finite].max())), 0.0)
    return np.tensordot(w / w.sum(), samples, axes=1)


def run_episode(
    step: StepFn,
    plan_returns: ReturnsFn,
    *,
    nu: int,
    cfg: MPPIConfig,
    episode_length: int,
    rng: np.random.Generator,
    on_plan: Callable[[int], None] = lambda _: None,
) -> tuple[float, int, bool]:
    """One closed-loop MPC episode: (return, length, diverged)."""
    plan = np.zeros((cfg.horizon, nu))
    history = np.zeros((cfg.horizon, nu))
    total, t, first = 0.0, 0, True
    while t < episode_length:
        samples = sample_plans(rng, plan, history, cfg.first_samples if first else cfg.samples, cfg)
        plan = mppi_update(samples, plan_returns(samples), cfg.kappa)
        first = False
        u = plan[0].copy()
        for _ in range(cfg.hold_steps):
            reward, done, bad = step(u)
            total += reward
            t += 1
            if done or t >= episode_length:
                return total, t, bad
        history = np.roll(history, -1, axis=0)
        history[-1] = u
        plan = np.roll(plan, -1, axis=0)
        plan[-1] = 0.0
        on_plan(t)
    return total, t, False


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

    env_kwargs = dict(
        n_frames=c.n_frames,
        reset_noise_scale=c.reset_noise_scale,
        min_head_height_ratio=c.min_head_height_ratio,
    )
    t0 = time.monotonic()
    returns, lengths, bad = [], [], []
    if backend == "native":
        env = NativeEnv(task.eval_model, **env_kwargs)
        planner = NativeRollouts(
            task.train_model, n_frames=c.n_frames, hold=cfg.hold_steps, discount=cfg.discount,
            threads=cfg.threads,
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
                    step, lambda plans: planner.returns(env.m, env.d, plans), nu=env.m.nu,
                    cfg=cfg, episode_length=c.episode_length, rng=rng, on_plan=on_plan,
                )  # fmt: skip
                returns.append(ret), lengths.append(n), bad.append(b)
                done_steps += n
        finally:
            planner.close()
        device = f"cpu:native-mujoco({planner.nthread} threads)"
        trajectory = recorder.trajectory()
    else:
        from shared.sim.controllers._mppi_mjx import run_mjx_episodes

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
