"""Sampling, mutation and crossover: seeded, reproducible and always grammar-valid."""

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from robomorph.shared.design import (
    body_plan,
    canonical_text,
    crossover_designs,
    derive,
    design_id,
    mutate_design,
    parse_design,
    sample_design,
    sample_designs,
    to_rule_indices,
    validate_design,
)


def test_sampling_is_seeded_and_reproducible():
    a = [canonical_text(d) for d in sample_designs(7, 5)]
    b = [canonical_text(d) for d in sample_designs(7, 5)]
    c = [canonical_text(d) for d in sample_designs(8, 5)]
    assert a == b and a != c


def test_mutation_changes_the_robot_and_stays_valid():
    parent = sample_design(3)
    pid = design_id(derive(parent).graph)
    children = [mutate_design(parent, random.Random(i)) for i in range(20)]
    ids = {design_id(validate_design(c).graph) for c in children}
    assert pid not in ids or len(ids) > 1
    assert len(ids) > 5


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_operators_produce_valid_designs_that_round_trip(seed):
    rng = random.Random(seed)
    a, b = sample_design(rng), sample_design(rng)
    for d in (a, b, mutate_design(a, rng), crossover_designs(a, b, rng)):
        derivation = validate_design(d)
        text = canonical_text(d)
        again = parse_design(text)
        assert again == d
        assert design_id(validate_design(again).graph) == design_id(derivation.graph)
        assert to_rule_indices(d)
        plan = body_plan(derivation.graph)
        assert plan.hinges >= 1
