"""The brax 0.14.2 + jax>=0.10 `device_put_replicated` shim (google/brax#671)."""

import jax
import jax.numpy as jnp
import numpy as np

from shared.sim import compat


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
