"""The warm evaluator: a spawned process that answers evaluations one after another,
forwards progress, and starts again after it is cancelled or dies."""

import numpy as np
import pytest

from robomorph.shared.coordination.evaluation import evaluate_payload
from robomorph.shared.coordination.evaluator_process import EvaluatorProcess
from tests.coordination.bench import config, evaluation_payload


@pytest.fixture
def evaluator():
    proc = EvaluatorProcess()
    yield proc
    proc.close()


def _same(a, b):
    drop = {"timings"}
    return a.model_dump(exclude=drop) == b.model_dump(exclude=drop)


def test_it_answers_as_the_in_process_evaluator_does_and_stays_warm(evaluator):
    seen = []
    first = evaluator.run(evaluation_payload(), on_progress=seen.append)
    assert _same(first, evaluate_payload(evaluation_payload())) and len(seen) == 10
    pid = evaluator._proc.pid
    assert _same(
        evaluator.run(evaluation_payload(seed=12)),
        evaluate_payload(evaluation_payload(seed=12)),
    )
    assert evaluator._proc.pid == pid  # the same process: JAX stays initialised there


def test_after_a_cancel_the_next_evaluation_starts_a_new_process(evaluator):
    evaluator.run(evaluation_payload())
    old = evaluator._proc
    evaluator.cancel()
    assert old.poll() is not None
    assert evaluator.run(evaluation_payload()).status == "ok" and evaluator._proc is not old


def test_an_evaluator_that_dies_mid_evaluation_is_a_failed_result(evaluator):
    slow = config().model_copy(update={"sim_overrides": {"synthetic_seconds": 5.0}})

    def kill(_progress):
        evaluator._proc.kill()

    result = evaluator.run(evaluation_payload(slow), on_progress=kill)
    assert result.status == "failed" and result.failure.code == "evaluator_died"
    assert evaluator.run(evaluation_payload()).status == "ok"  # a fresh process for the next one


def test_a_batch_answers_each_design_and_a_process_death_splits_it_down_to_the_killer(
    evaluator,
):
    """A design that kills its process (as a crashing one would) takes a batch down;
    the halves are tried again in fresh processes until it is alone, and it alone fails.
    Synthetic designs: the stand-in evaluates a batch one design after another."""
    slow = config().model_copy(update={"sim_overrides": {"synthetic_seconds": 0.2}})
    payloads = [evaluation_payload(slow, seed=s) for s in (1, 2, 3, 4)]
    tried: list[int] = []  # the designs each process ran, in order

    def progress(i, _event):
        if not tried or tried[-1] != i:
            tried.append(i)
        if i == 1:
            evaluator._proc.kill()  # design 1 kills whatever process runs it

    results = evaluator.run_batch(payloads, on_progress=progress)
    assert [r.status for r in results] == ["ok", "failed", "ok", "ok"]
    assert results[1].failure.code == "evaluator_died"
    for i in (0, 2, 3):
        assert _same(results[i], evaluate_payload(payloads[i]))
    # [0 1 2 3] dies at 1; [0 1] dies at 1; [0] ok; [1] dies alone; [2 3] ok
    assert tried == [0, 1, 0, 1, 0, 1, 2, 3]


def test_a_launch_that_fails_as_a_whole_is_split_in_halves(evaluator, monkeypatch):
    """Out of memory at B designs is no design's failure: halves are tried, and only a
    design that cannot train even alone fails (with the launch's code)."""
    asked: list[list[int]] = []

    def ask(request, on_progress):
        seeds = [p["seed"] for p in request["payloads"]]
        asked.append(seeds)
        if len(seeds) > 2 or 9 in seeds:  # 3+ designs do not fit; seed 9 never does
            return {"launch_failed": {"code": "out_of_memory", "message": "RESOURCE_EXHAUSTED"}}
        return {"results": [evaluate_payload(evaluation_payload(seed=s)).model_dump(mode="json")
                            for s in seeds]}  # fmt: skip

    monkeypatch.setattr(evaluator, "_ask", ask)
    results = evaluator.run_batch([evaluation_payload(seed=s) for s in (1, 2, 9, 4, 5)])
    assert asked == [[1, 2, 9, 4, 5], [1, 2], [9, 4, 5], [9], [4, 5]]
    assert [r.status for r in results] == ["ok", "ok", "failed", "ok", "ok"]
    assert results[2].failure.code == "out_of_memory" and results[2].failure.phase == "train"
    assert results[3].seeds == evaluate_payload(evaluation_payload(seed=4)).seeds


@pytest.fixture(scope="module")
def sac_payloads():
    """Payloads of two designs of one topology (the second's leg link shorter) and a
    corrupted one (a step names a part that is not there), of a SAC run at a budget
    below `smoke`'s."""
    from robomorph.shared.runconfig import RunConfig
    from tests.sim.designs import ONE_LEG_PAIR

    run = RunConfig(controller="sac", preset="smoke", pictures=False, sim_overrides={
        "num_timesteps": 1024, "episode_length": 50, "eval_rollouts": 4,
    }).model_dump(mode="json")  # fmt: skip
    texts = [ONE_LEG_PAIR, ONE_LEG_PAIR.replace("make_long_limb_link", "make_normal_limb_link"),
             ONE_LEG_PAIR.replace("make_long_limb_link link1", "make_long_limb_link link9")]  # fmt: skip
    return [{"design_text": t, "config": run, "seed": seed} for seed, t in enumerate(texts)]


