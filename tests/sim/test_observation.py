"""The learners' observation extras (`LocomotionEnv`'s `terrain_scan`, `clock_hz`;
`SimConfig.terrain_scan`, `SimConfig.clock_hz`): what the scan reads over gaps, ridges and
a plane, checked against the terrain's own geoms, the clock's phase, the sizes, and the
settings' path from a `SimConfig` to both envs a learner builds.

The scan is read at reset, with the robot's rest pose moved along x (`reset_with` takes
the design as an argument: the program `model_in_state` compiles), one jitted reset per
terrain.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from robomorph.shared.errors import RoboMorphError
from robomorph.shared.sim.config import checked_preset
from robomorph.shared.sim.env import (
    SCAN_DEPTH,
    SCAN_TOP,
    LocomotionEnv,
    observation_size_for,
    quat_to_mat,
)
from tests.sim.designs import design_xml

SCAN = tuple(round(0.05 * i, 2) for i in range(-10, 13))  # 0.5 m behind to 0.6 m ahead
ROOT_X = (0.0, 0.4, 0.9, 1.45, 2.2, 3.1)  # where the rest pose is moved along the path


@functools.cache
def scanning(terrain: str):
    """(env, jitted reset at root x) for the ridged design on `terrain`, the scan on."""
    xml = design_xml("ridged", terrain, self_collisions=True)
    env = LocomotionEnv(xml, terrain_scan=SCAN, reset_noise_scale=0.0, model_in_state=True)

    @jax.jit
    def reset_at(x):
        p = env.params._replace(qpos0=env.params.qpos0.at[0].add(x))
        return env.reset_with(p, jax.random.PRNGKey(0)).obs

    return env, reset_at


def terrain_top(m: mujoco.MjModel, x: float) -> float | None:
    """The highest terrain surface under (x, 0) from the world body's geoms themselves:
    box tops, the upper half of capsules along y, planes; None over nothing."""
    tops = []
    for g in np.flatnonzero(m.geom_bodyid == 0):
        (px, _, pz), size = m.geom_pos[g], m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            tops.append(pz)
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and abs(x - px) <= size[0]:
            tops.append(pz + size[2])
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and abs(x - px) < size[0]:
            tops.append(pz + np.sqrt(size[0] ** 2 - (x - px) ** 2))
    return max(tops) if tops else None


def expected_scan(env: LocomotionEnv, x: float) -> np.ndarray:
    qpos = np.asarray(env.params.qpos0).copy()
    qpos[0] += x
    rot = np.asarray(quat_to_mat(jnp.asarray(qpos[3:7])))
    head = qpos[0:3] + rot @ np.asarray(env.params.head_offset)
    out = []
    for dx in SCAN:
        top = terrain_top(env.model.mj_model, head[0] + dx)
        rel = -SCAN_DEPTH if top is None else top - qpos[2]
        out.append(-SCAN_DEPTH if rel < -SCAN_DEPTH else min(rel, SCAN_TOP))
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("terrain", ["gap", "ridged", "flat"])
def test_the_scan_reads_the_terrains_height_under_each_point(terrain):
    env, reset_at = scanning(terrain)
    base = 10 + 2 * env.model.n_hinges
    readings = []
    for x in ROOT_X:
        obs = np.asarray(reset_at(x))
        assert obs.shape == (env.observation_size,) == (base + len(SCAN),)
        got = obs[base:]
        np.testing.assert_allclose(got, expected_scan(env, x), atol=1e-4, err_msg=f"x {x}")
        readings.append(got)
    readings = np.concatenate(readings)
    root_z = float(env.params.qpos0[2])
    if terrain == "gap":  # over a gap the ray finds only the catch plane, 1 m down
        assert (readings == -SCAN_DEPTH).sum() >= 5
    elif terrain == "ridged":  # a ridge reads higher than the floor beside it
        assert readings.max() > -root_z + 0.01 and readings.min() == pytest.approx(-root_z)
    else:
        np.testing.assert_allclose(readings, -root_z, atol=1e-5)


@pytest.mark.slow
def test_the_clock_is_the_phase_of_the_time_since_reset():
    env = LocomotionEnv(design_xml("ridged", "flat", self_collisions=True), clock_hz=(1.0, 2.5))
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    np.testing.assert_allclose(state.obs[-4:], [0.0, 0.0, 1.0, 1.0], atol=1e-6)
    step = jax.jit(env.step)
    for _ in range(3):
        state = step(state, jnp.zeros(env.action_size))
    t = 3 * env.dt
    phase = 2 * np.pi * np.array([1.0, 2.5]) * t
    np.testing.assert_allclose(state.obs[-4:], np.r_[np.sin(phase), np.cos(phase)], atol=1e-4)
    assert env.observation_size == observation_size_for(env.model, clock_hz=(1.0, 2.5))


def test_the_extras_change_the_program_and_reach_both_learner_envs():
    from robomorph.shared.sim.controllers._brax import make_envs
    from robomorph.shared.sim.model import load_model
    from robomorph.shared.sim.task import Task

    model = load_model(design_xml("ridged", "flat", self_collisions=False))
    plain, scanned = LocomotionEnv(model), LocomotionEnv(model, terrain_scan=(0.0, 0.1))
    assert plain.program_signature() != scanned.program_signature()
    config = checked_preset("smoke", terrain_scan=[0.0, 0.1], clock_hz=[2.0])
    task = Task(model, model, config=config, seed=0, started=0.0)
    for env in make_envs(task):
        assert (env.terrain_scan, env.clock_hz) == ((0.0, 0.1), (2.0,))


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        (dict(terrain_scan=[0.1, 7.0]), "terrain_scan: offsets must lie within"),
        (dict(terrain_scan=[0.0] * 65), "terrain_scan: at most 64 points"),
        (dict(clock_hz=[0.0]), "clock_hz: frequencies must lie in (0, 12.5] Hz"),
        (dict(clock_hz=[float("nan")]), "clock_hz: frequencies must lie in"),
        (dict(clock_hz="fast"), "clock_hz: Input should be a valid tuple"),
    ],
)
def test_bad_extras_are_refused_by_name(setting, message):
    with pytest.raises(RoboMorphError, match="not valid simulation settings") as e:
        checked_preset("paper", **setting)
    assert e.value.code == "bad_sim_settings" and message in e.value.message
