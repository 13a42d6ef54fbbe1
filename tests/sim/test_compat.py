"""The brax 0.14.2 + jax>=0.10 `device_put_replicated` shim (google/brax#671)."""

import jax
import jax.numpy as jnp
import numpy as np

from robomorph.shared.sim import compat


def test_install_provides_device_put_replicated():
    assert compat.install() in (True, False)
    assert compat.install() == compat.install()  # idempotent
    assert hasattr(jax, "device_put_replicated")


def test_replicates_every_leaf_over_mesh_axis_i():
    compat.install()
    devices = jax.local_devices()
    tree = {"w": jnp.arange(6.0).reshape(2, 3), "step": 3}
    out = jax.device_put_replicated(tree, devices)
    assert out["w"].shape == (len(devices), 2, 3)
    assert out["step"].shape == (len(devices),)
    np.testing.assert_array_equal(np.asarray(out["w"][0]), np.arange(6.0).reshape(2, 3))
    if compat.device_put_replicated is jax.device_put_replicated:
        assert out["w"].sharding.mesh.axis_names == ("i",)  # brax's pmap axis name


def test_brax_broadcast_helper_runs_through_the_shim():
    compat.install()
    from brax.training import pmap

    out = pmap.bcast_local_devices(jnp.ones(4), 1)
    assert out.shape == (1, 4)
    # a pmap over the replicated value sees one copy per device, axis 'i'
    total = jax.pmap(lambda x: jax.lax.psum(x, "i"), axis_name="i")(out)
    np.testing.assert_allclose(np.asarray(total), np.ones((1, 4)))


def test_brax_evaluator_compiles_its_rollout_once(reference_xmls):
    """The second evaluation used to miss jit's cache (its donated state came back on the
    pmap mesh) and compile the whole rollout again; with the shim every evaluation reuses
    one executable. Parameters reach the evaluator the way brax's SAC passes them."""
    compat.install()
    from brax.envs.wrappers.training import wrap
    from brax.training import acting
    from brax.training.agents.sac.train import _unpmap

    from robomorph.shared.sim.env import LocomotionEnv
    from robomorph.shared.sim.runtime import compile_by_program

    env = LocomotionEnv(reference_xmls[1])
    before = compile_by_program().get("jit(generate_eval_unroll)", (0.0, 0))[1]

    def policy_fn(params):
        def policy(obs, key):
            return jnp.tanh(params * jnp.ones(obs.shape[:-1] + (env.action_size,))), {}

        return policy

    batched = wrap(env, episode_length=8, action_repeat=1)  # as brax's trainers do
    evaluator = acting.Evaluator(
        batched, policy_fn, num_eval_envs=2, episode_length=8, action_repeat=1,
        key=jax.random.PRNGKey(0),
    )  # fmt: skip
    params = jax.device_put_replicated(jnp.float32(0.3), jax.local_devices())
    for step in range(3):  # as brax: first from the initial state, then after training epochs
        if step:
            params = jax.pmap(lambda p: p * 0.5, axis_name="i")(params)
        metrics = evaluator.run_evaluation(_unpmap(params), training_metrics={})
        assert np.isfinite(metrics["eval/episode_reward"])
    assert compile_by_program()["jit(generate_eval_unroll)"][1] - before == 1