@pytest.mark.slow
def test_a_batch_of_one_topology_trains_together_and_a_bad_design_fails_alone(
    sac_payloads, monkeypatch
):
    """Through the warm process and MJX (CPU): the corrupted design fails alone; the two
    others train in one batch, each with its own result, the same as they get in a batch
    without it; the process keeps their programs, so that batch compiles nothing."""
    monkeypatch.setenv("ROBOMORPH_JAX_CACHE", "off")  # cold: what is kept is in memory
    evaluator = EvaluatorProcess()
    try:
        seen: set[int] = set()
        results = evaluator.run_batch(sac_payloads, on_progress=lambda i, _e: seen.add(i))
        again = evaluator.run_batch(sac_payloads[:2])
    finally:
        evaluator.close()
    assert [r.status for r in results] == ["ok", "ok", "failed"]
    assert results[2].failure.code == "unknown_target"  # its row's text is no valid design
    assert seen == {0, 1}  # each design's own progress (the corrupted one never trained)
    assert results[0].fitness != results[1].fitness  # its own model, its own seed
    assert [r.seeds["train"] for r in results[:2]] == [0, 1]
    assert [r.batch_size for r in results] == [2, 2, None]  # the corrupted one never trained
    for with_bad, without in zip(results[:2], again, strict=True):
        assert with_bad.policy_step == without.policy_step
        assert with_bad.rollouts.lengths == without.rollouts.lengths
        np.testing.assert_allclose(with_bad.rollouts.averages, without.rollouts.averages,
                                   rtol=1e-2)  # fmt: skip
        assert with_bad.fitness == pytest.approx(without.fitness, rel=1e-2, abs=1e-4)
    assert results[0].timings.xla_compile_s > 1.0
    assert again[0].timings.xla_compile_s < 0.1 * results[0].timings.xla_compile_s


def test_a_compile_ahead_that_fails_leaves_the_evaluations_as_they_were(evaluator):
    """The ahead thread fails (its groups do not read; its memory share is no number):
    the batch and the next evaluation answer as without it, from the same process."""
    payloads = [evaluation_payload(seed=s) for s in (1, 2)]
    garbage = [[{"nonsense": 1}, {"design_text": "(", "config": {}, "seed": 0}]]
    results = evaluator.run_batch(payloads, ahead=garbage, fit_share="not a number")
    assert [_same(r, evaluate_payload(p)) for r, p in zip(results, payloads, strict=True)] == [
        True,
        True,
    ]
    pid = evaluator._proc.pid
    again = evaluator.run(evaluation_payload(seed=3), ahead=garbage)
    assert _same(again, evaluate_payload(evaluation_payload(seed=3)))
    assert evaluator._proc.pid == pid


def test_the_ahead_thread_logs_a_failed_group_and_goes_on_to_the_next(monkeypatch, caplog):
    from robomorph.shared.coordination import evaluation, evaluator_child

    compiled = []

    def compile_ahead(group, *, programs, free_bytes):
        if group == ["bad"]:
            raise RuntimeError("XLA: the compile failed")
        compiled.append(group)
        return 2

    monkeypatch.setattr(evaluation, "compile_payloads_ahead", compile_ahead)
    evaluator_child._compile_ahead([["bad"], ["good", "good"]], None, lambda: None)
    assert compiled == [["good", "good"]]
    assert (
        "compile ahead of 1 design(s) failed: RuntimeError: XLA: the compile failed" in caplog.text
    )


@pytest.mark.slow
def test_a_batch_compiled_ahead_compiles_nothing_when_it_comes_and_sizes_by_memory(
    sac_payloads, monkeypatch
):
    """Through the warm process and MJX (CPU): while a batch of two trains, the process
    compiles a batch of three of the topology (other designs, other seeds) ahead; that
    batch then trains with no compile of its own, as it trains without the ahead one,
    and the memory its programs measured sizes batches without a compile."""
    monkeypatch.setenv("ROBOMORPH_JAX_CACHE", "off")  # cold: what is kept is in memory
    three = [{**sac_payloads[i % 2], "seed": 10 + i} for i in range(3)]
    evaluator = EvaluatorProcess()
    try:
        first = evaluator.run_batch(sac_payloads[:2], ahead=[three])
        later = evaluator.run_batch(three)
        roomy = evaluator.fit_batch(three[0], most=5)
        crowded = evaluator.fit_batch(three[0], most=5, share=10**12)  # no room: alone
    finally:
        evaluator.close()
    cold = EvaluatorProcess()
    try:
        alone = cold.run_batch(three)
    finally:
        cold.close()
    assert [r.status for r in first + later] == ["ok"] * 5
    assert [r.batch_size for r in later] == [3, 3, 3]
    assert alone[0].timings.xla_compile_s > 1.0  # the batch of three compiled cold ...
    assert later[0].timings.xla_compile_s < 0.1 * alone[0].timings.xla_compile_s  # ... not here
    for a, b in zip(later, alone, strict=True):
        assert a.fitness == b.fitness and a.training_curve == b.training_curve
    assert (roomy, crowded) == (5, 1)


def test_the_compile_ahead_thread_and_a_request_asking_first_at_once_share_one_program_cache(
    monkeypatch,
):
    """The child's program cache is made once however many threads ask first at once (a
    second one would compile ahead into programs no training reads): each cache here
    takes 0.2 s to make, so the threads overlap."""
    import threading
    import time

    from robomorph.shared.coordination.evaluator_child import _one_program_cache
    from robomorph.shared.sim.controllers import _batched_sac

    made = _batched_sac.ProgramCache.__init__

    def slowly(self, *args, **kwargs):
        time.sleep(0.2)
        made(self, *args, **kwargs)

    monkeypatch.setattr(_batched_sac.ProgramCache, "__init__", slowly)
    programs, seen, start = _one_program_cache(), [], threading.Barrier(8)

    def ask():
        start.wait()
        seen.append(programs())

    threads = [threading.Thread(target=ask) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(seen) == 8 and len({id(p) for p in seen}) == 1
