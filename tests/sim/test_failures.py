"""Every failure comes back as a typed failed result; nothing escapes `evaluate_xml`."""

from __future__ import annotations

import numpy as np
import pytest

from robomorph.shared.sim import evaluate as evaluate_module
from robomorph.shared.sim import evaluate_xml, preset
from robomorph.shared.sim.controllers import _brax
from robomorph.shared.sim.task import ControllerRun
from tests.sim.test_model import minimal


def failed(result, code: str, phase: str | None = None):
    assert result.status == "failed" and result.fitness is None
    assert result.failure.code == code, result.failure
    if phase is not None:
        assert result.failure.phase == phase
    assert result.config and result.versions.mujoco  # provenance even when failed
    return result.failure


def test_simulation_forced_to_nan_fails_with_the_reason():
    exploding = minimal(gear="1e9").replace('timestep="0.005"', 'timestep="0.05"')
    f = failed(
        evaluate_xml(exploding, exploding, preset("smoke"), seed=0), "nan_state", "preflight"
    )
    assert "diverged" in f.message


def test_model_mujoco_rejects_fails():
    f = failed(
        evaluate_xml("<mujoco><bad", "<mujoco><bad", preset("smoke"), seed=0),
        "model_rejected",
        "load",
    )
    assert "MuJoCo" in f.message


def mjx_rejected() -> str:
    """A model MJX-JAX cannot collide: a cylinder on a box (MJX_BRAX.md §2.1)."""
    return (
        minimal()
        .replace(
            '<geom name="terrain_floor" type="plane" size="0 0 .1" contype="0" conaffinity="1"/>',
            '<geom name="terrain_floor" type="box" size="5 5 .1" pos="0 0 -.1" contype="0" conaffinity="1"/>',
        )
        .replace(
            'type="capsule" fromto="0 0 0 0.15 0 0" size="0.045"',
            'type="cylinder" fromto="0 0 0 0.15 0 0" size="0.045"',
            1,
        )
    )


def test_model_mjx_rejects_fails():
    xml = mjx_rejected()
    f = failed(evaluate_xml(xml, xml, preset("smoke", controller="sac"), seed=0), "mjx_unsupported")
    assert "MJX" in f.message


def test_mismatched_train_and_eval_models_fail():
    other = minimal().replace(
        "</body>\n  </body>",
        '<body name="link2" pos="0.15 0 0"><joint name="joint2" type="hinge" axis="0 1 0"/><geom type="sphere" size="0.02"/></body></body>\n  </body>',
    )
    other = other.replace(
        "</actuator>", '<motor name="act2" joint="joint2" ctrlrange="-1 1"/></actuator>'
    )
    failed(evaluate_xml(minimal(), other, preset("smoke"), seed=0), "contract_violation")


def test_time_limit_fails_with_timeout(reference_xmls):
    config = preset("smoke", controller="mppi", time_limit_s=0.01)
    f = failed(evaluate_xml(*reference_xmls, config, seed=0), "timeout", "evaluate")
    assert "time limit" in f.message


def test_device_out_of_memory_is_typed(reference_xmls, monkeypatch):
    def oom(task):
        raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 80.00GiB")

    monkeypatch.setattr(evaluate_module, "get_controller", lambda name: oom)
    failed(evaluate_xml(*reference_xmls, preset("smoke"), seed=0), "out_of_memory")


def test_unexpected_errors_do_not_escape(reference_xmls, monkeypatch):
    def bug(task):
        raise KeyError("oops")

    monkeypatch.setattr(evaluate_module, "get_controller", lambda name: bug)
    f = failed(evaluate_xml(*reference_xmls, preset("smoke"), seed=0), "internal_error")
    assert "KeyError" in f.message


def test_diverged_evaluation_rollouts_fail_the_design(reference_xmls, monkeypatch):
    def diverging(task):
        return ControllerRun(
            returns=np.array([1.0, 0.0]),
            lengths=np.array([10, 3]),
            nonfinite=np.array([False, True]),
        )

    monkeypatch.setattr(evaluate_module, "get_controller", lambda name: diverging)
    r = evaluate_xml(*reference_xmls, preset("smoke"), seed=0)
    f = failed(r, "nan_state", "evaluate")
    assert "1 of 2" in f.message and r.rollouts.nonfinite == 1


