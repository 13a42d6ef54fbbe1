"""`SimConfig.keep_policy`: the fitness scores the policy of the best training-curve
point ("best") or the one training ends with ("last"), through the real brax SAC on the
CPU, and the curve recorder's rule on its own."""

from __future__ import annotations

import time

import pytest

from shared.cli.evaluate import fitness_line
from shared.sim import compat, evaluate_xml, preset
from shared.sim.controllers._brax import CurveRecorder
from shared.sim.task import Task

CURVE = dict(num_evals=6, num_timesteps=4096)  # 5 points after the untrained one


def _recorder(keep: str) -> CurveRecorder:
    config = preset("smoke", keep_policy=keep)
    return CurveRecorder(Task(None, None, config, seed=0, started=time.monotonic()))


def _feed(recorder: CurveRecorder, points: list[tuple[int, float]]) -> None:
    """brax's order: the evaluator is handed the parameters, then progress_fn the score."""
    with recorder.recording():
        for step, reward in points:
            compat.policy_sink_current()(f"params@{step}")
            recorder(step, {"eval/episode_reward": reward})


def test_best_keeps_the_highest_point_after_the_untrained_one():
    r = _recorder("best")
    _feed(r, [(0, 50.0), (10, 3.0), (20, 9.0), (30, 9.0), (40, -1.0)])
    # step 0 (the untrained policy) never counts; a tie goes to the later point
    assert r.policy("final") == ("params@30", 30)
    assert r.curve == [(0, 50.0), (10, 3.0), (20, 9.0), (30, 9.0), (40, -1.0)]


def test_last_scores_the_final_parameters():
    r = _recorder("last")
    _feed(r, [(0, 1.0), (10, 9.0), (20, 2.0)])
    assert r.policy("final") == ("final", 20)


def test_best_without_a_trained_point_falls_back_to_the_final_parameters():
    r = _recorder("best")
    _feed(r, [(0, 1.0)])
    assert r.policy("final") == ("final", 0)


def test_the_sink_is_only_active_inside_recording():
    r = _recorder("best")
    assert compat.policy_sink_current() is None
    with r.recording():
        assert compat.policy_sink_current() is not None
    assert compat.policy_sink_current() is None


@pytest.mark.slow
def test_sac_scores_the_policy_of_the_best_curve_point(reference_xmls):
    """Two smoke trainings of one seed (bitwise equal on the CPU): "best" scores the
    policy of the highest curve point, "last" the final one, and where they are
    different points the fitness differs."""
    results = {
        keep: evaluate_xml(*reference_xmls, preset("smoke", keep_policy=keep, **CURVE), seed=1)
        for keep in ("best", "last")
    }
    best, last = results["best"], results["last"]
    assert best.ok and last.ok
    assert best.training_curve == last.training_curve
    curve = best.training_curve
    assert len(curve) == CURVE["num_evals"]
    top = max(reward for _, reward in curve[1:])
    assert best.policy_step == max(step for step, reward in curve[1:] if reward == top)
    assert last.policy_step == curve[-1][0]
    assert best.policy_step != last.policy_step  # this seed's curve peaks before its end
    assert best.fitness != last.fitness
    assert best.config["keep_policy"] == "best"
    # `robomorph evaluate` says which policy it scored
    assert f"the policy of step {best.policy_step:,}" in fitness_line(best)
