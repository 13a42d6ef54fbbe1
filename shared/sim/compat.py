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

brax's evaluator also resets its envs inside the rollout program, so with
`SimConfig.model_in_state` that program still held the design as constants and compiled
again for every design of a topology (the largest program left: 23.6 s on an H100).
When the eval env can reset with a design given to it (`design_from`, our shared-design
vmap wrapper), `install()` rebuilds the `Evaluator`'s rollout to reset with the design
carried in the donated state (`info["env"]`): an argument, as in training. Same
function, same donation; only where the design's arrays come from changes.

`policy_sink` hands the parameters brax's `Evaluator` scores to the caller (the
training-curve recorder keeps the best-scoring policy, `SimConfig.keep_policy`): brax's
SAC has no `policy_params_fn` callback and PPO's gives the parameters apart from their
score. The patched `run_evaluation` calls the sink set for this context, if any, with
the same parameters it then evaluates.

This is the one module that patches a third-party library; delete the first two shims
once brax ships a release without `device_put_replicated`.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

PMAP_AXIS = "i"  # brax.training.agents.{sac,ppo}.train._PMAP_AXIS_NAME

_policy_sink: contextvars.ContextVar[Callable[[Any], None] | None] = contextvars.ContextVar(
    "policy_sink", default=None
)


def policy_sink_current() -> Callable[[Any], None] | None:
    """The sink of this context (`policy_sink`), or None."""
    return _policy_sink.get()


@contextlib.contextmanager
def policy_sink(sink: Callable[[Any], None]) -> Iterator[None]:
    """Inside this context every brax `Evaluator.run_evaluation` first calls
    `sink(policy_params)` with the (normalizer, policy) parameters it is about to score."""
    token = _policy_sink.set(sink)
    try:
        yield
    finally:
        _policy_sink.reset(token)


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


def _patch_evaluator() -> None:
    """Wrap `brax.training.acting.Evaluator.__init__`: (a) with our
    `device_put_replicated` active and one local device (how workers run: one process
    per GPU), its first donated state gets the sharding of every later one; (b) with an
    eval env that has `design_from`, its rollout takes the design from the donated
    state (see the module docstring); and its `run_evaluation` to call the
    `policy_sink` of the context. Idempotent."""
    from brax.training import acting

    init = acting.Evaluator.__init__
    if getattr(init, "__robomorph_shim__", False):
        return

    def __init__(self, eval_env, *args, **kwargs):
        init(self, eval_env, *args, **kwargs)
        devices = jax.local_devices()
        if getattr(jax.device_put_replicated, "__robomorph_shim__", False) and len(devices) == 1:
            on_mesh = NamedSharding(_pmap_mesh(devices), P())
            self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, on_mesh)
        design_from = getattr(eval_env, "design_from", None)
        if design_from is not None and "env" in self._eval_state_to_donate.info:
            unroll = self._generate_eval_unroll.__wrapped__  # brax's function, not yet traced

            def generate_eval_unroll(donated, policy_params, key):
                with design_from(donated.info["env"]):
                    return unroll(donated, policy_params, key)

            self._generate_eval_unroll = jax.jit(
                generate_eval_unroll, donate_argnums=(0,), keep_unused=True
            )

    run_evaluation = acting.Evaluator.run_evaluation

    def run_evaluation_with_sink(self, policy_params, *args, **kwargs):
        sink = policy_sink_current()
        if sink is not None:
            sink(policy_params)
        return run_evaluation(self, policy_params, *args, **kwargs)

    __init__.__robomorph_shim__ = True  # type: ignore[attr-defined]
    acting.Evaluator.__init__ = __init__
    acting.Evaluator.run_evaluation = run_evaluation_with_sink


def install() -> bool:
    """Install the shims: `device_put_replicated` if this jax lacks it, and the
    `Evaluator` patch. Returns True when our `device_put_replicated` is (now) the active
    implementation. Idempotent."""
    if not hasattr(jax, "device_put_replicated"):
        device_put_replicated.__robomorph_shim__ = True  # type: ignore[attr-defined]
        jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
    _patch_evaluator()
    return getattr(jax.device_put_replicated, "__robomorph_shim__", False)
