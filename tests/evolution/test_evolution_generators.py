"""Offline generators: seeded, valid, parents from the few-shots; the registry."""

from __future__ import annotations

import pytest

from robomorph.shared.design import design_id, parse_design, validate_design
from robomorph.shared.errors import NotFoundError
from robomorph.shared.evolution import (
    GENERATORS,
    Evolution,
    EvolutionConfig,
    LLMGenerator,
    MutationGenerator,
    RandomGenerator,
    generator_names,
    make_generator,
)


def requests_for(grammar, **overrides):
    cfg = EvolutionConfig(**{"k": 2, "population": 4, "seed": 9, **overrides})
    evolution = Evolution(cfg, grammar)
    _, requests = evolution.ask(evolution.init())
    return requests


def ids(grammar, proposals):
    return [
        design_id(validate_design(parse_design(p.design_text), grammar).graph) for p in proposals
    ]


def test_mutation_children_are_valid_edits_of_the_few_shots(grammar):
    requests = requests_for(grammar, crossover_rate=0.0)
    proposals = MutationGenerator(grammar, crossover_rate=0.0).generate(requests, seed=0)
    assert [p.slot for p in proposals] == [0, 1, 2, 3]
    assert all(p.error_code is None and "Mutation" in p.reasoning for p in proposals)
    parents = {s.design_id for s in requests[0].fewshots}
    assert len(set(ids(grammar, proposals)) - parents) >= 3  # mutations change the robot


def test_mutation_crosses_parents_at_the_crossover_rate(grammar):
    proposals = MutationGenerator(grammar, crossover_rate=1.0).generate(
        requests_for(grammar), seed=0
    )
    assert all("Crossover" in p.reasoning for p in proposals)
    ids(grammar, proposals)


def test_mutation_without_few_shots_samples_at_random(grammar):
    requests = requests_for(grammar, few_shot_mode="zero_shot")
    proposals = MutationGenerator(grammar).generate(requests, seed=0)
    assert all("Sampled at random" in p.reasoning for p in proposals)


@pytest.mark.parametrize("make", [lambda g: MutationGenerator(g), lambda g: RandomGenerator(g)])
def test_offline_generators_are_seeded_per_request(grammar, make):
    requests = requests_for(grammar)
    first = make(grammar).generate(requests, seed=0)
    assert first == make(grammar).generate(requests, seed=1)  # the request seeds decide
    assert make(grammar).generate(list(reversed(requests)), seed=0) == list(reversed(first))
    assert len({p.design_text for p in first}) > 1


def test_registry_builds_each_generator_and_names_the_valid_ones(grammar):
    cfg = EvolutionConfig(crossover_rate=0.7)
    assert generator_names() == sorted(GENERATORS) == ["llm", "mutation", "random"]
    assert isinstance(make_generator(cfg, grammar=grammar, name="mutation"), MutationGenerator)
    assert make_generator(cfg, grammar=grammar, name="mutation").crossover_rate == 0.7
    assert isinstance(make_generator(cfg, grammar=grammar, name="random"), RandomGenerator)
    assert isinstance(make_generator(cfg, grammar=grammar), LLMGenerator)  # no client built yet
    with pytest.raises(NotFoundError) as exc:
        make_generator(cfg, name="genetic")
    assert exc.value.code == "unknown_generator"
    assert "llm, mutation, random" in exc.value.message
