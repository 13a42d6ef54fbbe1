"""The values that pass between the evolution loop, its generators and its callers.

Requests go out of `Evolution.ask`, proposals come back from a generator, candidates go
out of `tell_proposals` to be evaluated, and every slot of a generation ends as a
`DesignRecord` (valid or not, with its error, fitness and cost). They are frozen
pydantic models because the service ships them between processes and stores them;
`Candidate` alone carries a parsed `Design` and stays in-process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict

from robomorph.shared.design import BodyPlan, Design
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution.prompts import FewShot, Prompt

_FROZEN = ConfigDict(frozen=True, extra="forbid")

Source = Literal["new", "reused", "duplicate", "remeasure"]
EVALUATED_SOURCES = ("new", "remeasure")  # the records that get an evaluation of their own


class EvolutionError(RoboMorphError):
    """The loop was driven wrongly: told in the wrong phase, about unknown slots, ..."""

    code = "evolution_error"


class Elite(BaseModel):
    """One entry of Q, the K best designs so far: (fitness, design, reason) of Algorithm 1,
    plus the design id and where the design was first told. `fitness` is the mean of the
    design's `draws` finite evaluations (one, unless `elite_draws` or
    `reevaluate_duplicates` measured it again)."""

    model_config = _FROZEN

    fitness: float
    design_text: str
    reasoning: str
    design_id: str
    generation: int
    slot: int
    draws: int = 1

    def rank_key(self) -> tuple[float, int, int]:
        """Larger is better: higher fitness, then the older design (Algorithm 1 replaces
        Q's worst only when strictly beaten)."""
        return (self.fitness, -self.generation, -self.slot)

    def as_fewshot(self) -> FewShot:
        return FewShot(
            design_text=self.design_text,
            reasoning=self.reasoning,
            fitness=self.fitness,
            design_id=self.design_id,
        )

    def as_remeasure(self, slot: int) -> Proposal:
        """The proposal of a slot that re-evaluates this member of Q (no generator call)."""
        return Proposal(
            slot=slot,
            design_text=self.design_text,
            reasoning=f"Re-measured: evaluation {self.draws + 1} of Q's member {self.design_id} "
            f"(so far {self.fitness:.6g}, the mean of {self.draws}). {self.reasoning}".rstrip(),
        )


class GenerationRequest(BaseModel):
    """Ask for one design: slot `slot` of generation `generation`. `seed` is this slot's
    own seed, so a generator's output does not depend on how requests are batched.
    `remeasure` is set on a slot that re-evaluates a member of Q instead (`elite_draws`):
    its proposal is `remeasure.as_remeasure(slot)`, and no generator sees the request."""

    model_config = _FROZEN

    generation: int
    slot: int
    seed: int
    fewshots: tuple[FewShot, ...]
    with_fitness: bool
    prompt: Prompt
    remeasure: Elite | None = None


class Proposal(BaseModel):
    """What a generator produced for one request: a design text, or None and an error.

    Token counts and cost include a repair round; `prompt` is the conversation that
    produced the final reply (None for offline generators)."""

    model_config = _FROZEN

    slot: int
    design_text: str | None = None
    reasoning: str = ""
    raw: str | None = None
    error_code: str | None = None
    error_message: str | None = None
    prompt: Prompt | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = 0.0
    repaired: bool = False
    first_error: str | None = None

    @classmethod
    def failed(cls, slot: int, code: str, message: str, **fields: object) -> Proposal:
        return cls(slot=slot, error_code=code, error_message=message, **fields)


class DesignRecord(BaseModel):
    """One slot of a generation, as judged by the loop.

    `source`: `new` (to evaluate), `reused` (its id was evaluated in an earlier
    generation; fitness copied), `duplicate` (same id as an earlier slot of this
    generation; fitness copied when that one is told), `remeasure` (a member of Q
    evaluated again, `elite_draws`; `fitness` is this draw, Q keeps the mean); None when
    invalid. `fitness` is
    None until told, and stays None when the evaluation failed (`failed`). A valid
    record's `design_text` is the canonical text and `plan` its body plan; an invalid
    one keeps the text as proposed."""

    model_config = _FROZEN

    generation: int
    slot: int
    valid: bool
    source: Source | None = None
    design_id: str | None = None
    design_text: str | None = None
    plan: BodyPlan | None = None
    reasoning: str = ""
    raw: str | None = None
    error_code: str | None = None
    error_message: str | None = None
    fitness: float | None = None
    told: bool = False
    prompt_hash: str | None = None
    repair_prompt: Prompt | None = None  # the repair conversation, when one was used
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = 0.0
    repaired: bool = False
    first_error: str | None = None

    @property
    def failed(self) -> bool:
        return self.valid and self.told and self.fitness is None


class GenerationRecord(BaseModel):
    """Every slot of one generation, in slot order, and the prompt they shared."""

    model_config = _FROZEN

    generation: int
    prompt: Prompt
    records: tuple[DesignRecord, ...] = ()

    @property
    def pending(self) -> tuple[int, ...]:
        """Slots still waiting for a fitness."""
        return tuple(
            r.slot for r in self.records if r.valid and r.source in EVALUATED_SOURCES and not r.told
        )


@dataclass(frozen=True)
class Candidate:
    """A valid design of the current generation. Evaluate it when `evaluate` is True (a
    new design or a member of Q drawn again); otherwise its fitness is (or will be)
    copied: `reused` carries it already."""

    slot: int
    design_id: str
    design_text: str
    reasoning: str
    design: Design
    plan: BodyPlan
    source: Source
    fitness: float | None = None

    @property
    def evaluate(self) -> bool:
        return self.source in EVALUATED_SOURCES


def clean_fitness(value: object) -> float | None:
    """A told fitness as the loop keeps it: a finite float, or None for a failed
    evaluation (None, NaN, +-inf: a failure never wins)."""
    if value is None:
        return None
    if isinstance(value, bool | str | bytes):
        raise EvolutionError(
            f"a fitness must be a number or None, not {value!r}", code="bad_fitness"
        )
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise EvolutionError(
            f"a fitness must be a number or None, not {value!r}", code="bad_fitness"
        ) from None
    return f if math.isfinite(f) else None
