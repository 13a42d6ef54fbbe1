"""Metrics: plan distance, diversity, generation stats, t intervals across seeds."""

from __future__ import annotations

import itertools
import math

import pytest

from robomorph.shared.design import BodyPlan, Leg, LegLink, Segment
from robomorph.shared.evolution import (
    diversity,
    mean_confidence_interval,
    plan_distance,
    summarize_seeds,
    t_quantile,
)
from robomorph.shared.evolution.metrics import generation_stats
from robomorph.shared.evolution.prompts import make_prompt
from robomorph.shared.evolution.records import DesignRecord, GenerationRecord

LEG = Leg((LegLink("swing", "normal"),))
WHEELED = Leg((LegLink("swing", "normal"),), wheel=True)
WORM = BodyPlan((Segment(), Segment(), Segment()), ("roll", "roll"))
QUAD = BodyPlan((Segment(LEG), Segment(LEG)), ("fixed",))
CAR = BodyPlan((Segment(WHEELED), Segment(WHEELED)), ("fixed",))

# Student t 0.975 quantiles (standard tables)
T975 = {1: 12.7062047, 2: 4.30265273, 5: 2.57058184, 7: 2.36462425, 10: 2.22813885,
        30: 2.04227246, 100: 1.98397152}  # fmt: skip


def test_plan_distance_is_zero_for_the_same_plan_and_bounded(pool):
    plans = [d.plan for d in pool] + [WORM, QUAD, CAR]
    for a, b in itertools.product(plans, repeat=2):
        d = plan_distance(a, b)
        assert 0.0 <= d <= 1.0 and d == pytest.approx(plan_distance(b, a))
        assert (d == 0.0) == (a == b)


def test_plan_distance_orders_similar_plans_closer():
    assert plan_distance(QUAD, CAR) < plan_distance(QUAD, WORM)
    assert plan_distance(QUAD, CAR) == pytest.approx(0.5 * (1 / 2))  # legs differ by a wheel
    longer = BodyPlan(QUAD.segments + (Segment(LEG),), ("fixed", "fixed"))
    assert plan_distance(QUAD, longer) == pytest.approx(1 / 3)  # one inserted segment of three


def test_diversity_counts_the_population():
    d = diversity([QUAD, QUAD, CAR, WORM], ["q", "q", "c", "w"])
    assert d.designs == 4 and d.distinct_ids == 3
    assert d.leg_pairs == {0: 1, 2: 3} and d.segments == {2: 3, 3: 1} and d.wheels == {0: 3, 4: 1}
    assert d.body_joints == {"fixed": 3, "roll": 2}
    assert d.limb_joints == {"swing": 6, "wheel": 2}
    pairs = [(QUAD, QUAD), (QUAD, CAR), (QUAD, WORM)] * 2 + [(CAR, WORM)]
    expected = sum(plan_distance(a, b) for a, b in pairs if a is not b) / 6
    assert d.mean_pairwise_distance == pytest.approx(expected)
    assert diversity([QUAD], ["q"]).mean_pairwise_distance is None


def test_generation_stats_count_validity_failures_and_fitness():
    def rec(slot, **fields):
        return DesignRecord(generation=1, slot=slot, **fields)

    record = GenerationRecord(
        generation=1,
        prompt=make_prompt([{"role": "user", "content": "x"}]),
        records=(
            rec(0, valid=True, source="new", design_id="q", plan=QUAD, fitness=2.0, told=True,
                cost_usd=0.5, prompt_tokens=10),
            rec(1, valid=True, source="duplicate", design_id="q", plan=QUAD, fitness=2.0, told=True),
            rec(2, valid=True, source="new", design_id="w", plan=WORM, fitness=None, told=True),
            rec(3, valid=True, source="reused", design_id="c", plan=CAR, fitness=1.0, told=True,
                cost_usd=None),
            rec(4, valid=False, error_code="unknown_rule"),
            rec(5, valid=False, error_code="unknown_rule"),
        ),
    )  # fmt: skip
    s = generation_stats(record, best_fitness=3.0)
    assert (s.proposals, s.valid, s.invalid, s.evaluated, s.duplicates, s.reused, s.failed) == (
        6, 4, 2, 2, 1, 1, 1
    )  # fmt: skip
    assert s.max_fitness == 2.0 and s.mean_fitness == pytest.approx(5 / 3) and s.best_fitness == 3.0
    assert s.error_codes == {"unknown_rule": 2}
    assert s.cost_usd == 0.5 and s.unpriced_calls == 1 and s.prompt_tokens == 10
    assert s.diversity.designs == 4 and s.diversity.distinct_ids == 3


@pytest.mark.parametrize(("df", "expected"), sorted(T975.items()))
def test_t_quantile_matches_the_tables(df, expected):
    assert t_quantile(0.975, df) == pytest.approx(expected, abs=1e-6)
    assert t_quantile(0.025, df) == pytest.approx(-expected, abs=1e-6)


def test_mean_confidence_interval_uses_student_t():
    values = [1.0, 2.0, 3.0, 4.0]
    mean, low, high = mean_confidence_interval(values)
    sd = math.sqrt(sum((v - 2.5) ** 2 for v in values) / 3)
    half = 3.18244631 * sd / 2  # t(0.975, 3)
    assert mean == 2.5 and low == pytest.approx(2.5 - half) and high == pytest.approx(2.5 + half)
    assert mean_confidence_interval([7.0]) == (7.0, None, None)


def test_summarize_seeds_averages_best_curves_and_picks_the_best_seed():
    curves = [[None, 1.0, 2.0], [0.5, 1.5, 3.0], [1.0, 1.0]]
    summary = summarize_seeds(curves)
    assert summary.n == (2, 3, 2)
    assert summary.mean[0] == pytest.approx(0.75) and summary.mean[2] == pytest.approx(2.5)
    mean, low, high = mean_confidence_interval([1.0, 1.5, 1.0])
    assert (summary.ci_low[1], summary.ci_high[1]) == (pytest.approx(low), pytest.approx(high))
    assert summary.best_seed == 1 and summary.best_curve == (0.5, 1.5, 3.0)
    empty = summarize_seeds([[None], [None]])
    assert empty.mean == (None,) and empty.best_seed is None and empty.best_curve == ()
