"""Fitness, paper eq. 2: F = (1/N) Σ_i (1/T_i) Σ_j r_ij.

`summarize_rollouts` turns raw rollouts (each one's return and length) into the fitness
and its spread; `make_policy_fitness` builds the jitted program that runs N deterministic
rollouts of a trained policy on MJX. The rollouts run on the evaluation model
(self-collisions on), on the unwrapped env (no auto-reset), and stop early once every
rollout has terminated (`lax.while_loop`); rollout 0's qpos can be recorded on the way,
for a video (`record_stride`). Rewards are masked with `where`, never
multiplied by the alive mask, so a diverged rollout cannot turn the sum into NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robomorph.shared.sim.env import LocomotionEnv, vmap_env


@dataclass(frozen=True)
class RolloutSummary:
    fitness: float
    averages: tuple[float, ...]  # per rollout: return / own length (or / per_steps)
    lengths: tuple[int, ...]
    std: float
    min: float
    max: float
    nonfinite: int  # rollouts whose simulation diverged


def summarize_rollouts(
    returns: np.ndarray,
    lengths: np.ndarray,
    nonfinite: np.ndarray | None = None,
    *,
    per_steps: int | None = None,
    survival: bool = False,
) -> RolloutSummary:
    """Eq. 2 over the finite rollouts' per-step averages (diverged ones are counted, and
    left out of the mean; `evaluate_xml` decides whether too many diverged).

    Each rollout's return is divided by its own length T_i, as in the paper, or, with
    `per_steps`, by that many steps for every rollout (`SimConfig.fitness_per="episode"`:
    the episode length, so a rollout that ended early is not scored as if it had gone on
    at its last speed). With `survival` as well, each rollout's score is also multiplied
    by the share of those steps it lasted, T_i / per_steps (`fitness_per="survival"`)."""
    returns = np.asarray(returns, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    bad = np.zeros(len(returns), bool) if nonfinite is None else np.asarray(nonfinite, bool)
    if survival and per_steps is None:
        raise ValueError("survival scoring needs per_steps (the episode length)")
    averages = returns / (np.maximum(lengths, 1) if per_steps is None else per_steps)
    if survival:
        averages = averages * (lengths / per_steps)
    bad = bad | ~np.isfinite(averages)
    good = averages[~bad]
    if good.size == 0:
        nan = float("nan")
        return RolloutSummary(
            nan,
            tuple(map(float, averages)),
            tuple(map(int, lengths)),
            nan,
            nan,
            nan,
            int(bad.sum()),
        )
    return RolloutSummary(
        fitness=float(good.mean()),
        averages=tuple(float(a) for a in averages),
        lengths=tuple(int(n) for n in lengths),
        std=float(good.std()),
        min=float(good.min()),
        max=float(good.max()),
        nonfinite=int(bad.sum()),
    )


class PolicyRollouts(NamedTuple):
    """What the fitness program returns: (N,) arrays, and rollout 0's recorded qpos."""

    returns: jax.Array  # (N,) sum of rewards while alive
    lengths: jax.Array  # (N,) steps while alive (T_i)
    nonfinite: jax.Array  # (N,) bool: the rollout's simulation diverged
    frames: jax.Array  # (F, nq) rollout 0's qpos every `record_stride` steps; NaN: none


PolicyFitness = Callable[[object, jax.Array], PolicyRollouts]


def make_policy_fitness(
    env: LocomotionEnv,
    make_policy: Callable,
    *,
    episode_length: int,
    num_rollouts: int,
    record_stride: int = 0,
) -> PolicyFitness:
    """`fitness(params, key) -> PolicyRollouts` (returns, lengths, nonfinite, frames) for
    the deterministic policy `make_policy(params, deterministic=True)`: the jitted
    `make_policy_rollouts` on this env's design."""
    rollouts = make_policy_rollouts(
        env, make_policy, episode_length=episode_length, num_rollouts=num_rollouts,
        record_stride=record_stride,
    )  # fmt: skip
    if env.model_in_state:  # the design is an argument: one program per topology
        program = jax.jit(rollouts)
        return lambda params, key: program(params, key, env.params)
    return jax.jit(lambda params, key: rollouts(params, key, env.params))


