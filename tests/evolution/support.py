"""Test helpers for the evolution tests: a pool of valid designs, a cheap deterministic
fitness, and a pool generator that proposes from it (with some invalid proposals).

Deriving a design is the costly step here (tens of milliseconds), so the loop tests
propose from a small pool of pre-sampled designs: the loop still parses and validates
every proposal for real, but repeats are cheap.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from robomorph.shared.design import (
    BodyPlan,
    body_plan,
    canonical_text,
    design_id,
    sample_designs,
    validate_design,
)
from robomorph.shared.evolution import Candidate, GenerationRequest, Proposal

GARBAGE = (
    "I would rather not design a robot today.",  # bad_line
    "1. make_robot robot\n2. fly_away tail\n",  # unknown_rule
    "1. make_robot robot\n2. end_head head\n",  # incomplete_derivation
)


@dataclass(frozen=True)
class PoolDesign:
    text: str
    id: str
    plan: BodyPlan


def make_pool(grammar, seed: int = 11, count: int = 10) -> list[PoolDesign]:
    out = []
    for design in sample_designs(seed, count, grammar):
        derivation = validate_design(design, grammar)
        out.append(
            PoolDesign(
                canonical_text(design), design_id(derivation.graph), body_plan(derivation.graph)
            )
        )
    return out


def plan_fitness(plan: BodyPlan) -> float | None:
    """A cheap stand-in for trained locomotion: legs and wheels help, and so does being
    about three segments long. One-segment robots 'fail' (NaN), to exercise failures."""
    if len(plan.segments) == 1:
        return math.nan
    return (
        plan.leg_pairs + 0.25 * plan.wheels - 0.2 * abs(len(plan.segments) - 3) + 0.01 * plan.hinges
    )


class CountingEvaluator:
    """`evaluate` for run_evolution, remembering every design it was asked to evaluate."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __call__(self, candidates: list[Candidate]) -> list[float | None]:
        self.calls.extend(c.design_id for c in candidates)
        return [plan_fitness(c.plan) for c in candidates]


class PoolGenerator:
    """Proposes pool designs chosen by each request's seed; `invalid_rate` of them are
    garbage texts, and `missing_rate` come back with no design at all."""

    name = "pool"

    def __init__(
        self, pool: Sequence[PoolDesign], invalid_rate: float = 0.0, missing_rate: float = 0.0
    ):
        self.pool = list(pool)
        self.invalid_rate = invalid_rate
        self.missing_rate = missing_rate
        self.requests: list[GenerationRequest] = []

    def generate(self, requests: Sequence[GenerationRequest], *, seed: int) -> list[Proposal]:
        self.requests.extend(requests)
        out = []
        for r in requests:
            rng = random.Random(r.seed)
            roll = rng.random()
            if roll < self.missing_rate:
                out.append(Proposal.failed(r.slot, "unreadable_reply", "no design", raw="blah"))
            elif roll < self.missing_rate + self.invalid_rate:
                out.append(Proposal(slot=r.slot, design_text=rng.choice(GARBAGE), reasoning="oops"))
            else:
                d = rng.choice(self.pool)
                out.append(Proposal(slot=r.slot, design_text=d.text, reasoning=f"because {d.id}"))
        return out
