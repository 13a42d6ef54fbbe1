"""Design generators: what turns a `GenerationRequest` into a `Proposal`.

The paper's generator is the LLM (`LLMGenerator`, in `llm_generator.py`); §Discussion
asks for "a traditional evolutionary algorithm (random mutation and crossover on the
same grammar) as a baseline", which is `MutationGenerator`: parents are the request's
few-shots (Q's designs under `evolve`), each child one grammar mutation of a parent or,
with probability `crossover_rate`, a crossover of two. It needs no network, so it is
also the offline generator. `RandomGenerator` samples fresh designs every time.

Every generator is seeded per request (`request.seed`), so its output does not depend
on how requests are batched. `make_generator` looks one up by name.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

from robomorph.shared.design import (
    DEFAULT_LIMITS,
    Design,
    Limits,
    crossover_designs,
    mutate_design,
    parse_design,
    print_design,
    sample_design,
)
from robomorph.shared.errors import NotFoundError, RoboMorphError
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.evolution.records import GenerationRequest, Proposal
from robomorph.shared.grammar import Grammar, load_grammar


@runtime_checkable
class Generator(Protocol):
    """Produces exactly one proposal per request, with the request's slot. `seed` is the
    generation's seed (requests carry their own per-slot seeds)."""

    name: str

    def generate(self, requests: Sequence[GenerationRequest], *, seed: int) -> list[Proposal]: ...


def propose(
    generator: Generator, requests: Sequence[GenerationRequest], *, seed: int
) -> list[Proposal]:
    """A generation's proposals: a slot that re-measures a member of Q (`request.remeasure`,
    `elite_draws`) proposes that design; the other requests go to the generator."""
    proposals = [r.remeasure.as_remeasure(r.slot) for r in requests if r.remeasure is not None]
    asked = [r for r in requests if r.remeasure is None]
    if asked:
        proposals += generator.generate(asked, seed=seed)
    return proposals


class RandomGenerator:
    """Fresh random designs from the grammar (RoboGrammar's random rollouts)."""

    name = "random"

    def __init__(self, grammar: Grammar | None = None, limits: Limits = DEFAULT_LIMITS) -> None:
        self.grammar = grammar or load_grammar()
        self.limits = limits

    def generate(self, requests: Sequence[GenerationRequest], *, seed: int) -> list[Proposal]:
        out = []
        for request in requests:
            try:
                design = sample_design(random.Random(request.seed), self.grammar, self.limits)
            except RoboMorphError as exc:
                out.append(Proposal.failed(request.slot, exc.code, exc.message))
                continue
            out.append(_proposal(request, design))
        return out


class MutationGenerator:
    """The non-LLM evolutionary baseline: mutate or cross the request's few-shots with
    the grammar operators; with no few-shots, sample at random."""

    name = "mutation"

    def __init__(
        self,
        grammar: Grammar | None = None,
        *,
        crossover_rate: float = 0.2,
        limits: Limits = DEFAULT_LIMITS,
    ) -> None:
        if not 0.0 <= crossover_rate <= 1.0:
            raise ValueError(f"crossover_rate must be in [0, 1], got {crossover_rate}")
        self.grammar = grammar or load_grammar()
        self.crossover_rate = crossover_rate
        self.limits = limits

    def generate(self, requests: Sequence[GenerationRequest], *, seed: int) -> list[Proposal]:
        parsed: dict[str, Design] = {}
        out = []
        for request in requests:
            try:
                for shot in request.fewshots:
                    if shot.design_text not in parsed:
                        parsed[shot.design_text] = parse_design(shot.design_text)
                parents = [parsed[shot.design_text] for shot in request.fewshots]
                design = self.child(parents, random.Random(request.seed))
            except RoboMorphError as exc:
                out.append(Proposal.failed(request.slot, exc.code, exc.one_line()))
                continue
            out.append(_proposal(request, design))
        return out

    def child(self, parents: list[Design], rng: random.Random) -> Design:
        """One design from `parents`: a crossover of two (at `crossover_rate`), else a
        mutation of one; with none, a random sample."""
        if not parents:
            return sample_design(rng, self.grammar, self.limits)
        if len(parents) >= 2 and rng.random() < self.crossover_rate:
            a, b = rng.sample(parents, 2)
            return crossover_designs(a, b, rng, self.grammar, self.limits)
        return mutate_design(rng.choice(parents), rng, self.grammar, self.limits)


def _proposal(request: GenerationRequest, design: Design) -> Proposal:
    # print_design, not canonical_text: the loop canonicalises anyway, and a derivation
    # here would double the cost of an offline proposal.
    return Proposal(
        slot=request.slot, design_text=print_design(design), reasoning=design.reason or ""
    )


# --- registry ------------------------------------------------------------------------


def _make_llm(config: EvolutionConfig, grammar: Grammar | None, **options: Any) -> Generator:
    from robomorph.shared.evolution.llm_generator import LLMGenerator

    return LLMGenerator(config, grammar, **options)


def _make_mutation(config: EvolutionConfig, grammar: Grammar | None, **options: Any) -> Generator:
    return MutationGenerator(grammar, crossover_rate=config.crossover_rate, **options)


def _make_random(config: EvolutionConfig, grammar: Grammar | None, **options: Any) -> Generator:
    return RandomGenerator(grammar, **options)


GENERATORS: dict[str, Callable[..., Generator]] = {
    "llm": _make_llm,
    "mutation": _make_mutation,
    "random": _make_random,
}


def generator_names() -> list[str]:
    return sorted(GENERATORS)


def make_generator(
    config: EvolutionConfig,
    *,
    grammar: Grammar | None = None,
    name: str | None = None,
    **options: Any,
) -> Generator:
    """The generator `name` (default: `config.generator`), built from the config.
    `options` go to its constructor (e.g. `client=` for the LLM generator)."""
    name = name or config.generator
    factory = GENERATORS.get(name)
    if factory is None:
        raise NotFoundError(
            f"unknown generator {name!r}; valid generators: {', '.join(generator_names())}",
            code="unknown_generator",
        )
    return factory(config, grammar, **options)
