"""COMPATIBILITY SHIMS: brax 0.14.2 on jax >= 0.10 (google/brax#671, still open).

brax's `sac.train`, `ppo.train` and `brax.training.pmap.bcast_local_devices` call
`jax.device_put_replicated`, which jax 0.10 removed (AttributeError). `install()` puts
back a replacement that stacks one copy per device and shards the stack over a mesh axis
named 'i', brax's pmap axis name (`_PMAP_AXIS_NAME`): with any other sharding PPO's
`training_epoch` compiles a second time on its second epoch (MJX_BRAX.md §0.1, §3.1;
google/brax#674). On a jax that still has the function, `install()` leaves it alone.

The same mesh costs one XLA compile of brax's evaluation rollout per training: the
policy parameters brax hands its `Evaluator` live on that mesh, so the rollout's output
state (which the next evaluation donates back in) does too, while the first donated state
came from a plain `jit(reset)` on one device. The second evaluation then misses jit's
cache and compiles the 1000-step rollout again (MJX_BRAX.md §3.1 (b); `generate_eval_unroll`,
20 % of a smoke training's compile time on the CPU). With one local device, `install()`
also places the `Evaluator`'s first donated state on the mesh, so every evaluation reuses
one executable.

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


def _pmap_mesh(devices: Sequence[jax.Device]) -> Mesh:
    """The one-axis mesh brax's pmapped programs run on (axis 'i')."""
    return Mesh(np.array(list(devices)), (PMAP_AXIS,))


def device_put_replicated(x: Any, devices: Sequence[jax.Device]) -> Any:
    """Stack `len(devices)` copies of every leaf of `x`, sharded over mesh axis 'i'."""
    devices = list(devices)
    sharding = NamedSharding(_pmap_mesh(devices), P(PMAP_AXIS))

    def put(leaf: Any) -> jax.Array:
        stacked = jnp.stack([jnp.asarray(leaf)] * len(devices))
        return jax.device_put(stacked, sharding)

    return jax.tree.map(put, x)


def _evaluator_state_on_mesh() -> None:
    """Wrap `brax.training.acting.Evaluator.__init__` so that its first donated state has
    the sharding of every later one (see the module docstring). One local device only:
    that is how workers run (one process per GPU); with several, brax is left as it is."""
    from brax.training import acting

    init = acting.Evaluator.__init__
    if getattr(init, "__robomorph_shim__", False):
        return

    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        devices = jax.local_devices()
        if len(devices) == 1:
            on_mesh = NamedSharding(_pmap_mesh(devices), P())
            self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, on_mesh)

    __init__.__robomorph_shim__ = True  # type: ignore[attr-defined]
    acting.Evaluator.__init__ = __init__


def install() -> bool:
    """Install the shims if this jax lacks `device_put_replicated`. Returns True when the
    shim is (now) the active implementation. Idempotent."""
    if hasattr(jax, "device_put_replicated"):
        return getattr(jax.device_put_replicated, "__robomorph_shim__", False)
    device_put_replicated.__robomorph_shim__ = True  # type: ignore[attr-defined]
    jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
    _evaluator_state_on_mesh()
    return True
