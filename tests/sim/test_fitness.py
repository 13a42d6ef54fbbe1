"""Fitness (eq. 2) arithmetic, and its direction: a controller that walks beats doing
nothing, and a robot pushed backward scores negative. Native MuJoCo paths (no compile)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from robomorph.shared.sim import evaluate_xml, preset
from robomorph.shared.sim.fitness import summarize_rollouts
from tests.sim.designs import design_xml


def test_fitness_is_the_mean_of_per_rollout_averages():
    s = summarize_rollouts(np.array([10.0, 2.0, 0.0]), np.array([10, 1, 5]))
    assert s.averages == (1.0, 2.0, 0.0)
    assert s.fitness == pytest.approx(1.0)  # not sum(returns) / sum(lengths) = 0.75
    assert (s.min, s.max) == (0.0, 2.0)
    assert s.std == pytest.approx(np.std([1.0, 2.0, 0.0]))
    assert s.lengths == (10, 1, 5) and s.nonfinite == 0


def test_fitness_per_episode_divides_every_rollout_by_the_episode_length():
    s = summarize_rollouts(np.array([10.0, 2.0, 0.0]), np.array([10, 1, 5]), per_steps=10)
    assert s.averages == (1.0, 0.2, 0.0)  # the one-step rollout no longer scores 2.0
    assert s.fitness == pytest.approx(0.4) and s.lengths == (10, 1, 5)


def test_fitness_per_survival_also_weighs_each_rollout_by_the_share_it_lasted():
    returns, lengths = np.array([10.0, 2.0, 0.0]), np.array([10, 1, 5])
    s = summarize_rollouts(returns, lengths, per_steps=10, survival=True)
    assert s.averages == pytest.approx((1.0, 0.02, 0.0))  # the one-step lunge keeps 1/10
    assert s.fitness == pytest.approx(1.02 / 3) and s.lengths == (10, 1, 5)
    with pytest.raises(ValueError, match="per_steps"):
        summarize_rollouts(returns, lengths, survival=True)


def test_diverged_rollouts_are_counted_and_left_out():
    s = summarize_rollouts(
        np.array([1.0, np.nan, 3.0]), np.array([1, 1, 1]), np.array([False, True, False])
    )
    assert s.nonfinite == 1 and s.fitness == pytest.approx(2.0)
    none = summarize_rollouts(np.array([np.nan]), np.array([3]))
    assert none.nonfinite == 1 and np.isnan(none.fitness)


@pytest.fixture(scope="module")
def walker():
    return (
        design_xml("flat", "flat", self_collisions=False),
        design_xml("flat", "flat", self_collisions=True),
    )


@pytest.mark.slow
def test_mppi_walks_forward_clearly_faster_than_zero_action(walker):
    config = dict(episode_length=150, mppi={"episodes": 2})
    mppi = evaluate_xml(*walker, preset("smoke", controller="mppi", **config), seed=1)
    zero = evaluate_xml(*walker, preset("smoke", controller="zero", **config), seed=1)
    assert mppi.ok and zero.ok
    assert mppi.fitness > 0.04  # m/s of forward head speed
    assert mppi.fitness > zero.fitness + 0.03
    assert min(mppi.rollouts.averages) > zero.rollouts.max


def _pushed(xmls: tuple[str, str], gx: float) -> tuple[str, str]:
    """The models with gravity tilted along x: a constant push, stronger than friction."""
    tilt = f'gravity="{gx:g} 0 -9.81"'

    def push(xml: str) -> str:
        if "gravity=" in xml:
            return re.sub(r'gravity="[^"]*"', tilt, xml, count=1)
        return xml.replace("<option ", f"<option {tilt} ", 1)

    pushed = (push(xmls[0]), push(xmls[1]))
    assert tilt in pushed[0] and tilt in pushed[1]
    return pushed


@pytest.mark.slow
def test_robot_pushed_backward_scores_negative():
    """A constant push toward -x (gravity tilted backward, stronger than friction), on a
    limp robot (torque motors at zero: servos would brace its legs against the push)."""
    from robomorph.shared.compiler import CompileOptions, compile_links
    from tests.sim.designs import links_for

    links = list(links_for("flat"))
    limp = [compile_links(links, "flat", CompileOptions(self_collisions=sc, actuation="torque"))
            for sc in (False, True)]  # fmt: skip
    pushed = _pushed(tuple(limp), -6)
    r = evaluate_xml(*pushed, preset("smoke", controller="zero"), seed=0)
    assert r.ok and r.fitness < -0.1
    assert max(r.rollouts.averages) < 0


@pytest.mark.slow
def test_a_fall_scores_its_speed_per_rollout_and_its_distance_per_episode(walker):
    """A robot pushed forward (gravity tilted toward +x) that counts as fallen at once
    (`min_head_height_ratio` above its head): per rollout (eq. 2, the paper) it scores the
    speed of its one step; per episode that step's distance over the whole episode; with
    survival that again times the 1/50 of the episode it lasted."""
    pushed = _pushed(walker, 6)
    config = dict(controller="zero", episode_length=50, min_head_height_ratio=10.0)
    per_rollout = evaluate_xml(*pushed, preset("smoke", **config), seed=0)
    per_episode = evaluate_xml(*pushed, preset("smoke", fitness_per="episode", **config), seed=0)
    assert per_rollout.ok and per_episode.ok
    assert set(per_rollout.rollouts.lengths) == {1} == set(per_episode.rollouts.lengths)
    assert per_rollout.fitness > 0.005  # its first step is already a forward one
    assert per_episode.fitness == pytest.approx(per_rollout.fitness / 50)
    survival = evaluate_xml(*pushed, preset("smoke", fitness_per="survival", **config), seed=0)
    assert survival.ok and survival.fitness == pytest.approx(per_rollout.fitness / 50**2)

    healthy = dict(controller="zero", episode_length=50)  # every rollout runs its 50 steps
    a = evaluate_xml(*pushed, preset("smoke", **healthy), seed=0)
    b = evaluate_xml(*pushed, preset("smoke", fitness_per="episode", **healthy), seed=0)
    c = evaluate_xml(*pushed, preset("smoke", fitness_per="survival", **healthy), seed=0)
    assert set(a.rollouts.lengths) == {50} and b.fitness == pytest.approx(a.fitness)
    assert c.fitness == pytest.approx(a.fitness)  # a whole episode keeps all of its score
    assert a.fitness > 0.05  # the push moves it forward
