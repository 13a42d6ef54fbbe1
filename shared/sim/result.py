"""`EvaluationResult` and its parts (defined in `robomorph.shared.protocol.result`, as the workers'
protocol carries them, and re-exported here), and how to read a result's rollout lengths.
No JAX here."""

from __future__ import annotations

from robomorph.shared.protocol.result import (
    EvaluationResult,
    Failure,
    Rollouts,
    Timings,
    Trajectory,
    Versions,
)

__all__ = ["EvaluationResult", "Failure", "Rollouts", "Timings", "Trajectory", "Versions"]

# ---------------------------------------------------------------- rollout lengths

#
# Eq. 2 averages each rollout's reward over its own length T_i, and a rollout ends early
# once the robot is unhealthy (the head below `min_head_height_ratio` of its start
# height). A policy that pitches its head forward and falls in a few steps can therefore
# score a high mean forward speed over those steps: the fitness alone does not tell a
# design that moves for the whole episode from one that dives. Reports carry how long
# the rollouts lasted beside the fitness so the two can be told apart.


def rollout_lengths(result: dict) -> dict | None:
    """`{"rollouts", "full_length", "median_length", "episode_length"}` from an
    EvaluationResult dict; None where it has no rollouts (a failed evaluation).
    `full_length` (how many ran the whole episode) is None where the result does not say
    how long an episode is."""
    from statistics import median

    lengths = (result.get("rollouts") or {}).get("lengths") or []
    episode = (result.get("config") or {}).get("episode_length")
    if not lengths:
        return None
    return {
        "rollouts": len(lengths),
        "full_length": None if episode is None else sum(1 for n in lengths if n >= episode),
        "median_length": median(lengths),
        "episode_length": episode,
    }


def mostly_fell(full_length: int | None, rollouts: int, fitness_per: str | None) -> bool:
    """Whether most rollouts ended early under the per-rollout score (eq. 2), so that the
    fitness may be the speed of a fall; never where the score counts the whole episode
    or how long an episode is was not recorded."""
    return (
        full_length is not None and fitness_per in (None, "rollout") and 2 * full_length < rollouts
    )


def describe_lengths(result: dict) -> tuple[str | None, str | None]:
    """For a person reading one evaluation: how many rollouts ran the whole episode, and a
    warning where most ended early under the per-rollout score (eq. 2), since then the
    fitness may be the speed of a fall. (None, None) without rollouts."""
    n = rollout_lengths(result)
    if n is None:
        return None, None
    episode = n["episode_length"]
    if n["full_length"] is None:
        return f"{n['rollouts']} rollouts (median length {n['median_length']:g} steps)", None
    line = (
        f"{n['full_length']} of {n['rollouts']} rollouts ran the whole episode "
        f"(median length {n['median_length']:g} of {episode} steps)"
    )
    if mostly_fell(
        n["full_length"], n["rollouts"], (result.get("config") or {}).get("fitness_per")
    ):
        return line, (
            "most of its rollouts ended early (a fall ends one) and eq. 2 scores each over "
            "its own length, so this fitness may be the speed of a fall; `--fitness episode` "
            "scores the distance over the whole episode"
        )
    return line, None
