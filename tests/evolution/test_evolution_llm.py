"""The LLM generator against a real HTTP server on loopback speaking the OpenAI API."""

from __future__ import annotations

import pytest

from robomorph.shared.evolution import Evolution, EvolutionConfig, LLMGenerator, run_evolution
from robomorph.shared.llm import EndpointNotAllowed, LLMEndpoint
from tests.evolution.support import CountingEvaluator
from tests.llm.fake_openai import FakeOpenAI, Reply, Status, use_fake_key

DESIGN = """title: Two-segment walker
reason: One leg pair in front pushes, a roll joint lets the back follow.
1. make_robot robot => head, body1, tail
2. append_body tail => body2
3. end_head head
4. end_tail tail
5. make_body_with_legs body1 => mount1, link1, limb1
6. end_limb limb1
7. make_long_limb_link link1
8. make_swing_limb_joint mount1->link1
9. make_body_without_legs body2
10. make_roll_body_joint body1->body2
"""

GOOD = f"Reasoning: a leg pair in front gives thrust.\n\n```design\n{DESIGN}```\n"
# Step 6 names a rule that does not exist: parses, fails the checker.
BROKEN = GOOD.replace("6. end_limb limb1", "6. finish_limb limb1")
GARBAGE = "As an AI I find robots fascinating, but here is a poem instead."

# gpt-4o at $2.50 / $10 per million tokens, 100 prompt and 50 completion tokens a call
COST = (100 * 2.50 + 50 * 10.0) / 1e6


@pytest.fixture
def server(monkeypatch):
    use_fake_key(monkeypatch)
    with FakeOpenAI() as fake:
        # the generator's default allowed endpoint, as for a user who points it there
        monkeypatch.setenv("OPENAI_BASE_URL", fake.base_url)
        yield fake


def one_generation(grammar, server, **overrides):
    cfg = EvolutionConfig(
        **{"k": 2, "population": 3, "seed": 1, "llm_base_url": server.base_url, **overrides}
    )
    evolution = Evolution(cfg, grammar)
    state, requests = evolution.ask(evolution.init())
    with LLMGenerator(cfg, grammar) as generator:
        proposals = generator.generate(requests, seed=0)
        spent = generator.spent_usd
    state, candidates = evolution.tell_proposals(state, proposals)
    return requests, proposals, state, candidates, spent


def test_a_good_reply_becomes_a_valid_design_with_its_reasoning(grammar, server):
    server.default = Reply(GOOD)
    requests, proposals, state, candidates, spent = one_generation(grammar, server)
    assert len(candidates) == 3 and all(c.evaluate or c.source == "duplicate" for c in candidates)
    assert proposals[0].reasoning == "a leg pair in front gives thrust."
    assert proposals[0].raw == GOOD and proposals[0].prompt == requests[0].prompt
    assert (proposals[0].prompt_tokens, proposals[0].completion_tokens) == (100, 50)
    assert proposals[0].cost_usd == pytest.approx(COST) and spent == pytest.approx(3 * COST)
    assert state.cost_usd == pytest.approx(3 * COST) and state.prompt_tokens == 300
    sent = server.requests[0].body
    assert sent["model"] == "gpt-4o" and sent["temperature"] == 1.0 and sent["max_tokens"] == 4096
    assert sent["messages"] == requests[0].prompt.as_messages()
    assert {r.body["seed"] for r in server.requests} == {r.seed % 2**31 for r in requests}
    record = state.current.records[0]
    assert record.valid and record.prompt_hash == requests[0].prompt.hash


def test_an_unreadable_reply_is_an_invalid_proposal_carrying_the_raw_reply(grammar, server):
    server.default = Reply(GARBAGE)
    _, proposals, state, candidates, _ = one_generation(grammar, server)
    assert candidates == []
    assert all(p.error_code == "unreadable_reply" and p.raw == GARBAGE for p in proposals)
    records = state.last.records  # nothing to evaluate: the generation is over
    assert all(not r.valid and r.raw == GARBAGE for r in records)
    assert state.history[-1].error_codes == {"unreadable_reply": 3}


def test_a_design_that_breaks_a_rule_is_recorded_with_the_checkers_error(grammar, server):
    server.default = Reply(BROKEN)
    _, _, state, candidates, _ = one_generation(grammar, server)
    assert candidates == []
    record = state.last.records[0]
    assert record.error_code == "unknown_rule" and "finish_limb" in record.error_message
    assert len(server.requests) == 3  # no repair round unless configured


