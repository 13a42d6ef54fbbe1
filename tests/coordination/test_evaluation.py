"""The evaluate task's body: a payload to an EvaluationResult, never an exception; the synthetic
evaluator stands in for physics, deterministically."""

from robomorph.shared.coordination.evaluation import evaluate_payload, render_design_video
from tests.coordination.bench import config, evaluation_payload


def test_the_synthetic_evaluator_is_a_function_of_the_design_and_seed():
    first = evaluate_payload(evaluation_payload())
    assert first.status == "ok" and first.evaluator == "synthetic"
    assert evaluate_payload(evaluation_payload()).fitness == first.fitness
    assert evaluate_payload(evaluation_payload(seed=12)).fitness != first.fitness


def test_progress_is_reported_while_it_trains():
    seen = []
    evaluate_payload(evaluation_payload(), progress_fn=seen.append)
    assert len(seen) == 10 and seen[-1]["env_steps"] == seen[-1]["total_env_steps"]


def test_a_malformed_payload_is_a_failed_evaluation():
    result = evaluate_payload({"design_text": "x"})
    assert result.status == "failed" and result.failure.code == "bad_payload"


def test_a_design_that_does_not_parse_fails_with_its_code():
    result = evaluate_payload(dict(evaluation_payload(), design_text="not a design"))
    assert result.status == "failed" and result.fitness is None
    assert result.failure.code != "bad_payload" and result.failure.message


def test_a_synthetic_nan_is_a_nonfinite_failure():
    cfg = config().model_copy(update={"sim_overrides": {"synthetic_nan": True}})
    result = evaluate_payload(evaluation_payload(cfg))
    assert result.status == "failed" and result.failure.code == "nonfinite"


def test_a_video_that_cannot_be_made_is_an_error_not_an_exception():
    out = render_design_video(dict(evaluation_payload(), trajectory={"qpos": [], "fps": 30}))
    assert set(out) == {"video_b64", "format"} or "error" in out
    assert "error" in render_design_video({"config": {}})
