"""What the brax-trained controllers (sac, ppo) share: the two envs, the training-curve
progress callback, and the deterministic fitness rollouts of the trained policy.
Private module: not a controller."""

from __future__ import annotations

import contextlib
import contextvars
import math
import time
from collections.abc import Callable, Iterator

from robomorph.shared.sim import _mjx  # noqa: F401  before brax: keeps mjx's warp notice quiet

# isort: split
import jax
import numpy as np
from brax.envs.base import State, Wrapper
from brax.envs.wrappers import training as brax_training

from robomorph.shared.errors import SimulationError
from robomorph.shared.sim import compat
from robomorph.shared.sim.env import LocomotionEnv, vmap_env
from robomorph.shared.sim.fitness import PolicyRollouts, make_policy_fitness
from robomorph.shared.sim.task import ControllerRun, Task
from robomorph.shared.sim.trajectory import stride_for, trajectory_from_rows

EVAL_SEED_OFFSET = 10_000  # fitness rollouts use seed + this: never the training streams


def make_envs(task: Task) -> tuple[LocomotionEnv, LocomotionEnv]:
    """(training env: self-collisions off, with the alive bonus, the fall penalty and
    the training termination rule; evaluation env: self-collisions on, the reward eq. 1's
    alone, unhealthy steps ending the rollout). Both observe the same extras."""
    compat.install()
    c = task.config
    kwargs = dict(c.env_kwargs(), **c.observation_kwargs(), model_in_state=c.model_in_state)
    return (
        LocomotionEnv(
            task.train_model,
            alive_bonus=c.alive_bonus,
            terminate=c.train_termination == "health",
            fall_penalty=c.fall_penalty,
            **kwargs,
        ),
        LocomotionEnv(task.eval_model, **kwargs),
    )


