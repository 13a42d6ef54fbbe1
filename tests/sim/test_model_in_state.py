"""`model_in_state`: the MJX model as an argument of the compiled programs, so designs of
one topology share them (robomorph.shared.sim.env, "Where the model lives")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from robomorph.shared.compiler import CompileOptions, compile_design
from robomorph.shared.design import parse_design
from robomorph.shared.sim.env import LocomotionEnv, vmap_env
from tests.sim.designs import ONE_LEG_PAIR

REPO = Path(__file__).resolve().parents[2]

# The second differs only in the link's length: the two share their topology (bodies,
# joints, geoms, actuators) but not one number of it.
LONG = ONE_LEG_PAIR
SHORT = LONG.replace("make_long_limb_link", "make_normal_limb_link")


def _xml(text: str) -> str:
    return compile_design(parse_design(text), "flat", CompileOptions(self_collisions=False))


def test_the_env_in_the_state_steps_like_the_env_in_the_program():
    xml = _xml(LONG)
    plain, carried = LocomotionEnv(xml), LocomotionEnv(xml, model_in_state=True)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    (reset0, step0), (reset1, step1) = vmap_env(plain), vmap_env(carried)
    s0, s1 = jax.jit(reset0)(plain.params, keys), jax.jit(reset1)(carried.params, keys)
    assert "env" not in s0.info
    assert s1.info["env"].min_head_z.shape == ()  # the batch shares one copy of the design
    assert s1.info["env"].model.body_pos.shape == plain.mjx_model.body_pos.shape
    step0, step1 = jax.jit(step0), jax.jit(step1)
    action = jnp.full((4, plain.action_size), 0.7)
    for _ in range(25):
        s0, s1 = step0(s0, action), step1(s1, action)
    # the same physics; only float rounding differs (XLA folds constants, not arguments)
    np.testing.assert_allclose(s1.pipeline_state.qpos, s0.pipeline_state.qpos, atol=1e-4)
    np.testing.assert_allclose(s1.reward, s0.reward, atol=1e-3)
    np.testing.assert_array_equal(s1.done, s0.done)


def test_the_training_wrapper_keeps_one_copy_through_episodes_and_resets():
    """brax's episode and auto-reset wrappers around our shared-design vmap."""
    from robomorph.shared.sim.controllers._brax import wrap_for_training

    env = wrap_for_training(LocomotionEnv(_xml(LONG), model_in_state=True), episode_length=5)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    step = jax.jit(env.step)
    for _ in range(7):  # past the episode length: every env auto-resets once
        state = step(state, jnp.zeros((3, env.action_size)))
    assert state.info["env"].min_head_z.shape == () and state.info["steps"].shape == (3,)
    assert np.all(np.asarray(state.info["steps"]) == 2)


# In a fresh process with its own persistent cache: evaluate the fitness program of the
# long-link design, then of the short-link one, and count the second one's XLA compiles.
PROBE = """
import json, sys
import jax, jax.numpy as jnp
import robomorph.shared.sim.runtime as rt
from robomorph.shared.sim.env import LocomotionEnv
from robomorph.shared.sim.fitness import make_policy_fitness
rt.enable_compilation_cache()
def make_policy(params, deterministic=True):
    return lambda obs, key: (jnp.tanh(obs[..., :1] * params) * jnp.ones(2), {})
out = []
for xml in json.loads(sys.stdin.read()):
    env = LocomotionEnv(xml, model_in_state=sys.argv[1] == "1")
    fitness = make_policy_fitness(env, make_policy, episode_length=30, num_rollouts=3)
    before = [sum(n for _, n in f().values()) for f in (rt.compile_by_program, rt.cache_loads_by_program)]
    returns = fitness(jnp.float32(0.5), jax.random.PRNGKey(0)).returns
    after = [sum(n for _, n in f().values()) for f in (rt.compile_by_program, rt.cache_loads_by_program)]
    out.append({"compiles": after[0] - before[0], "loads": after[1] - before[1],
                "returns": [float(r) for r in returns]})
print(json.dumps(out))
"""


def _probe(model_in_state: bool, cache: Path) -> list[dict]:
    env = {**os.environ, "ROBOMORPH_JAX_CACHE": str(cache), "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-c", PROBE, "1" if model_in_state else "0"], cwd=REPO, env=env,
                       input=json.dumps([_xml(LONG), _xml(SHORT)]), capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_design_of_the_same_topology_reuses_the_compiled_program(tmp_path):
    first, second = _probe(True, tmp_path / "carried")
    assert first["compiles"] >= 1 and second["compiles"] == 0
    assert second["loads"] >= 1  # served by the persistent cache
    assert second["returns"] != first["returns"]  # ... and run with the second design's numbers

    _, baked = _probe(False, tmp_path / "baked")  # model_in_state off: the model is in the program
    assert baked["compiles"] >= 1 and baked["loads"] == 0


TRAIN_PROBE = """
import json, sys
import robomorph.shared.sim.runtime as rt
from robomorph.shared.sim.config import preset
from robomorph.shared.sim.evaluate import evaluate_xml
out = []
for train_xml, eval_xml in json.loads(sys.stdin.read()):
    before = rt.compile_by_program()
    res = evaluate_xml(train_xml, eval_xml, preset("smoke", model_in_state=True), seed=0)
    assert res.status == "ok", res.failure
    out.append({"compiled": {k: n - before.get(k, (0, 0))[1] for k, (_, n) in rt.compile_by_program().items()
                             if n > before.get(k, (0, 0))[1]},
                "maps": sum(1 for _ in open("/proc/self/maps"))})  # memory mappings held after it
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def two_trainings(tmp_path_factory) -> list[dict]:
    """The long-link design's SAC training (smoke preset), then the short-link one's, in
    one fresh process with its own persistent cache: what each compiled, and the
    process's memory mappings after each."""
    designs = [[_xml(t), compile_design(parse_design(t), "flat", CompileOptions(self_collisions=True))]
               for t in (LONG, SHORT)]  # fmt: skip
    env = {
        **os.environ,
        "ROBOMORPH_JAX_CACHE": str(tmp_path_factory.mktemp("cache")),
        "PYTHONPATH": str(REPO),
    }
    r = subprocess.run([sys.executable, "-c", TRAIN_PROBE], cwd=REPO, env=env, input=json.dumps(designs),
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_sac_training_of_a_same_topology_design_compiles_only_what_resets(two_trainings):
    """Through brax's SAC trainer: the second design's training, evaluator and fitness
    programs come from the cache; what still compiles is the small programs that only
    reset (brax's initial pmapped reset, the evaluator's first state), which hold the
    model as constants."""
    first, second = (e["compiled"] for e in two_trainings)
    assert "jit(rollouts)" in first and "jit(rollouts)" not in second
    assert "jit(generate_eval_unroll)" in first and "jit(generate_eval_unroll)" not in second
    assert sum(first.values()) >= 5 and set(second) <= {"jit(_fun)", "jit(reset)"}
    assert second.get("jit(_fun)", 0) < first["jit(_fun)"]  # the training programs were loaded


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="counts Linux memory mappings")
def test_an_evaluation_leaves_no_compiled_programs_in_memory(two_trainings):
    """A process that evaluates design after design must not grow: JAX keeps every
    executable it compiles or loads, about 1,500 memory mappings per smoke training on a
    CPU, until the kernel's per-process limit stops LLVM. `evaluate_xml` drops them."""
    first, second = (e["maps"] for e in two_trainings)
    assert second - first < 400, (first, second)
