"""Batched SAC (`robomorph.shared.sim.controllers._batched_sac`): B designs of one topology in one
set of programs train as each would alone, and as brax's own trainer (`sac.run`) trains
it; designs of other topologies or settings are refused; one design's failure stays its
own. On the CPU, at a tiny budget."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robomorph.shared.compiler import compile_for_evaluation
from robomorph.shared.design import parse_design
from robomorph.shared.sim.config import SimConfig, preset
from robomorph.shared.sim.controllers import _batched_sac, sac
from robomorph.shared.sim.controllers._batched_sac import BatchError, ProgramCache, train_batch
from robomorph.shared.sim.controllers._brax import CurveRecorder
from robomorph.shared.sim.env import with_hfield_bound
from robomorph.shared.sim.model import load_model
from robomorph.shared.sim.task import ControllerRun, Task
from tests.sim.designs import ONE_LEG_PAIR, design_xml

# Two designs of one topology: the second's leg link is shorter, nothing else differs.
LONG = ONE_LEG_PAIR
SHORT = LONG.replace("make_long_limb_link", "make_normal_limb_link")
# smoke, smaller: 3 curve points (the untrained policy, 2 epochs), so "best" has a choice
CONFIG = preset("smoke", num_evals=3, num_timesteps=1024, episode_length=50, eval_rollouts=4)


def _task(text: str, seed: int, config: SimConfig = CONFIG) -> Task:
    train_xml, eval_xml = compile_for_evaluation(
        parse_design(text), "flat", config.compile_options()
    )
    return Task(load_model(train_xml), load_model(eval_xml), config, seed, time.monotonic())


def _curve(run: ControllerRun) -> np.ndarray:
    return np.array([reward for _, reward in run.training_curve])


def _fitness(run: ControllerRun) -> float:
    return float(np.mean(run.returns / np.maximum(run.lengths, 1)))


def _close_runs(a: ControllerRun, b: ControllerRun, other_seed: ControllerRun) -> None:
    """One training up to float rounding, which the training's chaos grows: the same
    schedule and scored curve point, the curve and the fitness rollouts within a few
    per cent, and far closer to each other than to another seed's training."""
    steps = [s for s, _ in a.training_curve]
    assert steps == [s for s, _ in b.training_curve] == [s for s, _ in other_seed.training_curve]
    assert a.policy_step == b.policy_step
    np.testing.assert_allclose(_curve(a), _curve(b), rtol=0.05, atol=0.05)
    assert np.max(np.abs(_curve(a) - _curve(b))) < 0.1 * np.max(
        np.abs(_curve(a) - _curve(other_seed))
    )
    np.testing.assert_array_equal(a.lengths, b.lengths)
    np.testing.assert_allclose(a.returns, b.returns, rtol=1e-2)
    gap, seed_gap = abs(_fitness(a) - _fitness(b)), abs(_fitness(a) - _fitness(other_seed))
    assert gap < 0.1 * seed_gap, (gap, seed_gap)


@pytest.fixture(scope="module")
def programs() -> ProgramCache:
    """The module's compiled programs: each batch size compiles once for every test."""
    return ProgramCache()


@pytest.fixture(scope="module")
def alone(programs) -> list[ControllerRun]:
    """Each design trained alone (B = 1: one program, compiled once), and the first
    design again with another seed (the spread the comparisons are measured against)."""
    return [train_batch([_task(t, seed)], programs=programs)[0]
            for t, seed in ((LONG, 0), (SHORT, 1), (LONG, 7))]  # fmt: skip


@pytest.mark.slow
def test_a_design_trained_in_a_batch_gets_what_it_gets_alone(alone, programs):
    """Within float rounding: XLA's batched matrix products (a `vmap`ped network) sum in
    another order than one design's, so a lane's training drifts from the unmapped one
    in the last bits; the untrained policy's curve point (same keys, same initial
    parameters, no product of B) is bitwise the same."""
    batch = train_batch([_task(LONG, 0), _task(SHORT, 1)], programs=programs)
    assert all(isinstance(r, ControllerRun) for r in batch + alone)
    for in_batch, by_itself in zip(batch, alone[:2], strict=True):
        assert in_batch.training_curve[0] == by_itself.training_curve[0]
    _close_runs(batch[0], alone[0], other_seed=alone[2])
    # ... and the two designs did train differently (their own model, their own seed)
    assert batch[0].training_curve != batch[1].training_curve
    assert len(batch[0].training_curve) == CONFIG.num_evals
    assert all(math.isfinite(r) for _, r in batch[0].training_curve)