class _SharedDesignVmap(Wrapper):
    """brax's `VmapWrapper`, but the batch shares one copy of the design (`vmap_env`).

    `reset` resets with this env's design, which a program that calls it holds as
    constants; inside `design_from(params)` it resets with `params` instead, so a
    program traced there takes the design as an argument. brax's `Evaluator` is rebuilt
    that way (`robomorph.shared.sim.compat`), so its rollout too is one program per topology."""

    def __init__(self, env: LocomotionEnv) -> None:
        super().__init__(env)
        self._reset, self._step = vmap_env(env)
        self._design: contextvars.ContextVar = contextvars.ContextVar("design", default=None)

    @contextlib.contextmanager
    def design_from(self, params) -> Iterator[None]:
        token = self._design.set(params)
        try:
            yield
        finally:
            self._design.reset(token)

    def reset(self, rng: jax.Array) -> State:
        params = self._design.get()
        return self._reset(self.env.params if params is None else params, rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self._step(state, action)


def wrap_for_training(env: LocomotionEnv, episode_length: int = 1000, action_repeat: int = 1,
                      randomization_fn: Callable | None = None) -> Wrapper:  # fmt: skip
    """brax's `envs.training.wrap` (vmap, episode, auto-reset) for our env; with
    `model_in_state` the vmap shares the design across the batch."""
    if not env.model_in_state or randomization_fn is not None:
        return brax_training.wrap(env, episode_length, action_repeat, randomization_fn)
    wrapped = _SharedDesignVmap(env)
    wrapped = brax_training.EpisodeWrapper(wrapped, episode_length, action_repeat)
    return brax_training.AutoResetWrapper(wrapped)


class CurveRecorder:
    """brax's `progress_fn` for one training: records (step, eval episode return) on
    `curve`, reports progress, and stops training (by raising) on a non-finite reward or
    past the deadline. Inside `recording()` it also sees the parameters each point
    scored (`compat.policy_sink`) and, with `SimConfig.keep_policy` "best", keeps those
    of the highest-scoring point after the first (the untrained policy) for `policy`."""

    def __init__(self, task: Task) -> None:
        self.task = task
        self.curve: list[tuple[int, float]] = []
        self._keep_best = task.config.keep_policy == "best"
        self._scored: object | None = None  # what the evaluator is scoring now
        self._best: tuple[float, int, object] | None = None  # (return, step, params)

    @contextlib.contextmanager
    def recording(self) -> Iterator[None]:
        with compat.policy_sink(self.scored):
            yield

    def scored(self, params: object) -> None:
        """The parameters the next point (`__call__`) scores: what brax's evaluator hands
        the `policy_sink`, or what a trainer with its own evaluator passes here."""
        self._scored = params

    def __call__(self, step: int, metrics: dict) -> None:
        reward = float(np.asarray(metrics.get("eval/episode_reward", np.nan)))
        self.curve.append((int(step), reward))
        self.task.report("train", int(step), self.task.config.num_timesteps, reward)
        if not math.isfinite(reward):
            raise SimulationError(
                f"training produced a non-finite evaluation reward at step {step}",
                code="nan_reward",
            )
        scored, self._scored = self._scored, None
        if self._keep_best and step > 0 and scored is not None:
            if self._best is None or reward >= self._best[0]:  # a tie: the later one
                self._best = (reward, int(step), scored)
        self.task.check_deadline("train")

    def policy(self, final_params: object) -> tuple[object, int | None]:
        """(the parameters the fitness scores, the env step of the curve point they
        were scored at): the best point's with "best" (the final ones where no point
        after the first was scored), else the final ones, which the last point scored."""
        if self._best is not None:
            return self._best[2], self._best[1]
        return final_params, (self.curve[-1][0] if self.curve else None)


def evaluate_policy(
    task: Task,
    eval_env: LocomotionEnv,
    make_policy: Callable,
    params: object,
    *,
    recorder: CurveRecorder,
    train_s: float,
) -> ControllerRun:
    """Eq. 2 rollouts of the trained policy (`recorder.policy`: the last or the best
    of the training curve), deterministic, on the evaluation model; rollout 0 is
    recorded (`ControllerRun.trajectory`)."""
    params, policy_step = recorder.policy(params)
    task.check_deadline("train")
    task.on_phase("evaluate")
    c = task.config
    t0 = time.monotonic()
    stride = stride_for(c.episode_length)
    fitness = make_policy_fitness(
        eval_env, make_policy, episode_length=c.episode_length, num_rollouts=c.eval_rollouts,
        record_stride=stride,
    )  # fmt: skip
    eval_seed = task.seed + EVAL_SEED_OFFSET
    rollouts = jax.device_get(fitness(params, jax.random.PRNGKey(eval_seed)))
    return controller_run(task, eval_env, rollouts, curve=recorder.curve, policy_step=policy_step,
                          train_s=train_s, eval_s=time.monotonic() - t0)  # fmt: skip


def controller_run(
    task: Task,
    eval_env: LocomotionEnv,
    rollouts: PolicyRollouts,
    *,
    curve: list[tuple[int, float]],
    policy_step: int | None,
    train_s: float,
    eval_s: float,
) -> ControllerRun:
    """The `ControllerRun` of one design's fitness rollouts (host arrays), recorded with
    stride `stride_for(episode_length)`, and its evaluate progress event."""
    returns, lengths, bad, frames = rollouts
    steps = int(np.sum(lengths))
    task.report("evaluate", steps, steps, float(np.mean(returns / np.maximum(lengths, 1))))
    return ControllerRun(
        returns=np.asarray(returns, np.float64),
        lengths=np.asarray(lengths, np.int64),
        nonfinite=np.asarray(bad, bool),
        training_curve=tuple(curve),
        policy_step=policy_step,
        train_s=train_s,
        eval_s=eval_s,
        eval_seed=task.seed + EVAL_SEED_OFFSET,
        trajectory=trajectory_from_rows(
            frames, control_dt=eval_env.dt, stride=stride_for(task.config.episode_length)
        ),
    )
