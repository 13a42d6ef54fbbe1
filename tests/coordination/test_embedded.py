"""The embedded runner: a whole run in one process on a SQLite file, which it holds
against a second runner while it lives."""

import pytest

from robomorph.shared.coordination.embedded import EmbeddedRunner
from robomorph.shared.coordination.runs import StateError, get_run
from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.errors import RoboMorphError
from tests.coordination.bench import config


@pytest.fixture
def db_url(tmp_path):
    return f"sqlite:///{tmp_path / 'run.db'}"


def test_a_run_goes_to_the_end_and_says_so_as_it_goes(db_url):
    events = []
    runner = EmbeddedRunner(db_url, on_event=events.append, worker_name="here")
    try:
        (run_id,) = runner.create([config(generations=2, population=2)])
        runner.run([run_id])
    finally:
        runner.close()
    kinds = [e.kind for e in events]
    assert kinds.count("proposal") == 4 and kinds.count("generation") == 2
    assert {e.run_id for e in events} == {run_id}
    assert events[-1].kind == "generation" and events[-1].data["status"] == "completed"
    engine = make_engine(db_url)
    with make_session_factory(engine)() as s:
        run = get_run(s, run_id)
        assert run.status == "completed" and run.best_fitness is not None
    engine.dispose()


def test_a_second_runner_on_the_same_file_is_refused_until_the_first_closes(db_url):
    first = EmbeddedRunner(db_url)
    with pytest.raises(RoboMorphError) as refused:
        EmbeddedRunner(db_url)
    assert refused.value.code == "database_in_use"
    first.close()
    EmbeddedRunner(db_url).close()


def test_a_completed_run_cannot_be_resumed(db_url):
    runner = EmbeddedRunner(db_url)
    try:
        (run_id,) = runner.create([config(generations=1, population=1)])
        runner.run([run_id])
        with pytest.raises(StateError, match="completed"):
            runner.resume([run_id])
    finally:
        runner.close()


def test_slots_must_be_at_least_one(db_url):
    with pytest.raises(ValueError, match="at least 1"):
        EmbeddedRunner(db_url, slots=0)


def _llm_run(db_url, server, *, population, in_flight, cap=64, **evolution):
    """One generation of `population` LLM proposals against `server`; the run's id."""
    from robomorph.shared.llm.endpoints import LLMEndpoint

    endpoints = {"loopback": LLMEndpoint(base_url=server.base_url, key_env=None)}
    runner = EmbeddedRunner(db_url, endpoints=endpoints, proposals_in_flight_max=cap)
    try:
        cfg = config(generator="llm", generations=1, population=population,
                     proposals_in_flight=in_flight, llm_base_url=server.base_url, **evolution)  # fmt: skip
        (run_id,) = runner.create([cfg])
        runner.run([run_id])
    finally:
        runner.close()
    return run_id


@pytest.mark.parametrize("in_flight,cap,expected", [(8, 64, 8), (8, 3, 3), (2, 64, 2)])
def test_a_generations_llm_calls_are_in_flight_as_the_run_and_operator_allow(
    db_url, in_flight, cap, expected
):
    from tests.llm.fake_openai import FakeOpenAI, Reply

    with FakeOpenAI(default=Reply(delay_s=0.5)) as server:
        _llm_run(db_url, server, population=8, in_flight=in_flight, cap=cap)
    assert len(server.requests) == 8
    assert server.max_in_flight == expected


def test_a_runs_budget_holds_with_every_proposal_in_flight(db_url):
    """16 proposals asked at once against a budget with room for 5.5 at their most, each
    costing its most: 5 are sent, the others fail unsent, the run stops on its budget."""
    from robomorph.shared.evolution.llm_generator import proposal_cost_bound
    from robomorph.shared.llm.config import prompt_token_bound
    from tests.llm.fake_openai import FakeOpenAI, Reply

    probe = config(generator="llm", population=16, llm_max_tokens=100)
    prompt = _first_prompt(probe)
    budget = 5.5 * proposal_cost_bound(probe.evolution, prompt)
    costly = Reply(prompt_tokens=prompt_token_bound(prompt.as_messages()), completion_tokens=100,
                   delay_s=0.5)  # fmt: skip
    with FakeOpenAI(default=costly) as server:
        run_id = _llm_run(db_url, server, population=16, in_flight=16, budget_usd=budget,
                          llm_max_tokens=100)  # fmt: skip
    assert len(server.requests) == 5
    engine = make_engine(db_url)
    with make_session_factory(engine)() as s:
        run = get_run(s, run_id)
        assert run.cost_usd == pytest.approx(budget * 5 / 5.5) and run.cost_usd <= budget
        assert run.error and "budget" in run.error
    engine.dispose()


def _first_prompt(cfg):
    """Generation 1's prompt, as every slot of it is asked (the initial few-shots)."""
    from robomorph.shared.coordination import evolution_state
    from robomorph.shared.coordination.generation import generation_request

    fewshots = evolution_state.fewshots(evolution_state.initial_state(cfg), cfg)
    payload = {  # the ids do not reach the prompt
        "design_row": 1,
        "attempt": 1,
        "run_id": "r",
        "config": cfg.model_dump(mode="json"),
        "generation": 1,
        "slot": 0,
        "fewshots": fewshots,
    }
    return generation_request(cfg, payload).prompt
