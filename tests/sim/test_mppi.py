"""RoboGrammar's MPPI: the sampler, the update, and the two rollout engines agreeing."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robomorph.shared.sim.config import MPPIConfig
from robomorph.shared.sim.controllers._mppi_planner import (
    FIR,
    mppi_update,
    sample_plans,
    without_falls,
)
from robomorph.shared.sim.exact import dot3, ordered_dot
from robomorph.shared.sim.model import load_model
from robomorph.shared.sim.native import NativeEnv, NativeRollouts
from tests.sim.designs import design_xml


def test_fir_filter_is_robogrammars_low_pass():
    np.testing.assert_allclose(FIR, FIR[::-1])  # symmetric: linear phase
    assert np.sqrt((FIR**2).sum()) == pytest.approx(0.60, abs=0.01)  # white-noise gain
    assert FIR.sum() == pytest.approx(1.222, abs=1e-3)  # DC gain (not normalised)


def test_even_samples_continue_the_history_periodically():
    cfg = MPPIConfig(horizon=16, history_noise=0.0, warm_start_noise=0.0)
    rng = np.random.default_rng(0)
    history = np.linspace(-0.5, 0.5, 16)[:, None]  # one actuator
    plan = np.zeros((16, 1))
    s = sample_plans(rng, plan, history, 64, cfg)
    assert s.shape == (64, 16, 1)
    np.testing.assert_allclose(s[1::2], 0.0)  # odd: the plan itself (no noise here)
    # sample 0: period 9, blended in with weight (j+1)/H over the (zero) plan
    period = 9
    expected = ((np.arange(16) + 1) / 16) * history[16 - period + np.arange(16) % period, 0]
    np.testing.assert_allclose(s[0, :, 0], expected)
    # sample 2k has period (k mod 8) + 9
    expected14 = ((np.arange(16) + 1) / 16) * history[16 - 16 + np.arange(16) % 16, 0]
    np.testing.assert_allclose(s[14, :, 0], expected14)


def test_noise_levels_and_clipping():
    cfg = MPPIConfig()
    rng = np.random.default_rng(0)
    s = sample_plans(rng, np.zeros((16, 3)), np.zeros((16, 3)), 4096, cfg)
    assert np.abs(s).max() <= 1.0
    filtered = np.sqrt((FIR**2).sum())  # ≈ 0.60: the filter's gain on white noise
    assert s[1::2].std() == pytest.approx(cfg.warm_start_noise * filtered, rel=0.05)
    assert s[0::2].std() == pytest.approx(cfg.history_noise * filtered, rel=0.05)


def test_update_weights_by_exp_kappa_return():
    samples = np.array([[[1.0]], [[-1.0]], [[0.0]]])
    returns = np.array([1.0, 0.0, -np.inf])  # a diverged sample weighs nothing
    w = np.array([1.0, np.exp(-1.0)])
    expected = (w[0] * 1.0 - w[1] * 1.0) / w.sum()
    np.testing.assert_allclose(mppi_update(samples, returns, 1.0), [[expected]])
    np.testing.assert_allclose(
        mppi_update(samples, np.array([5.0, 0.0, 0.0]), 50.0), [[1.0]], atol=1e-12
    )


def test_the_update_is_a_fixed_order_sum_in_python_floats():
    """Bit for bit what one loop of Python floats gives, whatever numpy's kernels are:
    `math.exp`, a correctly rounded total, then the rows added one after another."""
    rng = np.random.default_rng(3)
    samples = rng.standard_normal((64, 16, 5))
    returns = rng.standard_normal(64) * 3.0
    returns[7] = -np.inf
    kappa = 1.7
    top = max(r for r in returns if math.isfinite(r))
    w = [math.exp(kappa * (r - top)) if math.isfinite(r) else 0.0 for r in returns]
    total = math.fsum(w)
    expected = [[0.0] * 5 for _ in range(16)]
    for i in range(64):
        for j in range(16):
            for k in range(5):
                expected[j][k] += (w[i] / total) * float(samples[i, j, k])
    got = mppi_update(samples, returns, kappa)
    assert got.tolist() == expected  # every bit
    assert dot3(np.array([0.1, 0.2, 0.3]), np.array([3.0, 2.0, 1.0])) == 0.1 * 3 + 0.2 * 2 + 0.3
    assert ordered_dot(np.array([0.5, 2.0]), np.array([[1.0], [3.0]])).tolist() == [6.5]


def test_an_mpc_evaluation_does_not_depend_on_the_cpus_blas_kernel(tmp_path):
    """The same MPC evaluation with OpenBLAS made to take another CPU's kernel gives the
    same fitness to every digit (with numpy's @ and tensordot in the planner it did not:
    0.0015760199150210714 against 0.001576019915016238 for this one, and so two hosts
    gave two runs; docs/results.md, "Reproducing an MPC run")."""
    root = Path(__file__).resolve().parents[2]
    design = tmp_path / "d.design"
    panel = json.loads((root / "benchmarks/panel.json").read_text())["designs"]
    design.write_text(next(d["text"] for d in panel if d["name"] == "robogrammar-frozen"))
    fitness = []
    for kernel in ("", "Prescott"):
        env = {**os.environ, "PYTHONPATH": str(root)}
        env.pop("OPENBLAS_CORETYPE", None)
        if kernel:
            env["OPENBLAS_CORETYPE"] = kernel  # numpy's OpenBLAS picks kernels at start-up
        out = tmp_path / f"{kernel or 'default'}.json"
        cmd = [sys.executable, "-m", "robomorph.shared.cli", "evaluate", str(design), "--terrain", "frozen",
               "--controller", "mppi", "--preset", "smoke", "--sim", "mppi.threads=1",
               "--sim", "episode_length=200", "--json", str(out)]  # fmt: skip
        subprocess.run(cmd, env=env, cwd=root, check=True, capture_output=True, timeout=300)
        fitness.append(json.loads(out.read_text())["fitness"])
    assert fitness[0] == fitness[1] and math.isfinite(fitness[0])


@pytest.mark.slow
def test_native_and_mjx_rollouts_agree_over_a_short_horizon():
    from robomorph.shared.sim.controllers._mppi_mjx import MjxRollouts

    model = load_model(design_xml("flat", "flat", self_collisions=False))
    cfg = MPPIConfig(horizon=4, hold_steps=2)
    env = NativeEnv(model)
    rng = np.random.default_rng(0)
    env.reset(rng)
    for _ in range(10):  # settle onto the ground: contacts exist
        env.step(np.zeros(model.nu))
    plans = sample_plans(rng, np.zeros((4, model.nu)), np.zeros((4, model.nu)), 16, cfg)
    # a health threshold inside the returns' range of head heights, so both answers occur
    health = (float(env.head()[2]) - 0.005, model.up_local)
    kw = dict(n_frames=4, hold=cfg.hold_steps, discount=cfg.discount, health=health)
    native = NativeRollouts(model, threads=2, **kw)
    r_native = native.returns(env.m, env.d, plans)
    native.close()
    mjx_engine = MjxRollouts(model, **kw)
    r_mjx = mjx_engine.returns(env.d, plans)
    # the two engines see the same falls (mppi.avoid_falls), in all but a borderline one
    assert 0 < native.falls.sum() < len(plans)
    assert (native.falls != mjx_engine.falls).sum() <= 1
    assert np.isfinite(r_native).all() and np.isfinite(r_mjx).all()
    # MuJoCo C (float64) and MJX (float32, its own colliders) are different simulators:
    # most rollouts agree to a small share of the returns' spread, a few that make or
    # break a contact differ more. (Servos, the default, pull harder than torque motors:
    # returns spread 1.3 against 0.44, median difference 3.6e-3 against 7e-6; the share
    # was 0.3 % against 0.002 %.)
    diff = np.abs(r_native - r_mjx)
    assert np.median(diff) < 5e-3 * np.std(r_native)
    assert np.corrcoef(r_native, r_mjx)[0, 1] > 0.95
    plan_native = mppi_update(plans, r_native, cfg.kappa)
    plan_mjx = mppi_update(plans, r_mjx, cfg.kappa)
    assert np.abs(plan_native - plan_mjx).max() < 0.25 * np.abs(plan_native).max() + 1e-3


def test_plans_that_fall_get_no_weight_unless_all_do():
    r = np.array([3.0, 1.0, 2.0])
    kept = without_falls(r, np.array([True, False, False]))
    assert kept[0] == -np.inf and list(kept[1:]) == [1.0, 2.0]
    assert list(without_falls(r, np.array([True, True, True]))) == [3.0, 1.0, 2.0]
    samples = np.arange(3.0)[:, None, None] * np.ones((3, 2, 1))
    assert mppi_update(samples, kept, 1.0)[0, 0] == pytest.approx(
        mppi_update(samples[1:], r[1:], 1.0)[0, 0]
    )  # the fallen sample is out of the average


def test_native_engine_sees_every_plan_of_an_upside_down_robot_fall():
    model = load_model(design_xml("flat", "flat", self_collisions=False))
    env = NativeEnv(model)
    import mujoco

    qpos = model.mj_model.qpos0.copy()
    turn = np.array([0.0, 1.0, 0.0, 0.0])  # half a turn about world x: upside down
    mujoco.mju_mulQuat(qpos[3:7], turn, model.mj_model.qpos0[3:7].copy())
    qpos[2] = 0.6
    env.set_state(qpos, np.zeros(model.mj_model.nv))
    cfg = MPPIConfig(horizon=4, hold_steps=2)
    plans = sample_plans(np.random.default_rng(0), np.zeros((4, model.nu)),
                         np.zeros((4, model.nu)), 8, cfg)  # fmt: skip
    engine = NativeRollouts(model, n_frames=4, hold=2, discount=0.99, threads=1,
                            health=(0.0, model.up_local))  # fmt: skip
    engine.returns(env.m, env.d, plans)
    engine.close()
    assert engine.falls.all()


@pytest.mark.slow
def test_mjx_backend_runs_a_closed_loop_episode(reference_xmls):
    """The accelerator path (planning and execution on MJX), tiny on a CPU."""
    from robomorph.shared.sim import evaluate_xml, preset

    mppi = dict(backend="mjx", horizon=4, hold_steps=2, first_samples=8, samples=8)
    config = preset("smoke", controller="mppi", episode_length=12, mppi=mppi)
    r = evaluate_xml(*reference_xmls, config, seed=0)
    assert r.ok, r.failure
    assert r.rollouts.lengths == (12,) and np.isfinite(r.fitness)
    assert r.device == "cpu"  # JAX's device, not the native thread pool
