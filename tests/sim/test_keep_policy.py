"""`SimConfig.keep_policy`: the fitness scores the policy of the best training-curve
point ("best") or the one training ends with ("last"): the curve recorder's rule on its
own. Through the real brax SAC on the CPU: test_controllers.py, whose SAC evaluation is
the "best" training (one training fewer than a file of its own)."""

from __future__ import annotations

import time

from robomorph.shared.sim import compat, preset
from robomorph.shared.sim.controllers._brax import CurveRecorder
from robomorph.shared.sim.task import Task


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
