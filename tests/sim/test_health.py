"""The health rule that ends a rollout (`robomorph.shared.sim.model.min_head_height`, the flip rule),
on native MuJoCo and on MJX, for a robot that has really flipped or collapsed.

The collapsed robot is RoboGrammar's ridged design after 3 s of zero torque (its legs
fold and its body lies on the floor, head at 0.045 m); the flipped one is the same
design turned upside down, held clear of the floor.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from robomorph.shared.compiler import CompileOptions, compile_links
from robomorph.shared.sim.env import LocomotionEnv
from robomorph.shared.sim.model import CONTACT_ALLOWANCE, load_model, min_head_height
from robomorph.shared.sim.native import NativeEnv, NativeRollouts
from tests.sim.designs import links_for

RULES = {"lift": dict(health_rule="lift", min_head_height_ratio=0.1),
         "height": dict(health_rule="height", min_head_height_ratio=0.25)}  # fmt: skip


@functools.cache
def model(actuation: str = "torque"):
    opts = CompileOptions(self_collisions=True, actuation=actuation)
    return load_model(compile_links(list(links_for("ridged")), "flat", opts))


@functools.cache
def collapsed() -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of the ridged design lying on its belly: 150 steps of zero torque."""
    env = NativeEnv(model(), min_head_height_ratio=0.0)
    env.reset(np.random.default_rng(0))
    for _ in range(150):
        assert not env.step(np.zeros(env.m.nu)).done
    return env.d.qpos.copy(), env.d.qvel.copy()


def flipped() -> tuple[np.ndarray, np.ndarray]:
    """The rest pose turned 180 degrees about the forward axis, 0.5 m up, at rest."""
    m = model().mj_model
    qpos = m.qpos0.copy()
    turn = np.array([0.0, 1.0, 0.0, 0.0])  # (w, x, y, z): half a turn about world x
    mujoco.mju_mulQuat(qpos[3:7], turn, m.qpos0[3:7].copy())
    qpos[2] = 0.5
    return qpos, np.zeros(m.nv)


def test_thresholds_against_the_body_radius():
    m = model()
    assert m.body_radius == pytest.approx(0.045)
    lift = min_head_height(m, 0.1, "lift")
    assert lift == pytest.approx(0.045 - CONTACT_ALLOWANCE + 0.1 * (m.head_z0 - 0.045))
    # the old rule sits under the radius: lying on the floor never reaches it
    height = min_head_height(m, 0.25, "height")
    assert height == pytest.approx(0.25 * m.head_z0) and height < 0.045 - 0.01
    head_z = collapsed_head_z()
    assert head_z == pytest.approx(0.045, abs=0.002) and head_z < lift


def collapsed_head_z() -> float:
    env = NativeEnv(model())
    qpos, qvel = collapsed()
    env.set_state(qpos, qvel)
    return float(env.head()[2])


@pytest.mark.parametrize("rule", sorted(RULES))
def test_native_env_ends_a_flipped_and_a_collapsed_robot(rule):
    env = NativeEnv(model(), **RULES[rule])
    zero = np.zeros(env.m.nu)
    env.set_state(*flipped())
    assert env.step(zero).done  # either rule: upside down
    env.set_state(*collapsed())
    # the collapse ends a rollout under "lift"; the old "height" rule does not see it
    assert env.step(zero).done is (rule == "lift")
    env.reset(np.random.default_rng(1))  # standing at rest: healthy under both
    assert not env.step(zero).done


def _with_pose(state, qpos, qvel):
    data = state.pipeline_state.replace(qpos=jnp.asarray(qpos), qvel=jnp.asarray(qvel))
    return state.replace(pipeline_state=data)


def test_mjx_env_agrees_with_the_native_env():
    """One jitted step from each pose under each rule, with servos (the default): the
    design (and its threshold) is an argument of the program, so it compiles once."""
    env = LocomotionEnv(model("position"), model_in_state=True, **RULES["lift"])
    state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    zero = jnp.zeros(env.action_size)
    for rule, kwargs in sorted(RULES.items()):
        threshold = min_head_height(env.model, kwargs["min_head_height_ratio"], rule)
        params = env.params._replace(min_head_z=jnp.float32(threshold))
        start = state.replace(info={**state.info, "env": params})
        done = {name: float(step(_with_pose(start, *pose), zero).done)
                for name, pose in {"flipped": flipped(), "collapsed": collapsed()}.items()}  # fmt: skip
        done["rest"] = float(step(start, zero).done)
        assert done == {"flipped": 1.0, "collapsed": float(rule == "lift"), "rest": 0.0}, rule


def test_alive_bonus_is_paid_while_healthy_and_never_reaches_the_fitness_metric():
    bonus = 0.25
    env = LocomotionEnv(model(), alive_bonus=bonus, **RULES["lift"])
    state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    zero = jnp.zeros(env.action_size)
    up = step(state, zero)
    assert float(up.done) == 0.0
    assert float(up.reward) == pytest.approx(float(up.metrics["head_vx"]) + bonus, abs=1e-6)
    down = step(_with_pose(state, *collapsed()), zero)
    assert float(down.done) == 1.0
    assert float(down.reward) == pytest.approx(float(down.metrics["head_vx"]), abs=1e-6)


