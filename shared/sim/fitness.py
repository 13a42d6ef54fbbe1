"""Fitness, paper eq. 2: F = (1/N) Σ_i (1/T_i) Σ_j r_ij.

`summarize_rollouts` turns raw rollouts (each one's return and length) into the fitness
and its spread; `make_policy_fitness` builds the jitted program that runs N deterministic
rollouts of a trained policy on MJX. The rollouts run on the evaluation model
(self-collisions on), on the unwrapped env (no auto-reset), and stop early once every
rollout has terminated (`lax.while_loop`). Rewards are masked with `where`, never
multiplied by the alive mask, so a diverged rollout cannot turn the sum into NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from shared.sim.env import LocomotionEnv


@dataclass(frozen=True)
class RolloutSummary:
    fitness: float
    averages: tuple[float, ...]  # per rollout: return / own length
    lengths: tuple[int, ...]
    std: float
    min: float
    max: float
    nonfinite: int  # rollouts whose simulation diverged


def summarize_rollouts(
    returns: np.ndarray, lengths: np.ndarray, nonfinite: np.ndarray | None = None
) -> RolloutSummary:
    """Eq. 2 over the finite rollouts' per-step averages (diverged ones are counted, and
    left out of the mean; `evaluate_xml` decides whether too many diverged)."""
    returns = np.asarray(returns, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    bad = np.zeros(len(returns), bool) if nonfinite is None else np.asarray(nonfinite, bool)
    averages = returns / np.maximum(lengths, 1)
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


PolicyFitness = Callable[[object, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]


def make_policy_fitness(
    env: LocomotionEnv,
    make_policy: Callable,
    *,
    episode_length: int,
    num_rollouts: int,
) -> PolicyFitness:
    """`fitness(params, key) -> (returns, lengths, nonfinite)`, each of shape (N,), for the
    deterministic policy `make_policy(params, deterministic=True)`."""
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    n = num_rollouts

    @jax.jit
    def fitness(params, key):
        policy = make_policy(params, deterministic=True)
        key, k_reset = jax.random.split(key)
        state = reset(jax.random.split(k_reset, n))
        ones, zeros = jnp.ones(n, bool), jnp.zeros(n)
        carry = (0, state, ones, zeros, zeros, jnp.zeros(n, bool), key)

        def cond(c):
            t, _, alive, *_ = c
            return (t < episode_length) & jnp.any(alive)

        def body(c):
            t, s, alive, ret, length, bad, key = c
            key, k_act = jax.random.split(key)
            action, _ = policy(s.obs, k_act)
            s = step(s, action)
            ret = ret + jnp.where(alive, s.reward, 0.0)
            length = length + alive
            bad = bad | (alive & (s.metrics["nonfinite"] > 0))
            alive = alive & (s.done == 0)
            return t + 1, s, alive, ret, length, bad, key

        _, _, _, ret, length, bad, _ = jax.lax.while_loop(cond, body, carry)
        return ret, length, bad

    return fitness
