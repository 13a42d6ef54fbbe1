"""Algorithm 1 as ask/tell: Q, few-shots, invalid proposals, reuse, determinism."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robomorph.shared.design import parse_design, validate_design
from robomorph.shared.evolution import (
    Elite,
    Evolution,
    EvolutionConfig,
    EvolutionError,
    EvolutionState,
    MutationGenerator,
    Proposal,
    build_user_prompt,
    propose,
    run_evolution,
)
from robomorph.shared.evolution.loop import _admit
from tests.evolution.support import CountingEvaluator, PoolGenerator, plan_fitness


def drive(evolution, generator, evaluate, state=None):
    """Run generations by hand, yielding the state after each. Slots that re-measure a
    member of Q are answered here, as `run_evolution` does."""
    state = state or evolution.init()
    while not state.done:
        state, requests = evolution.ask(state)
        proposals = propose(generator, requests, seed=state.generation)
        state, candidates = evolution.tell_proposals(state, proposals)
        todo = [c for c in candidates if c.evaluate]
        if todo:
            values = evaluate(todo)
            state = evolution.tell_fitness(
                state, {c.slot: v for c, v in zip(todo, values, strict=True)}
            )
        yield state


def expected_q(records, k):
    """Top K distinct design ids over every finite evaluation, ties to the older."""
    best = {}
    for r in records:
        if r.source == "new" and r.fitness is not None:
            key = (r.fitness, -r.generation, -r.slot)
            if r.design_id not in best or key > best[r.design_id]:
                best[r.design_id] = key
    ranked = sorted(best.items(), key=lambda item: item[1], reverse=True)[:k]
    return [(design_id, key[0]) for design_id, key in ranked]


def config(**overrides):
    settings = {"k": 3, "population": 8, "generations": 4, "seed": 5, "generator": "mutation"}
    return EvolutionConfig(**{**settings, **overrides})


def test_q_always_holds_the_top_k_distinct_designs(grammar, pool, evaluator):
    evolution = Evolution(config(), grammar)
    generator = PoolGenerator(pool, invalid_rate=0.2)
    seen = []
    for state in drive(evolution, generator, evaluator):
        seen.extend(state.last.records)
        assert [(e.design_id, e.fitness) for e in state.q] == expected_q(seen, 3)
        assert len({e.design_id for e in state.q}) == len(state.q) <= 3
        assert [e.fitness for e in state.q] == sorted((e.fitness for e in state.q), reverse=True)


def test_each_generation_asks_for_exactly_population_designs(grammar, pool, evaluator):
    evolution = Evolution(config(population=5), grammar)
    generator = PoolGenerator(pool, invalid_rate=0.3)
    states = list(drive(evolution, generator, evaluator))
    assert len(states) == 4 and states[-1].done and states[-1].generation == 5
    for g, state in enumerate(states, start=1):
        asked = [r for r in generator.requests if r.generation == g]
        assert [r.slot for r in asked] == list(range(5))
        assert len({r.seed for r in asked}) == 5
        assert [r.slot for r in state.last.records] == list(range(5))
        assert state.history[-1].proposals == 5


def test_invalid_proposals_are_recorded_with_their_error_and_skipped(grammar, pool, evaluator):
    evolution = Evolution(config(population=12, generations=2), grammar)
    generator = PoolGenerator(pool, invalid_rate=0.3, missing_rate=0.2)
    states = list(drive(evolution, generator, evaluator))
    records = [r for state in states for r in state.last.records]
    invalid = [r for r in records if not r.valid]
    codes = {r.error_code for r in invalid}
    assert codes <= {"bad_line", "unknown_rule", "incomplete_derivation", "unreadable_reply"}
    assert len(codes) >= 3
    for r in invalid:
        assert r.error_message and r.fitness is None and r.source is None and not r.told
        if r.error_code == "unreadable_reply":
            assert r.raw == "blah" and r.design_text is None
        else:
            assert r.design_text is not None  # the text as proposed, for the record
    assert len(evaluator.calls) == sum(1 for r in records if r.source == "new")
    history = states[-1].history
    assert sum(s.invalid for s in history) == len(invalid)
    assert sum(sum(s.error_codes.values()) for s in history) == len(invalid)
    assert all(s.valid + s.invalid == 12 for s in history)


def test_best_fitness_never_decreases_and_is_q_best(grammar, pool, evaluator):
    evolution = Evolution(config(population=6, generations=5), grammar)
    *_, state = drive(evolution, PoolGenerator(pool, invalid_rate=0.2), evaluator)
    curve = [s.best_fitness for s in state.history]
    known = [c for c in curve if c is not None]
    assert known == sorted(known)
    assert curve[-1] == state.q[0].fitness == state.best_fitness
    for s in state.history:
        if s.max_fitness is not None:
            assert s.max_fitness <= s.best_fitness


@pytest.mark.parametrize("bad", [None, math.nan, math.inf, -math.inf])
def test_a_failed_evaluation_never_enters_q(grammar, pool, bad):
    winner = pool[0].id

    def evaluate(candidates):
        return [1.0 if c.design_id == winner else bad for c in candidates]

    evolution = Evolution(config(population=10, generations=2), grammar)
    generator = PoolGenerator([pool[0], *pool[1:4]])
    *_, state = drive(evolution, generator, evaluate)
    assert [e.design_id for e in state.q] == [winner]
    failed = [r for r in state.last.records if r.failed]
    assert failed and all(r.fitness is None for r in failed)
    assert state.history[-1].failed == sum(1 for r in failed if r.source == "new")
    assert set(state.evaluated) == {winner}  # failures are not remembered


def test_failed_designs_are_evaluated_again_when_proposed_again(grammar, pool):
    calls = []

    def evaluate(candidates):
        calls.extend(c.design_id for c in candidates)
        return [None for _ in candidates]

    evolution = Evolution(config(population=4, generations=3), grammar)
    list(drive(evolution, PoolGenerator(pool[:1]), evaluate))
    assert calls == [pool[0].id] * 3  # once per generation: within one, duplicates share it


def healthy(pool, n):
    """The first `n` pool designs whose evaluation succeeds."""
    return [d for d in pool if not math.isnan(plan_fitness(d.plan))][:n]


def test_duplicates_are_reused_not_reevaluated(grammar, pool, evaluator):
    evolution = Evolution(config(population=6, generations=3), grammar)
    *_, state = drive(evolution, PoolGenerator(healthy(pool, 3)), evaluator)
    assert sorted(evaluator.calls) == sorted(set(evaluator.calls))  # each id evaluated once
    reused = [s.reused for s in state.history]
    assert sum(reused) > 0 and sum(s.duplicates for s in state.history) > 0
    for r in state.last.records:
        assert r.told
        if r.source in ("reused", "duplicate"):
            assert r.fitness == plan_fitness(r.plan)


def test_reevaluate_duplicates_evaluates_every_valid_proposal(grammar, pool, evaluator):
    evolution = Evolution(config(population=6, generations=3, reevaluate_duplicates=True), grammar)
    *_, state = drive(evolution, PoolGenerator(healthy(pool, 3)), evaluator)
    assert len(evaluator.calls) == 18
    assert all(s.reused == s.duplicates == 0 for s in state.history)


def test_few_shots_carry_no_fitness_unless_configured(grammar, pool, evaluator):
    for with_fitness in (False, True):
        evolution = Evolution(config(generations=2, fitness_in_prompt=with_fitness), grammar)
        generator = PoolGenerator(pool)
        states = list(drive(evolution, generator, evaluator))
        second = [r for r in generator.requests if r.generation == 2]
        user = second[0].prompt.messages[-1].content
        assert second[0].with_fitness is with_fitness
        assert ("Fitness:" in user) is with_fitness
        if with_fitness:
            q = states[0].q
            for elite in q:
                assert f"Fitness: {elite.fitness:.4f}" in user
        first = [r for r in generator.requests if r.generation == 1]
        assert "Fitness:" not in first[0].prompt.messages[-1].content  # random seeds: none


def test_evolve_few_shots_are_q_then_the_initial_designs(grammar, pool):
    winner = pool[1]

    def evaluate(candidates):
        return [1.0 if c.design_id == winner.id else None for c in candidates]

    evolution = Evolution(config(generations=2), grammar)
    init = evolution.init()
    states = list(drive(evolution, PoolGenerator(pool), evaluate, init))
    after_first = states[0]
    assert [e.design_id for e in after_first.q] == [winner.id]
    shots = after_first.fewshots
    assert len(shots) == 3 and shots[0].design_id == winner.id and shots[0].fitness == 1.0
    assert shots[0].reasoning == f"because {winner.id}"
    assert shots[1:] == init.initial_fewshots[:2]


def test_evolve_few_shots_follow_q(grammar, pool, evaluator):
    evolution = Evolution(config(), grammar)
    for state in drive(evolution, PoolGenerator(pool), evaluator):
        assert [s.design_text for s in state.fewshots] == [e.design_text for e in state.q]


def test_fixed_mode_keeps_the_initial_random_few_shots(grammar, pool, evaluator):
    evolution = Evolution(config(few_shot_mode="fixed"), grammar)
    init = evolution.init()
    generator = PoolGenerator(pool)
    states = list(drive(evolution, generator, evaluator, init))
    assert states[-1].q  # Q is still kept, for the record
    assert all(r.fewshots == init.initial_fewshots for r in generator.requests)
    assert len({r.prompt.hash for r in generator.requests}) == 1


def test_zero_shot_mode_sends_no_few_shots(grammar, pool, evaluator):
    evolution = Evolution(config(few_shot_mode="zero_shot"), grammar)
    init = evolution.init()
    assert init.initial_fewshots == () == init.fewshots
    generator = PoolGenerator(pool)
    list(drive(evolution, generator, evaluator, init))
    for r in generator.requests:
        assert r.fewshots == ()
        assert r.prompt.messages[-1].content == build_user_prompt()


def test_initial_few_shots_are_seeded_random_valid_designs(grammar):
    a = Evolution(config(seed=1), grammar).init()
    b = Evolution(config(seed=1), grammar).init()
    c = Evolution(config(seed=2), grammar).init()
    assert a == b and a.initial_fewshots != c.initial_fewshots
    assert len(a.initial_fewshots) == 3 and a.fewshots == a.initial_fewshots
    for shot in a.initial_fewshots:
        validate_design(parse_design(shot.design_text), grammar)
        assert shot.fitness is None and "random" in shot.reasoning


def test_ties_keep_the_older_design(grammar, pool):
    evolution = Evolution(config(population=8, generations=2), grammar)
    *_, state = drive(evolution, PoolGenerator(pool), lambda cs: [1.0] * len(cs))
    assert all(e.generation == 1 for e in state.q)
    slots = [e.slot for e in state.q]
    assert slots == sorted(slots)


def test_fitness_arrival_order_does_not_change_the_result(grammar, pool):
    def run(order):
        evolution = Evolution(config(population=8, generations=2), grammar)
        generator = PoolGenerator(pool, invalid_rate=0.2)
        state = evolution.init()
        while not state.done:
            state, requests = evolution.ask(state)
            state, candidates = evolution.tell_proposals(
                state, generator.generate(requests, seed=0)
            )
            todo = [c for c in candidates if c.evaluate]
            for c in order(todo):
                state = evolution.tell_fitness(state, {c.slot: plan_fitness(c.plan)})
        return state

    together = run(lambda todo: todo)
    backwards = run(lambda todo: list(reversed(todo)))
    assert together.q == backwards.q
    assert together.history == backwards.history


def test_generation_ends_only_when_every_candidate_is_told(grammar, pool):
    evolution = Evolution(config(population=6, generations=2), grammar)
    state, requests = evolution.ask(evolution.init())
    state, candidates = evolution.tell_proposals(
        state, PoolGenerator(pool).generate(requests, seed=0)
    )
    todo = [c for c in candidates if c.evaluate]
    assert len(todo) >= 2
    state = evolution.tell_fitness(state, {todo[0].slot: 1.0})
    assert state.phase == "fitness" and state.generation == 1
    state = evolution.tell_fitness(state, {c.slot: 0.5 for c in todo[1:]})
    assert state.phase == "ask" and state.generation == 2 and len(state.history) == 1


def test_misuse_of_ask_and_tell_is_refused(grammar, pool):
    evolution = Evolution(config(population=3), grammar)
    state = evolution.init()
    with pytest.raises(EvolutionError) as exc:
        evolution.tell_fitness(state, {0: 1.0})
    assert exc.value.code == "wrong_phase"
    state, requests = evolution.ask(state)
    with pytest.raises(EvolutionError) as exc:
        evolution.ask(state)
    assert exc.value.code == "wrong_phase"
    proposals = PoolGenerator(pool).generate(requests, seed=0)
    with pytest.raises(EvolutionError) as exc:
        evolution.tell_proposals(state, proposals[:2])
    assert exc.value.code == "bad_slots"
    garbage = Proposal(slot=2, design_text="nonsense")
    state, candidates = evolution.tell_proposals(state, [*proposals[:2], garbage])
    with pytest.raises(EvolutionError) as exc:
        evolution.tell_fitness(state, {2: 1.0})
    assert exc.value.code == "not_evaluated"
    with pytest.raises(EvolutionError) as exc:
        evolution.tell_fitness(state, {7: 1.0})
    assert exc.value.code == "unknown_slot"
    with pytest.raises(EvolutionError) as exc:
        evolution.tell_fitness(state, {candidates[0].slot: "fast"})
    assert exc.value.code == "bad_fitness"


def test_state_round_trips_through_json_mid_generation(grammar, pool, evaluator):
    evolution = Evolution(config(population=6, generations=2), grammar)
    generator = PoolGenerator(pool, invalid_rate=0.2)
    state, requests = evolution.ask(evolution.init())
    state, candidates = evolution.tell_proposals(state, generator.generate(requests, seed=0))
    restored = EvolutionState.model_validate_json(state.model_dump_json())
    assert restored == state
    todo = [c for c in candidates if c.evaluate]
    results = {c.slot: v for c, v in zip(todo, evaluator(todo), strict=True)}
    assert Evolution(evolution.config, grammar).tell_fitness(
        restored, results
    ) == evolution.tell_fitness(state, results)


def test_budget_exceeded_stops_the_run(grammar):
    class Broke:
        name = "broke"

        def generate(self, requests, *, seed):
            return [Proposal.failed(r.slot, "llm_budget_exceeded", "spent") for r in requests]

    result = run_evolution(config(generations=5), Broke(), lambda cs: [])
    assert result.state.done and result.state.stop_reason == "budget_exceeded"
    assert len(result.history) == 1 and result.history[0].error_codes == {"llm_budget_exceeded": 8}
    assert result.best is None


def test_run_is_deterministic_design_for_design(grammar):
    def run(seed):
        cfg = config(population=4, generations=3, k=2, seed=seed, crossover_rate=0.5)
        result = run_evolution(
            cfg, MutationGenerator(grammar, crossover_rate=0.5), CountingEvaluator()
        )
        return [
            (r.generation, r.slot, r.design_id, r.design_text, r.fitness, r.source)
            for g in result.generations
            for r in g.records
        ]

    first = run(3)
    assert first == run(3)
    assert first != run(4)
    assert len(first) == 12


def test_run_evolution_reports_progress_and_builds_the_configured_generator(grammar):
    seen = []
    cfg = config(population=3, generations=2, generator="random")
    result = run_evolution(
        cfg, None, CountingEvaluator(), progress=lambda s, st: seen.append((s, st))
    )
    assert [s.generation for s, _ in seen] == [1, 2]
    assert seen[-1][1] is result.state
    assert len(result.generations) == 2 and result.best_curve == [
        s.best_fitness for s in result.history
    ]


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 5),
    st.lists(st.tuples(st.integers(0, 6), st.integers(-3, 3)), max_size=30),
    st.randoms(use_true_random=False),
)
def test_q_update_is_top_k_distinct_whatever_the_arrival_order(k, told, rng):
    """Offering Q every told design, in any order, leaves the top K distinct designs by
    (fitness, older first): the strict-improvement replacement of Algorithm 1."""
    elites = [
        Elite(
            fitness=float(f), design_text="x", reasoning="", design_id=f"d{i}", generation=1, slot=n
        )
        for n, (i, f) in enumerate(told)
    ]
    shuffled = list(elites)
    rng.shuffle(shuffled)
    for order in (elites, shuffled):
        q = ()
        for e in order:
            q = _admit(q, e, k)
        best = {}
        for e in elites:
            if e.design_id not in best or e.rank_key() > best[e.design_id].rank_key():
                best[e.design_id] = e
        assert list(q) == sorted(best.values(), key=Elite.rank_key, reverse=True)[:k]


# -- drawing a design more than once (elite_draws, reevaluate_duplicates) ---------------


class NoisyEvaluator:
    """Each evaluation of a design is another draw: plan fitness plus a jitter that
    depends on how many times that design was drawn before, so draws of one design differ."""

    def __init__(self) -> None:
        self.draws: dict[str, list[float]] = {}

    def __call__(self, candidates):
        out = []
        for c in candidates:
            base = plan_fitness(c.plan)
            seen = self.draws.setdefault(c.design_id, [])
            value = (
                base
                if math.isnan(base)
                else base + 0.3 * math.sin(7 * len(seen) + len(c.design_id))
            )
            if not math.isnan(value):
                seen.append(value)
            out.append(value)
        return out


@pytest.mark.parametrize(
    "overrides",
    [{"elite_draws": 3}, {"reevaluate_duplicates": True}],
    ids=["elite_draws", "reevaluate"],
)
def test_a_design_drawn_again_is_ranked_by_the_mean_of_its_draws(grammar, pool, overrides):
    evaluate = NoisyEvaluator()
    generator = PoolGenerator(healthy(pool, 5))
    result = run_evolution(config(population=6, generations=5, **overrides), generator, evaluate)
    assert all(r.remeasure is None for r in generator.requests)  # the generator never sees them
    state = result.state
    for key, draws in evaluate.draws.items():
        assert state.draws[key] == len(draws)
        assert state.evaluated[key] == pytest.approx(sum(draws) / len(draws))
    assert any(len(d) > 1 for d in evaluate.draws.values())
    for elite in state.q:
        draws = evaluate.draws[elite.design_id]
        assert elite.draws == len(draws) and elite.fitness == pytest.approx(sum(draws) / len(draws))
    assert [e.fitness for e in state.q] == sorted((e.fitness for e in state.q), reverse=True)
    if "elite_draws" in overrides:
        assert max(len(d) for d in evaluate.draws.values()) <= 3
        assert sum(s.remeasured for s in result.history) > 0


def test_elite_draws_spend_the_first_slots_on_qs_members(grammar, pool):
    evolution = Evolution(config(population=6, generations=4, k=3, elite_draws=2), grammar)
    generator = PoolGenerator(healthy(pool, 6))
    previous = evolution.init()
    for state in drive(evolution, generator, NoisyEvaluator(), previous):
        due = [e for e in previous.q if e.draws < 2]
        records = state.last.records
        assert [r.design_id for r in records[: len(due)]] == [e.design_id for e in due]
        assert all(r.source == "remeasure" and r.told for r in records[: len(due)])
        assert "remeasure" not in {r.source for r in records[len(due) :]}
        assert state.history[-1].remeasured == len(due)
        asked = [r for r in generator.requests if r.generation == state.last.generation]
        assert [r.slot for r in asked] == list(range(len(due), 6))  # the rest: generator's
        previous = state
    assert any(e.draws == 2 for e in previous.q)


def test_one_lucky_draw_no_longer_holds_a_place_in_q(grammar, pool):
    designs = healthy(pool, 4)
    lucky = designs[0].id

    def evaluate(candidates):
        out = []
        for c in candidates:
            if c.design_id == lucky:
                out.append(1.0 if c.source == "new" else -1.0)  # a fast first episode, then not
            else:
                out.append(0.5)
        return out

    def final_q(**overrides):
        generator = PoolGenerator(designs)
        result = run_evolution(
            config(population=8, generations=3, k=2, **overrides), generator, evaluate
        )
        assert lucky in {r.design_id for r in result.generations[0].records}
        return result.state

    one_draw = final_q()
    assert one_draw.q[0].design_id == lucky and one_draw.q[0].fitness == 1.0  # the paper's Q
    two_draws = final_q(elite_draws=2)
    assert lucky not in {e.design_id for e in two_draws.q}
    assert two_draws.evaluated[lucky] == 0.0 and two_draws.draws[lucky] == 2
    assert [e.fitness for e in two_draws.q] == [0.5, 0.5]


def test_draws_do_not_depend_on_the_order_fitnesses_arrive(grammar, pool):
    def run(order):
        evolution = Evolution(config(population=6, generations=4, elite_draws=3), grammar)
        generator, evaluate = PoolGenerator(healthy(pool, 6)), NoisyEvaluator()
        state = evolution.init()
        while not state.done:
            state, requests = evolution.ask(state)
            proposals = propose(generator, requests, seed=0)
            state, candidates = evolution.tell_proposals(state, proposals)
            todo = [c for c in candidates if c.evaluate]
            values = dict(zip((c.slot for c in todo), evaluate(todo), strict=True))
            for c in order(todo):
                state = evolution.tell_fitness(state, {c.slot: values[c.slot]})
        return state

    forwards, backwards = run(lambda todo: todo), run(lambda todo: list(reversed(todo)))
    assert forwards.q == backwards.q and forwards.evaluated == backwards.evaluated
    assert forwards.history == backwards.history


def test_a_state_stored_before_draws_were_counted_reads_as_one_draw_each(grammar, pool, evaluator):
    evolution = Evolution(config(population=6, generations=3, elite_draws=2), grammar)
    generator = PoolGenerator(healthy(pool, 6))
    first = next(drive(evolution, generator, evaluator))
    old = first.model_dump(mode="json")
    del old["draws"]
    for elite in old["q"]:
        del elite["draws"]
    restored = EvolutionState.model_validate(old)
    assert restored.draws == {} and restored.q == first.q  # Q's members: one draw each
    assert evolution.remeasure_plan(restored) == evolution.remeasure_plan(first)
    ends = [
        list(drive(evolution, PoolGenerator(healthy(pool, 6)), CountingEvaluator(), state))[-1]
        for state in (first, restored)
    ]
    assert ends[0].q == ends[1].q and ends[0].evaluated == ends[1].evaluated
    assert ends[0].history == ends[1].history