def test_the_repair_round_sends_the_error_back_and_uses_the_corrected_design(grammar, server):
    server.script(Reply(BROKEN))
    server.default = Reply(GOOD)
    _, proposals, state, candidates, spent = one_generation(
        grammar, server, population=1, repair_round=True
    )
    assert len(candidates) == 1 and proposals[0].repaired
    assert "unknown_rule" in proposals[0].first_error
    assert (proposals[0].prompt_tokens, proposals[0].completion_tokens) == (200, 100)
    assert spent == pytest.approx(2 * COST)
    repair = server.requests[1].body["messages"]
    assert [m["role"] for m in repair] == ["system", "user", "assistant", "user"]
    assert repair[2]["content"] == BROKEN and "finish_limb" in repair[3]["content"]
    assert proposals[0].prompt.as_messages() == repair
    record = state.current.records[0]
    assert record.repaired and record.repair_prompt == proposals[0].prompt
    assert record.prompt_hash == proposals[0].prompt.hash


def test_the_repair_round_also_repairs_an_unreadable_reply(grammar, server):
    server.script(Reply(GARBAGE), Reply(GOOD))
    _, proposals, _, candidates, _ = one_generation(
        grammar, server, population=1, repair_round=True
    )
    assert len(candidates) == 1 and proposals[0].repaired
    assert "no design found" in server.requests[1].body["messages"][-1]["content"]


def test_a_provider_error_is_an_invalid_proposal_and_is_not_repaired(grammar, server):
    server.default = Status(401, "bad key")
    _, proposals, state, candidates, _ = one_generation(grammar, server, repair_round=True)
    assert candidates == [] and all(p.error_code == "llm_auth" for p in proposals)
    assert len(server.requests) == 3
    assert state.history[-1].error_codes == {"llm_auth": 3}


def test_the_budget_stops_the_run_cleanly(grammar, server):
    from robomorph.shared.evolution.llm_generator import proposal_cost_bound
    from robomorph.shared.llm.config import prompt_token_bound

    cfg = EvolutionConfig(
        k=2, population=1, generations=5, seed=1, llm_base_url=server.base_url, llm_max_tokens=100
    )
    evolution = Evolution(cfg, grammar)
    _, (first,) = evolution.ask(evolution.init())
    most = proposal_cost_bound(cfg, first.prompt)
    # a reply that costs the most its request could: room for one and a half of them
    server.default = Reply(GOOD, prompt_tokens=prompt_token_bound(first.prompt.as_messages()),
                           completion_tokens=100)  # fmt: skip
    cfg = cfg.model_copy(update={"budget_usd": 1.5 * most})
    with LLMGenerator(cfg, grammar) as generator:
        result = run_evolution(cfg, generator, CountingEvaluator(), grammar=grammar)
    assert result.state.stop_reason == "budget_exceeded" and result.state.done
    assert len(server.requests) == 1  # generation 1's call; the next one's most did not fit
    assert len(result.generations) == 2 and result.generations[0].records[0].valid
    assert result.generations[1].records[0].error_code == "llm_budget_exceeded"
    assert result.state.cost_usd == pytest.approx(most) and result.state.cost_usd <= 1.5 * most


def test_a_full_run_with_the_llm_generator(grammar, server):
    server.default = Reply(GOOD)
    cfg = EvolutionConfig(k=2, population=2, generations=2, seed=1, llm_base_url=server.base_url)
    evaluator = CountingEvaluator()
    result = run_evolution(cfg, None, evaluator, grammar=grammar)
    assert len(server.requests) == 4 and len(evaluator.calls) == 1  # one robot, reused after
    assert result.best is not None and result.best.reasoning == "a leg pair in front gives thrust."
    prompt = server.requests[-1].body["messages"][-1]["content"]
    assert "a leg pair in front gives thrust." in prompt and "Fitness" not in prompt


def test_an_endpoint_that_is_not_allowed_is_refused_before_anything_is_sent(grammar, server):
    cfg = EvolutionConfig(k=2, population=2, seed=1, llm_base_url="http://127.0.0.2:9/v1")
    evolution = Evolution(cfg, grammar)
    _, requests = evolution.ask(evolution.init())
    with LLMGenerator(cfg, grammar) as generator, pytest.raises(EndpointNotAllowed) as info:
        generator.generate(requests, seed=0)
    assert info.value.field == "llm_base_url" and "allowed endpoints: openai" in info.value.message
    named = EvolutionConfig(k=2, population=2, seed=1, llm_endpoint="mine")
    endpoints = {"mine": LLMEndpoint(base_url=server.base_url)}
    with LLMGenerator(named, grammar, endpoints=endpoints) as generator:
        assert generator.generate(requests, seed=0)[0].raw is not None  # sent to "mine"
    assert len(server.requests) == 2
