"""MPPI's planner, apart from any rollout engine (ROBOGRAMMAR.md §4; `mppi` explains it).

The sampler, the weighted update and one closed-loop episode, given a function that
returns each sampled plan's return: `mppi` (native MuJoCo) and `_mppi_mjx` (batched MJX)
pass their own.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from robomorph.shared.sim.config import MPPIConfig
from robomorph.shared.sim.exact import ordered_dot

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


def without_falls(returns: np.ndarray, fell: np.ndarray) -> np.ndarray:
    """`mppi.avoid_falls`: a sampled plan whose rollout ends the episode (the robot flips
    or its head drops under the health threshold at the end of a plan step) gets no
    weight, unless every sample falls; then all keep their returns."""
    if fell.all():
        return returns
    return np.where(fell, -np.inf, returns)


def planner_health(task_config, model) -> tuple[float, np.ndarray] | None:
    """What the rollout engines check for `mppi.avoid_falls`: (the health rule's head
    height on the planning model, its rest-pose up axis); None when the rule is off."""
    if not task_config.mppi.avoid_falls:
        return None
    from robomorph.shared.sim.model import min_head_height

    c = task_config
    return min_head_height(model, c.min_head_height_ratio, c.health_rule), model.up_local


def fall_aware(returns_fn: ReturnsFn, engine) -> ReturnsFn:
    """`returns_fn` with `without_falls` applied where the engine checked falls."""

    def returns(plans: np.ndarray) -> np.ndarray:
        r = returns_fn(plans)
        return r if engine.falls is None else without_falls(r, engine.falls)

    return returns


def mppi_update(samples: np.ndarray, returns: np.ndarray, kappa: float) -> np.ndarray:
    """The exp(kappa (R - max R))-weighted mean of the samples (diverged ones weigh 0).

    In Python's exp and a fixed-order sum, so that every CPU gives the same bits
    (`robomorph.shared.sim.exact`)."""
    finite = np.isfinite(returns)
    if not finite.any():
        return np.zeros(samples.shape[1:])
    top = float(returns[finite].max())
    w = [
        math.exp(kappa * (float(r) - top)) if ok else 0.0
        for r, ok in zip(returns, finite, strict=True)
    ]
    return ordered_dot(np.asarray(w) / math.fsum(w), samples)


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
