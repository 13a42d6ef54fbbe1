"""Contract test of `LocomotionEnv` over designs × terrains (mujoco_playground style):
jitted reset and step, observation/action sizes, no NaN over a short episode.

One jitted program per (design, terrain): reset, an optional push of the root's forward
velocity, then a `scan` of steps under random actions. The same compiled program also
checks the reward's sign (pushed backward) and NaN handling (a NaN push), so each model
is compiled exactly once (~7 s on a 2-core CPU).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robomorph.shared.compiler import terrain_names
from robomorph.shared.sim.env import LocomotionEnv
from tests.sim.designs import design_xml

STEPS = 20
# Every terrain with the reference walker; the other designs on flat ground, and the
# wheeled one (velocity servos, sphere wheels) also among ridges.
PAIRS = [("flat", t) for t in terrain_names()] + [
    ("frozen", "flat"),
    ("ridged", "flat"),
    ("wheels", "flat"),
    ("wheels", "ridged"),
]


@functools.cache
def compiled(design: str, terrain: str):
    env = LocomotionEnv(design_xml(design, terrain, self_collisions=True))

    @jax.jit
    def episode(key, push):
        k_reset, k_act = jax.random.split(key)
        state = env.reset(k_reset)
        data = state.pipeline_state
        state = state.replace(pipeline_state=data.replace(qvel=data.qvel.at[0].add(push)))
        actions = jax.random.uniform(k_act, (STEPS, env.action_size), minval=-1, maxval=1)

        def step(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.reward, s.done, s.metrics["nonfinite"])

        return jax.lax.scan(step, state, actions)[1]

    return env, episode


@pytest.mark.slow
@pytest.mark.parametrize(("design", "terrain"), PAIRS)
def test_reset_and_step_are_jittable_and_finite(design, terrain):
    env, episode = compiled(design, terrain)
    m = env.model
    assert env.action_size == m.mj_model.nu == m.n_hinges
    assert env.observation_size == 10 + 2 * m.n_hinges
    shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    assert shapes.obs.shape == (env.observation_size,)

    obs, reward, done, nonfinite = jax.device_get(episode(jax.random.PRNGKey(0), 0.0))
    assert obs.shape == (STEPS, env.observation_size)
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert set(np.unique(done)) <= {0.0, 1.0}
    assert not nonfinite.any()
    assert np.abs(reward).max() < 20.0  # m/s: a sane head velocity


@pytest.mark.slow
def test_pushed_backward_gives_negative_reward():
    _, episode = compiled("flat", "flat")
    _, reward, _, _ = jax.device_get(episode(jax.random.PRNGKey(0), -1.0))
    assert reward[:5].mean() < -0.3  # the head moves toward -x


@pytest.mark.slow
def test_nan_state_ends_the_episode_with_finite_outputs():
    _, episode = compiled("flat", "flat")
    obs, reward, done, nonfinite = jax.device_get(episode(jax.random.PRNGKey(0), jnp.nan))
    assert done[0] == 1.0 and nonfinite[0] == 1.0
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert reward[0] == 0.0