@pytest.mark.slow
def test_a_designs_seeds_train_together_as_evaluate_and_recheck_batch_them(programs):
    """`robomorph evaluate --batch` / `recheck --batch` (`evaluate_seeds`): the seeds to
    measure train `batch` at a time in one program, each seed's result what
    `evaluate_xml_batch` gives it (bitwise: a CPU training repeats), in seed order, each
    reported as it ends; a stored seed is not trained again and the rest still batch."""
    from robomorph.shared.cli.evaluate import evaluate_seeds, fitness_line
    from robomorph.shared.sim.evaluate import BatchJob, evaluate_xml_batch

    train_xml, eval_xml = compile_for_evaluation(
        parse_design(LONG), "flat", CONFIG.compile_options()
    )
    direct = evaluate_xml_batch(
        [BatchJob(train_xml, eval_xml, 0), BatchJob(train_xml, eval_xml, 1)], CONFIG,
        programs=programs,
    )  # fmt: skip
    ended: list[int] = []
    results = evaluate_seeds(
        train_xml, eval_xml, CONFIG, range(0, 2), batch=2, programs=programs,
        on_result=lambda seed, _: ended.append(seed),
    )  # fmt: skip
    assert ended == [0, 1]
    assert [r.status for r in results] == ["ok", "ok"]
    assert [r.batch_size for r in results] == [2, 2]
    assert [r.fitness for r in results] == [r.fitness for r in direct]
    assert results[0].fitness != results[1].fitness  # two seeds, two trainings
    again = evaluate_seeds(
        train_xml, eval_xml, CONFIG, range(0, 3), batch=2, programs=programs,
        known={0: results[0]},
    )  # fmt: skip
    assert again[0] is results[0]  # stored: not trained again
    assert again[1].fitness == results[1].fitness and again[1].batch_size == 2
    assert fitness_line(again[1]).endswith("(the times of its batch of 2)")


@pytest.mark.slow
def test_one_design_trains_as_brax_sac_trains_it(alone):
    """`sac.run` (brax's own `sac.train`, pmapped) against `train_batch` at B = 1, one
    seed: the same keys and algorithm give bitwise the same trained policy, seen through
    the fitness rollouts it scores (same program, bitwise the same returns). Only the
    training curve differs in float rounding: brax's evaluator runs on a one-device
    mesh, which XLA compiles to other rounding (~4e-7 at the untrained policy's point,
    grown by the rollouts' chaos later)."""
    ours, brax = alone[0], sac.run(_task(LONG, 0))
    assert ours.policy_step == brax.policy_step
    np.testing.assert_array_equal(ours.returns, brax.returns)
    np.testing.assert_array_equal(ours.lengths, brax.lengths)
    assert ours.trajectory == brax.trajectory
    np.testing.assert_allclose(_curve(ours)[0], _curve(brax)[0], rtol=1e-5)
    _close_runs(ours, brax, other_seed=alone[2])


def test_designs_of_other_topologies_do_not_batch():
    other = (
        design_xml("flat", "flat", self_collisions=False),
        design_xml("flat", "flat", self_collisions=True),
    )
    foreign = Task(load_model(other[0]), load_model(other[1]), CONFIG, 0, time.monotonic())
    with pytest.raises(BatchError) as e:
        train_batch([_task(LONG, 0), foreign])
    assert e.value.code == "topology_mismatch" and "task 1" in e.value.message
    # ... and `program_groups` sorts such a mix into batches that do
    assert _batched_sac.program_groups([_task(LONG, 0), foreign, _task(SHORT, 1)]) == [[0, 2], [1]]


def test_tasks_of_other_settings_do_not_batch():
    other = CONFIG.model_copy(update={"learning_rate": 1e-3})
    with pytest.raises(BatchError) as e:
        train_batch([_task(LONG, 0), _task(SHORT, 1, other)])
    assert e.value.code == "settings_mismatch" and "learning_rate" in e.value.message
    with pytest.raises(BatchError) as e:
        train_batch([])
    assert e.value.code == "empty_batch"
    baked = CONFIG.model_copy(update={"model_in_state": False})
    with pytest.raises(BatchError) as e:
        train_batch([_task(LONG, 0, baked)])
    assert e.value.code == "not_batchable"