def test_training_without_termination_and_with_a_fall_penalty():
    """`train_termination="none"`: a flipped robot's step does not end the rollout;
    `fall_penalty`: taken off every unhealthy step's reward, not off a healthy one's."""
    penalty = 2.0
    env = LocomotionEnv(model(), terminate=False, fall_penalty=penalty, **RULES["height"])
    state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    zero = jnp.zeros(env.action_size)
    down = step(_with_pose(state, *flipped()), zero)
    assert float(down.done) == 0.0
    assert float(down.reward) == pytest.approx(float(down.metrics["head_vx"]) - penalty, abs=1e-6)
    up = step(state, zero)
    assert float(up.done) == 0.0
    assert float(up.reward) == pytest.approx(float(up.metrics["head_vx"]), abs=1e-6)
    # the default ends the flipped rollout and pays eq. 1's reward alone
    plain = LocomotionEnv(model(), **RULES["height"])
    flip = jax.jit(plain.step)(_with_pose(plain.reset(jax.random.PRNGKey(0)), *flipped()), zero)
    assert float(flip.done) == 1.0
    assert float(flip.reward) == pytest.approx(float(flip.metrics["head_vx"]), abs=1e-6)


def test_training_termination_settings_reach_the_training_env_only():
    import time

    from robomorph.shared.sim import preset
    from robomorph.shared.sim.controllers._brax import make_envs
    from robomorph.shared.sim.task import Task

    config = preset("smoke", train_termination="none", fall_penalty=0.5, alive_bonus=0.1)
    train, evaluate = make_envs(Task(model(), model(), config, 0, time.monotonic()))
    assert (train.terminate, train.fall_penalty, train.alive_bonus) == (False, 0.5, 0.1)
    assert (evaluate.terminate, evaluate.fall_penalty, evaluate.alive_bonus) == (True, 0.0, 0.0)
    default, _ = make_envs(Task(model(), model(), preset("smoke"), 0, time.monotonic()))
    assert (default.terminate, default.fall_penalty) == (True, 0.0)


@functools.cache
def on_gap():
    opts = CompileOptions(self_collisions=True, actuation="position")
    return load_model(compile_links(list(links_for("ridged")), "gap", opts))


def test_the_height_rule_is_measured_from_the_ground_under_the_head():
    """Gap's platforms lie above and below the start (its last, from x = 9.8 m, 0.085 m
    under it): standing there under its servos the robot stays healthy (measured from
    z = 0 its head was under the line); a head sunk into a gap is a fall, measured from
    the lower of the two platforms beside it; on a plane nothing moves (ground 0)."""
    m = on_gap()
    ground = m.ground
    assert ground.constant is None and model().ground.constant == 0.0
    assert float(ground.at(11.0)) == pytest.approx(-0.0854, abs=1e-3)  # the last platform
    assert float(ground.at(6.6)) == pytest.approx(0.020, abs=2e-3)  # gap 6.41-6.78
    assert float(ground.at(0.68)) == 0.0  # gap 0.63-0.73, between tops 0 and 0.001
    assert float(ground.at(9.5)) == float(ground.at(11.0))  # the lower side of gap 9
    assert min_head_height(m, 0.25) == pytest.approx(0.25 * m.head_z0)  # above the ground
    env = NativeEnv(m, **RULES["height"])
    rest = m.mj_model.qpos0.copy()
    zero = np.zeros(env.m.nu)
    env.set_state(rest, np.zeros(env.m.nv))
    head_dx = float(env.head()[0]) - rest[0]

    def placed(head_x: float, dz: float) -> np.ndarray:
        qpos = rest.copy()
        qpos[0] += head_x - (rest[0] + head_dx)
        qpos[2] += dz
        return qpos

    env.set_state(placed(11.0, float(ground.at(11.0))), np.zeros(env.m.nv))
    assert not any(env.step(zero).done for _ in range(100))  # 2 s holding the rest pose
    assert float(env.head()[2]) < 0.25 * m.head_z0  # under the line from z = 0, yet standing
    # the whole robot (0.3 m behind its head) over the 0.46 m gap at 8.26-8.72 (tops
    # -0.016 and 0.028), its head 5 mm above the lower: fallen here, though 0.07 m above
    # the lowest platform
    low = float(ground.at(8.5))
    assert low == pytest.approx(-0.016, abs=2e-3)
    env.set_state(placed(8.65, low + 0.005 - m.head_z0), np.zeros(env.m.nv))
    assert env.step(zero).done
    poses = {"standing": placed(11.0, float(ground.at(11.0))),
             "sunk": placed(8.65, low + 0.005 - m.head_z0)}  # fmt: skip

    # the planner's rollouts (MPPI on a CPU) and the MJX env draw the same line
    rollouts = NativeRollouts(m, n_frames=4, hold=1, discount=1.0, threads=1,
                              health=(min_head_height(m, 0.25), m.up_local))  # fmt: skip
    try:
        for name, qpos in poses.items():
            env.set_state(qpos, np.zeros(env.m.nv))
            rollouts.returns(env.m, env.d, np.zeros((1, 2, env.m.nu)))
            assert bool(rollouts.falls[0]) is (name == "sunk"), name
    finally:
        rollouts.close()
    mjx_env = LocomotionEnv(m, model_in_state=True, **RULES["height"])
    state = mjx_env.reset(jax.random.PRNGKey(0))
    step = jax.jit(mjx_env.step)
    done = {name: float(step(_with_pose(state, qpos, np.zeros(env.m.nv)),
                             jnp.zeros(mjx_env.action_size)).done)
            for name, qpos in poses.items()}  # fmt: skip
    assert done == {"standing": 0.0, "sunk": 1.0}
