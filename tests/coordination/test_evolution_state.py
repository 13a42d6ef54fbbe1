"""The evolution state on the run row: one engine per configuration, the initial
few-shots, proposal checks, remembered fitness and evaluation seeds."""

import pytest

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.evolution_state import EngineCache
from robomorph.shared.protocol.messages import DesignProposal
from tests.coordination.bench import config


def test_one_engine_serves_every_run_of_a_configuration():
    engines = EngineCache()
    a, b = config(seed=1), config(seed=1)
    assert engines(a) is engines(b) and len(engines) == 1
    # a field the engine does not read (the run's name) shares it; one it reads does not
    assert engines(a.model_copy(update={"name": "other"})) is engines(a)
    assert engines(config(seed=2)) is not engines(a) and len(engines) == 2


def test_the_cache_starts_empty_again_past_its_limit():
    engines = EngineCache(limit=1)
    first = engines(config(seed=1))
    engines(config(seed=2))
    assert len(engines) == 2
    engines(config(seed=3))  # over the limit: the cache was emptied, then this one added
    assert len(engines) == 1
    assert engines(config(seed=1)) is not first  # built afresh, to the same effect


def test_the_initial_state_has_k_random_fewshots_from_the_runs_seed():
    cfg = config(k=3, seed=4)
    state = evolution_state.initial_state(cfg)
    shots = evolution_state.fewshots(state, cfg)
    assert len(shots) == 3 and all(f["design_text"] and f["fitness"] is None for f in shots)
    assert evolution_state.initial_state(cfg) == state


def test_a_valid_proposal_gets_its_canonical_text_id_and_plan():
    cfg = config(k=2)
    text = evolution_state.fewshots(evolution_state.initial_state(cfg), cfg)[0]["design_text"]
    checked = evolution_state.check_proposal(DesignProposal(text=text), cfg)
    assert checked.ok and checked.design_id and checked.text
    assert {"summary", "leg_pairs", "wheels", "hinges"} <= set(checked.plan)
    assert (
        evolution_state.check_proposal(DesignProposal(text=checked.text), cfg).design_id
        == checked.design_id
    )


@pytest.mark.parametrize(
    ("proposal", "code"),
    [
        ({}, "no_design"),
        ({"text": None, "error_code": "llm_timeout", "error_message": "slow"}, "llm_timeout"),
    ],
)
def test_a_proposal_without_a_design_keeps_its_error(proposal, code):
    checked = evolution_state.check_proposal(DesignProposal(**proposal), config())
    assert not checked.ok and checked.error_code == code and checked.error_message


def test_a_proposal_that_does_not_parse_names_its_error():
    checked = evolution_state.check_proposal(DesignProposal(text="this is not a design"), config())
    assert not checked.ok and checked.error_code and checked.error_message
    assert checked.text == "this is not a design"


def test_without_elite_draws_no_slot_remeasures():
    cfg = config(elite_draws=1)
    assert evolution_state.remeasure(evolution_state.initial_state(cfg), cfg, 0) is None


def test_remembered_fitness_is_the_engines_mean_or_none():
    state = {"evaluated": {"d1": 0.25}}
    assert evolution_state.remembered_fitness(state, "d1") == 0.25
    assert evolution_state.remembered_fitness(state, "d2") is None
    assert evolution_state.remembered_fitness({}, "d1") is None


def test_evaluation_seeds_are_per_slot_and_fit_31_bits():
    seeds = {evolution_state.evaluation_seed(7, g, s) for g in range(3) for s in range(4)}
    assert len(seeds) == 12 and all(0 <= x < 2**31 for x in seeds)
    assert evolution_state.evaluation_seed(7, 1, 2) == evolution_state.evaluation_seed(7, 1, 2)
