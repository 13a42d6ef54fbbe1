"""Recording proposals: a repeated design is evaluated once and shares its outcome, LLM
usage recorded concurrently is never lost, a malformed topology key is dropped."""

import pytest
from sqlalchemy import func, select

from robomorph.shared.coordination import proposals
from robomorph.shared.coordination.generation import generate_proposal, generation_request
from robomorph.shared.db.models import DesignRow, Evaluation, Run
from tests.coordination.bench import TIMERS, add_worker, config, drive, start, tx


def _propose_same_design(sessions, clock, tasks):
    """Both generate tasks of a generation propose the first one's design."""
    payload = tx(
        sessions, lambda s: proposals.generate_payload(s, tasks[0].design_row, 1, now=clock())
    )
    proposal = generate_proposal(payload)
    out = []
    for t in tasks:
        tx(sessions, lambda s, t=t: proposals.generate_payload(s, t.design_row, 1, now=clock()))
        out += tx(
            sessions,
            lambda s, t=t: proposals.record_proposal(
                s, t.design_row, 1, dict(proposal), now=clock(), timers=TIMERS
            ),
        )
    return out


def test_a_repeat_within_a_generation_is_evaluated_once(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    evals = _propose_same_design(sessions, clock, tasks)
    assert len(evals) == 1  # one evaluation for the two slots
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        assert (first.status, repeat.status, repeat.reused_from) == (
            "evaluating",
            "reused",
            first.id,
        )
        assert s.get(Run, run_id).status == "running"  # the barrier waits for the original
    drive(sessions, clock, evals)
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        assert first.fitness is not None and repeat.fitness == first.fitness
        assert (
            s.scalar(
                select(func.count()).select_from(Evaluation).where(Evaluation.run_id == run_id)
            )
            == 1
        )
        assert s.get(Run, run_id).status == "completed"


def test_a_repeat_of_a_failed_evaluation_fails_with_it(sessions, clock):
    add_worker(sessions, clock)
    cfg = config(population=2, generations=1).model_copy(
        update={"sim_overrides": {"synthetic_nan": True}}
    )
    run_id, tasks = start(sessions, clock, cfg)
    drive(sessions, clock, _propose_same_design(sessions, clock, tasks))
    with sessions() as s:
        first, repeat = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.slot)
        ).all()
        ev = s.scalars(select(Evaluation).where(Evaluation.design_row == first.id)).one()
        assert first.status == repeat.status == "failed" and repeat.error_code == ev.error_code
        assert f"row {first.id}" in repeat.error_message
        assert s.get(Run, run_id).status == "completed"


def test_concurrent_proposals_lose_no_llm_usage(sessions, clock):
    """Proposals of one run are recorded in concurrent transactions; the run's token and
    cost totals (the budget cap reads them) must count every one."""
    import threading
    import time

    run_id, tasks = start(sessions, clock, config(population=4, generations=1))
    replies = []
    for t in tasks:
        payload = tx(
            sessions, lambda s, t=t: proposals.generate_payload(s, t.design_row, 1, now=clock())
        )
        usage = {"model": "m", "prompt_tokens": 100, "completion_tokens": 10, "cost_usd": 0.01}
        replies.append((t, {**generate_proposal(payload).model_dump(), "usage": usage}))
    errors = []

    def record(t, proposal):
        try:
            with sessions() as s:
                proposals.record_proposal(s, t.design_row, 1, proposal, now=clock(), timers=TIMERS)
                time.sleep(0.2)  # hold the transaction open while the others run
                s.commit()
        except Exception as exc:  # pragma: no cover - the failure message
            errors.append(exc)

    threads = [threading.Thread(target=record, args=p) for p in replies]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert not errors
    with sessions() as s:
        run = s.get(Run, run_id)
        assert (run.prompt_tokens, run.completion_tokens) == (400, 40)
        assert abs(run.cost_usd - 0.04) < 1e-9