def test_non_finite_training_reward_stops_training():
    from robomorph.shared.errors import SimulationError

    class FakeTask:
        config = preset("smoke")

        def report(self, *a, **k):
            pass

        def check_deadline(self, phase):
            pass

    recorder = _brax.CurveRecorder(FakeTask())
    recorder(100, {"eval/episode_reward": 1.5})
    with pytest.raises(SimulationError) as e:
        recorder(200, {"eval/episode_reward": float("nan")})
    assert e.value.code == "nan_reward" and len(recorder.curve) == 2


def test_results_stored_before_the_host_and_extra_versions_still_load():
    """Results in a database from before `host`, flax, optax and xla_flags were recorded."""
    from robomorph.shared.sim.result import EvaluationResult

    r = evaluate_xml("<mujoco><bad", "<mujoco><bad", preset("smoke"), seed=0)
    old = r.model_dump(mode="json")
    old.pop("host")
    for key in ("flax", "optax", "xla_flags"):
        old["versions"].pop(key)
    back = EvaluationResult.model_validate(old)
    assert back.host is None and back.versions.flax is None and back.versions.mujoco


def _trained_alone(tasks, *, programs=None):
    """`train_batch` without training: a `ControllerRun` per design whose envs build (a
    design MJX rejects gets its error, as the real one returns it)."""
    from robomorph.shared.errors import SimulationError

    out = []
    for task in tasks:
        try:
            _brax.make_envs(task)
        except SimulationError as e:
            out.append(e)
            continue
        rewards = np.array([1.0, 2.0]) * (1 + task.seed)  # each its own numbers
        out.append(ControllerRun(returns=rewards, lengths=np.array([10, 10]),
                                 nonfinite=np.array([False, False])))  # fmt: skip
    return out


def test_in_a_batch_a_design_that_fails_fails_alone(reference_xmls, monkeypatch):
    """A design that diverges at rest or that MJX rejects fails with its own code; the
    others of the batch train together (one call) and keep their own results."""
    from robomorph.shared.sim.controllers import _batched_sac
    from robomorph.shared.sim.evaluate import BatchJob, evaluate_xml_batch

    exploding = minimal(gear="1e9").replace('timestep="0.005"', 'timestep="0.05"')
    rejected = mjx_rejected()
    batches: list[int] = []

    def train_batch(tasks, *, programs=None):
        batches.append(len(tasks))
        return _trained_alone(tasks)

    monkeypatch.setattr(_batched_sac, "train_batch", train_batch)
    jobs = [BatchJob(*reference_xmls, seed=0), BatchJob(exploding, exploding, seed=1),
            BatchJob(*reference_xmls, seed=2), BatchJob(rejected, rejected, seed=3)]  # fmt: skip
    results = evaluate_xml_batch(jobs, preset("smoke", controller="sac"))
    assert [r.status for r in results] == ["ok", "failed", "ok", "failed"]
    failed(results[1], "nan_state", "preflight")
    failed(results[3], "mjx_unsupported")
    assert results[0].fitness == pytest.approx(0.15) and results[2].fitness == pytest.approx(0.45)
    assert [r.seeds["train"] for r in results] == [0, 1, 2, 3]
    assert batches == [2, 1]  # the two that train in one batch; the rejected one alone


def test_a_batch_launch_that_fails_as_a_whole_raises_for_the_caller_to_split(
    reference_xmls, monkeypatch
):
    from robomorph.shared.sim.controllers import _batched_sac
    from robomorph.shared.sim.evaluate import BatchJob, BatchLaunchError, evaluate_xml_batch

    def oom(tasks, *, programs=None):
        raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 80.00GiB")

    monkeypatch.setattr(_batched_sac, "train_batch", oom)
    with pytest.raises(BatchLaunchError) as e:
        evaluate_xml_batch([BatchJob(*reference_xmls, seed=s) for s in (0, 1)], preset("smoke"))
    assert e.value.code == "out_of_memory" and "RESOURCE_EXHAUSTED" in e.value.message
