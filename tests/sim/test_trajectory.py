"""Rollout 0 of the fitness rollouts is recorded for a video (`EvaluationResult.trajectory`):
on the evaluation model, reset pose first, at most `MAX_FRAMES` frames, finite, real-time
fps. Native paths (MPPI, zero) and MPPI's MJX episode through `evaluate_xml`; the MJX
policy-fitness program through `evaluate_policy` with a linear policy (one compile, ~20 s
on a 2-core CPU)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from robomorph.shared.sim import evaluate_xml, preset
from robomorph.shared.sim.model import load_mj_model, load_model
from robomorph.shared.sim.native import NativeEnv
from robomorph.shared.sim.result import EvaluationResult, Trajectory
from robomorph.shared.sim.trajectory import (
    DECIMALS,
    MAX_FRAMES,
    TrajectoryRecorder,
    frame_count,
    stride_for,
    trajectory_from_rows,
)

TOL = 0.6 * 10.0**-DECIMALS  # rounding to 5 decimals


# -- the recording rules, no simulation ----------------------------------------------------


@pytest.mark.parametrize("length", [1, 99, 100, 249, 250, 999, 1000, 5000])
def test_stride_keeps_frames_under_the_limit(length):
    s = stride_for(length)
    assert frame_count(length, s) <= MAX_FRAMES
    assert s == 1 or frame_count(length, s - 1) > MAX_FRAMES  # the smallest such stride
    assert stride_for(1000) == 5 and frame_count(1000, 5) == 201


def test_rows_are_rounded_and_cut_at_the_first_non_finite_one():
    rows = np.array([[0.123456789, -1e-9], [1.0, 2.0], [np.nan, 0.0], [3.0, 4.0]])
    t = trajectory_from_rows(rows, control_dt=0.02, stride=5)
    assert t.qpos == ((0.12346, 0.0), (1.0, 2.0)) and t.nq == 2 and t.stride == 5
    assert t.fps == pytest.approx(10.0)
    assert "-0.0" not in t.model_dump_json()
    assert trajectory_from_rows(np.full((3, 2), np.nan), control_dt=0.02, stride=1) is None


def test_recorder_subsamples_and_stops_at_a_diverged_step():
    rec = TrajectoryRecorder(control_dt=0.02, episode_length=600)  # stride 3
    assert rec.stride == 3
    rec.reset(np.zeros(2))
    for t in range(1, 11):
        rec.step(np.full(2, float(t)), ok=t != 8)
    traj = rec.trajectory()
    assert [row[0] for row in traj.qpos] == [0.0, 3.0, 6.0]  # t = 9 is after the divergence
    assert traj.fps == pytest.approx(1 / 0.06)
    rec.step(np.ones(2))
    assert not rec.recording


def test_trajectory_checks_rows_and_round_trips_through_json():
    t = Trajectory(fps=50.0, nq=2, qpos=((0.0, 1.0), (0.5, 1.5)))
    assert Trajectory.model_validate_json(t.model_dump_json()) == t
    with pytest.raises(ValueError, match="nq=3"):
        Trajectory(fps=50.0, nq=3, qpos=((0.0, 1.0),))


# -- native controllers through evaluate_xml ------------------------------------------------


def _check(r: EvaluationResult, eval_xml: str, *, episode_length: int, dt: float) -> np.ndarray:
    assert r.ok, r.failure
    traj = r.trajectory
    assert traj is not None
    q = np.asarray(traj.qpos)
    nq = load_mj_model(eval_xml).nq
    assert traj.nq == nq and q.shape[1] == nq
    stride = stride_for(episode_length)
    assert traj.stride == stride and traj.fps == pytest.approx(1.0 / (dt * stride))
    assert 2 <= len(q) <= MAX_FRAMES
    # rollout 0's frames: its reset pose and every stride-th step while it was alive
    assert len(q) == r.rollouts.lengths[0] // stride + 1
    assert np.isfinite(q).all()
    assert np.abs(q[-1] - q[0]).max() > 1e-3  # the robot moved
    # EvaluationResult carries it through JSON (the coordinator stores results as JSON)
    again = EvaluationResult.model_validate_json(r.model_dump_json())
    assert again.trajectory == traj
    return q


def _reset_pose(eval_xml: str, seed: int, episode: int = 0) -> np.ndarray:
    env = NativeEnv(load_model(eval_xml))
    env.reset(np.random.default_rng([seed, episode]))
    return env.d.qpos.copy()


def test_mppi_native_records_its_first_episode(reference_xmls):
    config = preset("smoke", controller="mppi", mppi={"backend": "native", "episodes": 2})
    r = evaluate_xml(*reference_xmls, config, seed=3)
    q = _check(r, reference_xmls[1], episode_length=config.episode_length, dt=0.02)
    np.testing.assert_allclose(q[0], _reset_pose(reference_xmls[1], 3), atol=TOL)


def test_zero_controller_records_rollout_0_subsampled(reference_xmls):
    config = preset("smoke", controller="zero", episode_length=600, eval_rollouts=2)
    r = evaluate_xml(*reference_xmls, config, seed=1)
    q = _check(r, reference_xmls[1], episode_length=600, dt=0.02)
    assert r.trajectory.stride == 3
    np.testing.assert_allclose(q[0], _reset_pose(reference_xmls[1], 1), atol=TOL)


def test_mppi_mjx_records_its_first_episode(reference_xmls, monkeypatch):
    """The MJX engine's executed episode, with a stand-in planner (every plan scores 0,
    so the plan stays at zero) to skip compiling MJX planning rollouts (~1 min here)."""
    from robomorph.shared.sim.controllers import _mppi_mjx

    class FlatPlanner:
        falls = None  # an engine's fall flags of its last returns (none checked here)

        def __init__(self, *args, **kwargs) -> None:
            pass

        def returns(self, d, plans: np.ndarray) -> np.ndarray:
            return np.zeros(len(plans))

    monkeypatch.setattr(_mppi_mjx, "MjxRollouts", FlatPlanner)
    mppi = dict(backend="mjx", horizon=4, hold_steps=2, first_samples=4, samples=4, episodes=2)
    config = preset("smoke", controller="mppi", episode_length=12, mppi=mppi)
    r = evaluate_xml(*reference_xmls, config, seed=0)
    q = _check(r, reference_xmls[1], episode_length=12, dt=0.02)
    m = load_mj_model(reference_xmls[1])
    np.testing.assert_allclose(q[0, :7], m.qpos0[:7], atol=TOL)  # MJX reset: hinge noise
    assert np.abs(q[0, 7:] - m.qpos0[7:]).max() <= config.reset_noise_scale + TOL


# -- the MJX policy-fitness program ---------------------------------------------------------


@pytest.fixture(scope="module")
def policy_fitness(reference_xmls):
    """`run(poison) -> ControllerRun` of a fixed linear policy through `evaluate_policy`
    (T = 40, N = 2): one compiled program; `poison` makes every action NaN."""
    import jax
    import jax.numpy as jnp

    from robomorph.shared.sim.controllers._brax import CurveRecorder, evaluate_policy, make_envs
    from robomorph.shared.sim.task import Task

    train_xml, eval_xml = reference_xmls
    config = preset("smoke", controller="sac", episode_length=40, eval_rollouts=2)
    task = Task(load_model(train_xml), load_model(eval_xml), config, 0, time.monotonic())
    _, eval_env = make_envs(task)
    shape = (eval_env.action_size, eval_env.observation_size)
    w = 0.5 * jax.random.normal(jax.random.PRNGKey(0), shape)

    def make_policy(params, deterministic=True):
        weights, poison = params

        def policy(obs, key):
            action = jnp.tanh(obs @ weights.T)
            return jnp.where(poison, jnp.nan, action), {}

        return policy

    def run(poison: bool):
        params = (w, jnp.asarray(poison))
        recorder = CurveRecorder(task)  # no curve: the parameters given are scored
        return evaluate_policy(task, eval_env, make_policy, params, recorder=recorder, train_s=0.0)

    return task, eval_env, run


@pytest.mark.slow
def test_policy_fitness_records_rollout_0(policy_fitness):
    task, env, run = policy_fitness
    out = run(False)
    traj = out.trajectory
    assert traj is not None
    q = np.asarray(traj.qpos)
    m = env.model.mj_model
    assert traj.nq == m.nq == load_mj_model(task.eval_model.xml).nq
    assert traj.stride == 1 and traj.fps == pytest.approx(1.0 / env.dt)
    assert len(q) == out.lengths[0] + 1 <= task.config.episode_length + 1
    assert np.isfinite(q).all()
    # reset pose: qpos0 plus uniform hinge noise of at most reset_noise_scale
    np.testing.assert_allclose(q[0, :7], m.qpos0[:7], atol=TOL)
    assert np.abs(q[0, 7:] - m.qpos0[7:]).max() <= task.config.reset_noise_scale + TOL
    assert np.abs(q[-1] - q[0]).max() > 1e-2  # the policy moved the robot


@pytest.mark.slow
def test_policy_fitness_recording_survives_a_diverged_rollout(policy_fitness):
    _, _, run = policy_fitness
    out = run(True)  # NaN actions: every rollout diverges on its first step
    assert out.nonfinite.all() and (out.lengths == 1).all()
    traj = out.trajectory
    assert traj is not None and len(traj.qpos) == 1  # the reset pose, no NaN row
    assert np.isfinite(np.asarray(traj.qpos)).all()