def test_a_non_finite_curve_point_fails_its_design_alone():
    tasks = [_task(LONG, 0), _task(SHORT, 1)]
    recorders = [CurveRecorder(t) for t in tasks]
    failed: dict = {}
    params = {"w": jnp.array([[1.0], [2.0]])}
    _batched_sac.record_point(recorders, failed, 0, np.array([[1.0, 2.0], [3.0, 4.0]]), params)
    _batched_sac.record_point(recorders, failed, 10, np.array([[np.nan, 1.0], [5.0, 6.0]]), params)
    _batched_sac.record_point(recorders, failed, 20, np.array([[1.0, 1.0], [7.0, 8.0]]), params)
    assert set(failed) == {0} and failed[0].code == "nan_reward"
    assert recorders[1].curve == [(0, 3.5), (10, 5.5), (20, 7.5)]
    assert len(recorders[0].curve) == 2  # nothing recorded after its failure
    best, step = recorders[1].policy("final")
    assert step == 20 and float(best["w"][0]) == 2.0  # lane 1's parameters


@pytest.mark.slow
def test_nan_parameters_in_one_design_leave_the_others_bitwise_alone(programs):
    """Through the real programs: one epoch from the same start, once with design 0's
    policy parameters NaN; design 1 ends bitwise where it ends without that."""
    tasks = [_task(LONG, 0), _task(SHORT, 1)]
    envs = [_batched_sac.make_envs(t) for t in tasks]
    p = programs.get(*envs[0], CONFIG)
    designs = _batched_sac.stack(with_hfield_bound([e.params for e, _ in envs]))
    keys = jnp.stack([jax.random.PRNGKey(t.seed) for t in tasks])

    def one_epoch(poison: bool):
        state, env_state, buffer, prefill_keys, local_keys, _ = p.init(designs, keys)
        state, env_state, buffer = p.prefill(state, env_state, buffer, prefill_keys)
        if poison:
            nan_lane0 = jax.tree.map(lambda x: x.at[0].set(jnp.nan), state.policy_params)
            state = state.replace(policy_params=nan_lane0)
        state, *_ = p.epoch(state, env_state, buffer, local_keys)
        return jax.device_get(state)

    clean, poisoned = one_epoch(False), one_epoch(True)
    lane1 = [jax.tree.leaves(_batched_sac.lane(s, 1)) for s in (clean, poisoned)]
    for a, b in zip(*lane1, strict=True):
        np.testing.assert_array_equal(a, b)
    lane0 = jax.tree.leaves(_batched_sac.lane(poisoned.q_params, 0))
    assert any(np.isnan(leaf).any() for leaf in lane0)  # the poison did spread in its lane


def test_the_cache_keeps_the_last_program_sets_and_a_dropped_one_leaves_no_executables(
    monkeypatch,
):
    """Least recently used first; dropping one clears JAX's in-memory executables (its
    own caches would keep the dropped set's); a kept set is not built again."""
    built, released = [], []
    monkeypatch.setattr(_batched_sac, "BatchedSAC", lambda env, *_: built.append(env) or object())
    monkeypatch.setattr(_batched_sac.runtime, "release_programs", lambda: released.append(built[:]))

    class Env:  # what the cache reads of an env: its program signature
        def __init__(self, signature: str) -> None:
            self.signature = signature

        def program_signature(self) -> str:
            return self.signature

    a, b, c = Env("a"), Env("b"), Env("c")
    cache = ProgramCache(capacity=2)
    first = cache.get(a, a, CONFIG)
    assert cache.get(a, a, CONFIG) is first
    cache.get(b, b, CONFIG)
    cache.get(a, a, CONFIG)  # a used last: b goes first
    cache.get(c, c, CONFIG)
    assert [(e, e, CONFIG) in cache for e in (a, b, c)] == [True, False, True]
    assert built == [a, b, c] and released == [[a, b]]  # cleared before c was built
    assert (a, a, CONFIG.model_copy(update={"learning_rate": 1e-3})) not in cache
