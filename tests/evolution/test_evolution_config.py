"""EvolutionConfig: the paper's defaults, bounds that name the field, the strategies."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from robomorph.shared.evolution import (
    EVOLUTION_STRATEGIES,
    EvolutionConfig,
    default_evolution_config,
)


def test_defaults_are_the_papers_settings():
    c = default_evolution_config()
    assert (c.k, c.population, c.generations, c.temperature) == (3, 32, 50, 1.0)
    assert c.fitness_in_prompt is False and c.few_shot_mode == "evolve"
    assert c.llm_model == "gpt-4o" and c.generator == "llm"
    assert c.repair_round is False and c.reevaluate_duplicates is False


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("k", 0), ("k", 65), ("population", 0), ("population", 1025), ("generations", 0),
        ("generations", 1001), ("temperature", -0.1), ("temperature", 2.5), ("seed", -1),
        ("budget_usd", 0.0), ("crossover_rate", 1.5), ("few_shot_mode", "evolution"),
        ("generator", "gpt"), ("llm_model", ""), ("llm_model", "gpt 4o"),
        ("llm_base_url", "ftp://example.com"), ("unknown_field", 1),
    ],
)  # fmt: skip
def test_out_of_bounds_values_name_the_field(field, value):
    with pytest.raises(ValidationError) as exc:
        EvolutionConfig(**{field: value})
    assert exc.value.errors()[0]["loc"] == (field,)


def test_config_is_frozen_and_normalises_the_base_url():
    c = EvolutionConfig(llm_base_url=" http://127.0.0.1:8000/v1/ ")
    assert c.llm_base_url == "http://127.0.0.1:8000/v1"
    with pytest.raises(ValidationError):
        c.k = 4  # type: ignore[misc]


def test_fitness_in_prompt_needs_evolved_few_shots():
    with pytest.raises(ValidationError, match="fitness_in_prompt"):
        EvolutionConfig(fitness_in_prompt=True, few_shot_mode="fixed")


def test_the_four_ablation_strategies_are_valid_configs():
    modes = {name: EvolutionConfig(**o) for name, o in EVOLUTION_STRATEGIES.items()}
    assert modes["zero_shot"].few_shot_mode == "zero_shot"
    assert modes["prompting_without_evolution"].few_shot_mode == "fixed"
    assert modes["evolution_with_fitness"].fitness_in_prompt
    assert modes["evolution_without_fitness"] == EvolutionConfig()
