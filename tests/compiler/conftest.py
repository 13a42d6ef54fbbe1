"""Test designs for the compiler: RoboGrammar's four README designs (ROBOGRAMMAR.md §6)
and a wheeled quadruped (rule 20, `end_limb_with_wheel`), replayed with the grammar."""

from __future__ import annotations

import functools

import pytest

from robomorph.shared.compiler import TERRAINS
from robomorph.shared.grammar import (
    applicable_matches,
    apply_rule,
    build_links,
    initial_graph,
    load_grammar,
)
from robomorph.shared.grammar.robot import Link

SEQUENCES = {
    "frozen": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8],
    "ridged": [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9,
               9, 8],
    "flat": [0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2,
             12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3],
    "gap": [0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4,
            5, 15, 9, 8, 8],
    # Three body segments, a leg pair on the first and the last, each leg a swing-jointed
    # link ending in a wheel (velocity servo): 15 links, 4 wheels, no overlap at rest.
    "wheels": [0, 7, 1, 1, 6, 10, 10, 2, 3, 2, 16, 8, 20, 16, 8, 20],
}  # fmt: skip

DESIGNS = tuple(SEQUENCES)


@functools.cache
def links_for(name: str) -> tuple[Link, ...]:
    return tuple(links_from_sequence(tuple(SEQUENCES[name])))


@functools.cache
def links_from_sequence(seq: tuple[int, ...]) -> tuple[Link, ...]:
    grammar = load_grammar()
    graph = initial_graph(grammar)
    for i in seq:
        rule = grammar.rules[i]
        graph = apply_rule(grammar, rule, graph, applicable_matches(rule, graph)[0])
    return tuple(build_links(graph))


@pytest.fixture
def design_links(design):
    """The links of the parametrized `design`."""
    return list(links_for(design))


@pytest.fixture
def get_links():
    """`get_links(name)` or `get_links((rule, ...))`: the links of a design."""

    def get(which):
        if isinstance(which, str):
            return list(links_for(which))
        return list(links_from_sequence(tuple(which)))

    return get


def pytest_generate_tests(metafunc):
    if "design" in metafunc.fixturenames:
        metafunc.parametrize("design", DESIGNS)
    if "terrain" in metafunc.fixturenames:
        metafunc.parametrize("terrain", tuple(TERRAINS))
    if "self_collisions" in metafunc.fixturenames:
        metafunc.parametrize("self_collisions", (False, True), ids=("nocoll", "selfcoll"))
