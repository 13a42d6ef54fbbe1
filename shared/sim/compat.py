"""COMPATIBILITY SHIM: brax 0.14.2 on jax >= 0.10 (google/brax#671, still open).

brax's `sac.train`, `ppo.train` and `brax.training.pmap.bcast_local_devices` call
`jax.device_put_replicated`, which jax 0.10 removed (AttributeError). `install()` puts
back a replacement that stacks one copy per device and shards the stack over a mesh axis
named 'i', brax's pmap axis name (`_PMAP_AXIS_NAME`): with any other sharding PPO's
`training_epoch` compiles a second time on its second epoch (MJX_BRAX.md §0.1, §3.1;
google/brax#674). On a jax that still has the function, `install()` leaves it alone.

This is the one module that patches a third-party library; delete it once brax ships a
release without `device_put_replicated`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

PMAP_AXIS = "i"  # brax.training.agents.{sac,ppo}.train._PMAP_AXIS_NAME


def device_put_replicated(x: Any, devices: Sequence[jax.Device]) -> Any:
    """Stack `len(devices)` copies of every leaf of `x`, sharded over mesh axis 'i'."""
    devices = list(devices)
    sharding = NamedSharding(Mesh(np.array(devices), (PMAP_AXIS,)), P(PMAP_AXIS))

    def put(leaf: Any) -> jax.Array:
        stacked = jnp.stack([jnp.asarray(leaf)] * len(devices))
        return jax.device_put(stacked, sharding)

    return jax.tree.map(put, x)


def install() -> bool:
    """Install the shim if this jax lacks `device_put_replicated`. Returns True when the
    shim is (now) the active implementation. Idempotent."""
    if hasattr(jax, "device_put_replicated"):
        return getattr(jax.device_put_replicated, "__robomorph_shim__", False)
    device_put_replicated.__robomorph_shim__ = True  # type: ignore[attr-defined]
    jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
    return True