def test_a_malformed_topology_key_is_dropped_not_stored(sessions, clock):
    run_id, tasks = start(sessions, clock, config(population=1, generations=1))
    (task,) = tasks
    payload = tx(
        sessions,
        lambda s: proposals.generate_payload(s, task.design_row, task.attempt, now=clock()),
    )
    proposal = {**generate_proposal(payload).model_dump(), "topology": "'; DROP TABLE designs; --"}
    tx(
        sessions,
        lambda s: proposals.record_proposal(
            s, task.design_row, task.attempt, proposal, now=clock(), timers=TIMERS
        ),
    )
    with sessions() as s:
        (row,) = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        assert row.status == "evaluating" and row.topology is None


def test_concurrent_slots_never_reserve_past_the_runs_budget(sessions, clock):
    """Every slot of a generation takes its payload in its own transaction at once, each
    held open a while: the reservations granted never add up past the budget, and a
    recorded proposal's cost takes its reservation's place."""
    import threading
    import time

    from robomorph.shared.evolution.llm_generator import proposal_cost_bound

    cfg = config(generator="llm", population=12, generations=1, llm_max_tokens=100)
    run_id, tasks = start(sessions, clock, cfg)
    with sessions() as s:  # every slot of generation 1 is asked the same prompt
        payload = proposals.generate_payload(s, tasks[0].design_row, 1, now=clock())
        s.rollback()
    most = proposal_cost_bound(cfg.evolution, generation_request(cfg, payload).prompt)
    budget = 4.5 * most
    with sessions() as s:
        s.get(Run, run_id).config = cfg.model_copy(
            update={"evolution": cfg.evolution.model_copy(update={"budget_usd": budget})}
        ).model_dump(mode="json")
        s.commit()
    grants, errors = [], []

    def take(t):
        try:
            with sessions() as s:
                p = proposals.generate_payload(s, t.design_row, 1, now=clock())
                time.sleep(0.1)  # hold the transaction open while the others run
                s.commit()
                grants.append(p.llm_budget_usd)
        except Exception as exc:  # pragma: no cover - the failure message
            errors.append(exc)

    threads = [threading.Thread(target=take, args=(t,)) for t in tasks]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert not errors and len(grants) == 12
    assert sorted(grants, reverse=True)[:5] == [most] * 4 + [0.0] and sum(grants) <= budget
    # a slot that holds its most spent half of it: that half is free again, and no more
    with sessions() as s:
        holder = s.scalars(select(DesignRow.id).where(DesignRow.run_id == run_id,
                                                      DesignRow.llm_reserved_usd > 0)).first()  # fmt: skip
    usage = {"model": "gpt-4o", "prompt_tokens": 1, "completion_tokens": 1, "cost_usd": most / 2}
    failed = {"text": None, "error_code": "x", "error_message": "x", "usage": usage}
    tx(sessions, lambda s: proposals.record_proposal(s, holder, 1, failed, now=clock(), timers=TIMERS))  # fmt: skip
    with sessions() as s:
        held = s.scalars(select(DesignRow.llm_reserved_usd).where(DesignRow.run_id == run_id)).all()
        assert sum(h or 0.0 for h in held) == pytest.approx(3 * most)
        assert s.get(Run, run_id).cost_usd == pytest.approx(most / 2)


def test_a_model_without_a_price_reserves_nothing_and_its_client_says_why(
    sessions, clock, monkeypatch
):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")  # refused before anything is sent
    cfg = config(generator="llm", population=1, generations=1, llm_model="local-llama",
                 budget_usd=1.0)  # fmt: skip
    _, (task,) = start(sessions, clock, cfg)
    payload = tx(sessions, lambda s: proposals.generate_payload(s, task.design_row, 1, now=clock()))
    assert payload.llm_budget_usd is None
    proposal = generate_proposal(payload)
    assert proposal.error_code == "llm_unknown_price"
