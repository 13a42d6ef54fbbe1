"""render_prompt: the exact generation-1 prompt of a run."""

from __future__ import annotations

from robomorph.shared.evolution import Evolution, EvolutionConfig, render_prompt


def test_render_prompt_is_what_generation_one_sends(grammar):
    text = render_prompt("flat", 0)
    header, _, body = text.partition("\n\n")
    assert header.startswith("# generation 1 prompt: terrain flat") and "seed 0" in header
    evolution = Evolution(EvolutionConfig(seed=0), grammar)
    _, requests = evolution.ask(evolution.init())
    assert body == requests[0].prompt.render()
    assert requests[0].prompt.hash in header
    assert "flat" not in body  # the paper's prompt does not name the terrain


def test_render_prompt_depends_on_the_seed_not_the_terrain():
    assert (
        render_prompt("flat", 1).split("\n", 1)[1] == render_prompt("frozen", 1).split("\n", 1)[1]
    )
    assert render_prompt("flat", 1) != render_prompt("flat", 2)