def make_policy_rollouts(
    env: LocomotionEnv,
    make_policy: Callable,
    *,
    episode_length: int,
    num_rollouts: int,
    record_stride: int = 0,
) -> Callable[[object, jax.Array, object], PolicyRollouts]:
    """The fitness program's function, not jitted: `rollouts(params, key, env_params)`
    for the design `env_params` (an `EnvParams` of `env`'s topology), so that a caller
    can `vmap` it over a stack of designs and their policies (`_batched_sac`).

    With `record_stride` > 0, `frames` holds rollout 0's qpos after 0, s, 2s, ... steps
    (s = record_stride; row 0 is the reset pose), F = episode_length // s + 1 rows, kept
    in a preallocated buffer written with `dynamic_update_slice` inside the loop. A step
    is written only while rollout 0 is alive before it and its state is finite; the rows
    never written stay NaN (`robomorph.shared.sim.trajectory.trajectory_from_rows` drops them).
    With 0, `frames` has no rows and the program is the one without recording.

    Recording does not change what is computed, but it changes the compiled program, and
    XLA may then fuse the physics differently: float32 rounding differs in the last bit,
    and chaotic rollouts (a robot tumbling) amplify that, so for the same seed the
    fitness can differ from the non-recording program's (each program is deterministic;
    measured on the CPU: 0.0019293 vs 0.0019419 for the smoke SAC policy on the flat
    walker).
    """
    n = num_rollouts
    stride = int(record_stride)
    nq = int(env.model.mj_model.nq)
    rows = episode_length // stride + 1 if stride > 0 else 0

    def record(frames, t, qpos, write):
        """Row t // stride := qpos when `write` and t is a multiple of the stride; else
        the write lands in the spare last row (dynamic_update_slice has no predicate)."""
        row = jnp.where(write & (t % stride == 0), t // stride, rows)
        return jax.lax.dynamic_update_slice(frames, qpos[None].astype(frames.dtype), (row, 0))

    reset_batch, step = vmap_env(env)  # with `model_in_state`, one copy of the design

    def rollouts(params, key, env_params):
        policy = make_policy(params, deterministic=True)
        key, k_reset = jax.random.split(key)
        state = reset_batch(env_params, jax.random.split(k_reset, n))
        ones, zeros = jnp.ones(n, bool), jnp.zeros(n)
        frames = jnp.full((rows + 1 if stride else 0, nq), jnp.nan, jnp.float32)
        if stride:
            qpos0 = state.pipeline_state.qpos[0]
            frames = record(frames, 0, qpos0, jnp.all(jnp.isfinite(qpos0)))
        carry = (0, state, ones, zeros, zeros, jnp.zeros(n, bool), key, frames)

        def cond(c):
            t, _, alive, *_ = c
            return (t < episode_length) & jnp.any(alive)

        def body(c):
            t, s, alive, ret, length, bad, key, frames = c
            key, k_act = jax.random.split(key)
            action, _ = policy(s.obs, k_act)
            s = step(s, action)
            if stride:
                finite0 = s.metrics["nonfinite"][0] == 0
                frames = record(frames, t + 1, s.pipeline_state.qpos[0], alive[0] & finite0)
            ret = ret + jnp.where(alive, s.reward, 0.0)
            length = length + alive
            bad = bad | (alive & (s.metrics["nonfinite"] > 0))
            alive = alive & (s.done == 0)
            return t + 1, s, alive, ret, length, bad, key, frames

        _, _, _, ret, length, bad, _, frames = jax.lax.while_loop(cond, body, carry)
        return PolicyRollouts(ret, length, bad, frames[:rows])

    return rollouts
