"""How long an evaluation's fitness rollouts lasted, next to its fitness.

Eq. 2 averages each rollout's reward over its own length T_i, and a rollout ends early
once the robot is unhealthy (the head below `min_head_height_ratio` of its start height).
A policy that pitches its head forward and falls in a few steps can therefore score a
high mean forward speed over those steps: the fitness alone does not tell a design that
moves for the whole episode from one that dives. Every benchmark row carries this beside
the fitness so the two can be told apart.
"""

from __future__ import annotations

from statistics import median


def rollout_lengths(result: dict) -> dict | None:
    """`{"rollouts", "full_length", "median_length", "episode_length"}` from an
    EvaluationResult dict; None where it has no rollouts (a failed evaluation)."""
    lengths = (result.get("rollouts") or {}).get("lengths") or []
    episode = (result.get("config") or {}).get("episode_length")
    if not lengths:
        return None
    return {
        "rollouts": len(lengths),
        "full_length": sum(1 for n in lengths if episode is not None and n >= episode),
        "median_length": median(lengths),
        "episode_length": episode,
    }
