"""The warm evaluator: a spawned process that answers evaluations one after another,
forwards progress, and starts again after it is cancelled or dies."""

import pytest

from shared.coordination.evaluation import evaluate_payload
from shared.coordination.evaluator_process import EvaluatorProcess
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
