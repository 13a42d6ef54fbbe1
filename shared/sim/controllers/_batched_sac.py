"""Batched Brax SAC: B designs of one topology trained by one set of compiled programs
(issue 41, "Batched training").

`train_batch(tasks)` trains every task's design as `sac.run(task)` does — brax 0.14.2's
SAC (`brax.training.agents.sac.train.train`) with the settings of `task.config` and the
seed of `task.seed` — but with the B designs' models, network parameters, optimizer
states, replay buffers, env states and PRNG keys stacked on a leading axis and
`vmap`ped: each launch steps every design's envs and runs every design's gradient
updates. It is brax's trainer taken apart and put back around that axis:

* the pieces are brax's own pure functions: `make_sac_networks`, `sac.losses`,
  `gradients.gradient_update_fn`, `UniformSamplingQueue`, `running_statistics`,
  `acting.actor_step`/`generate_unroll`, the `EvalWrapper`; the SGD step, the training
  step, the prefill and the epoch are brax's, line for line, without `pmap`;
* the keys are split as brax splits them on one device (`_init`), so a design trained
  here follows the same random streams as `sac.run` with the same seed;
* the schedule is brax's: `ceil(min_replay_size / num_envs)` prefill steps, then
  `max(num_evals - 1, 1)` epochs, each a `lax.scan` of training steps and then a
  deterministic evaluation of `train_eval_envs` episodes (the training curve); an
  evaluation of the untrained policy first where `num_evals` > 1;
* the training curve, `keep_policy` ("best": the best point after the first) and the
  progress events go through one `CurveRecorder` per design, as in `sac.run`; the
  fitness rollouts (`robomorph.shared.sim.fitness`) are one `vmap`ped program for the batch.

The design travels as an argument (`SimConfig.model_in_state`): designs whose envs have
equal `LocomotionEnv.program_signature`s (one topology, see `benchmarks/topology.py`)
and equal settings share the programs, kept per (topology, settings) in the caller's
`ProgramCache` (one executable per B). Designs of other topologies, or other settings,
raise `BatchError` before anything compiles; `program_groups` sorts a mixed set into
batches.

`compile_batch(tasks, programs=...)` compiles a batch's programs ahead of its training
(`jit(...).lower(...).compile()`, kept by the program set, so a later `train_batch` of
that topology, settings and B compiles nothing), safe beside a training on another
thread; `peak_bytes` reads their memory from XLA's analysis and `choose_batch` the
largest B that fits a device's free memory.

Each design fails alone. A design MJX rejects is left out of the batch; a non-finite
training-curve reward or a deadline passed fails that design (its lane keeps running,
unread: `vmap` lanes never mix, so a NaN in one design's parameters cannot reach
another's); the others go on. `train_batch` returns, in the tasks' order, a
`ControllerRun` or the `SimulationError` of each design. What fails the whole launch
(device out of memory) raises, for the caller to split the batch.

Numerics (on the CPU, `tests/sim/test_batched_sac.py`): alone (B = 1) the tests' design
trains bitwise as `sac.run` trains it with the same seed (the same fitness rollouts; only
the curve's evaluator, on brax's one-device mesh, rounds differently); RoboGrammar's
flat design at the smoke preset did not (fitness 0.012691 against 0.012290, cause not
found; the env resets are bitwise equal). In a batch of B ≥ 2
its lane differs from that in float rounding: XLA's batched matrix products sum in
another order, and the training's chaos grows the difference, which stays far inside
the spread between seeds.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from robomorph.shared.sim import _mjx  # noqa: F401  before brax: keeps mjx's warp notice quiet

# isort: split
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.wrappers.training import EvalWrapper
from brax.training import acting, gradients, replay_buffers, types
from brax.training.acme import running_statistics, specs
from brax.training.agents.sac import losses as sac_losses
from brax.training.agents.sac import networks as sac_networks
from brax.training.agents.sac.train import TrainingState

from robomorph.shared.errors import SimulationError
from robomorph.shared.sim import runtime
from robomorph.shared.sim.config import SimConfig
from robomorph.shared.sim.controllers._brax import (
    EVAL_SEED_OFFSET,
    CurveRecorder,
    controller_run,
    make_envs,
    wrap_for_training,
)
from robomorph.shared.sim.env import LocomotionEnv, with_hfield_bound
from robomorph.shared.sim.fitness import make_policy_rollouts
from robomorph.shared.sim.task import ControllerRun, Task
from robomorph.shared.sim.trajectory import stride_for

ALPHA_LEARNING_RATE = 3e-4  # brax's SAC: fixed, not `learning_rate`
PROGRAMS_KEPT = 4  # (topology, settings, B) program sets kept in memory
MEMORY_MARGIN = 0.25  # of the free device memory `choose_batch` leaves unused


class BatchError(SimulationError):
    """The tasks cannot train as one batch: codes `empty_batch`, `settings_mismatch`,
    `topology_mismatch`, `not_batchable`."""

    code = "batch_mismatch"


@dataclass(frozen=True)
class Schedule:
    """brax SAC's step counts for one `SimConfig` (`sac/train.py`, `train`)."""

    min_replay_size: int
    prefill_actor_steps: int  # ceil(min_replay_size / num_envs)
    epochs: int  # max(num_evals - 1, 1)
    steps_per_epoch: int  # training steps (of num_envs env steps) per epoch
    initial_eval: bool  # num_evals > 1: the untrained policy is scored at step 0
    prefill_env_steps: int  # prefill_actor_steps × num_envs


def schedule_for(config: SimConfig) -> Schedule:
    c = config
    min_replay = min(c.sac.min_replay_size, c.num_timesteps - c.num_envs)  # as sac.run
    if min_replay >= c.num_timesteps:
        raise BatchError(
            f"no training would happen: min_replay_size {min_replay} >= num_timesteps "
            f"{c.num_timesteps}",
            code="not_batchable",
        )
    prefill = -(-min_replay // c.num_envs)
    epochs = max(c.num_evals - 1, 1)
    per_epoch = -(-(c.num_timesteps - prefill * c.num_envs) // (epochs * c.num_envs))
    return Schedule(min_replay, prefill, epochs, per_epoch, c.num_evals > 1, prefill * c.num_envs)


class BatchedSAC:
    """The jitted programs that train B designs of one topology with one `SimConfig`.

    Every program maps over the leading (design) axis of its arguments: `init(designs,
    seed_keys)`, `evaluate(eval_designs, normalizer, policy, eval_keys)`,
    `prefill(state, env_state, buffer, keys)`, `epoch(state, env_state, buffer, keys)`,
    `fitness((normalizer, policy), keys, eval_designs)`. `env` and `eval_env` supply the
    structure only (their `program_signature`); the numbers come from `designs`."""

    def __init__(self, env: LocomotionEnv, eval_env: LocomotionEnv, config: SimConfig) -> None:
        c, s = config, config.sac
        self.config = config
        self.schedule = sch = schedule_for(config)
        train_env = wrap_for_training(env, episode_length=c.episode_length)
        eval_wrapped = EvalWrapper(wrap_for_training(eval_env, episode_length=c.episode_length))
        obs_size, action_size = env.observation_size, env.action_size
        normalize = running_statistics.normalize if c.normalize_observations else (lambda x, y: x)
        network = sac_networks.make_sac_networks(
            observation_size=obs_size, action_size=action_size,
            preprocess_observations_fn=normalize, hidden_layer_sizes=tuple(c.hidden_layers),
        )  # fmt: skip
        self.make_policy = make_policy = sac_networks.make_inference_fn(network)
        alpha_optimizer = optax.adam(learning_rate=ALPHA_LEARNING_RATE)
        policy_optimizer = optax.adam(learning_rate=c.learning_rate)
        q_optimizer = optax.adam(learning_rate=c.learning_rate)
        dummy_obs, dummy_action = jnp.zeros((obs_size,)), jnp.zeros((action_size,))
        buffer = replay_buffers.UniformSamplingQueue(
            max_replay_size=s.max_replay_size,
            dummy_data_sample=types.Transition(
                observation=dummy_obs, action=dummy_action, reward=0.0, discount=0.0,
                next_observation=dummy_obs,
                extras={"state_extras": {"truncation": 0.0}, "policy_extras": {}},
            ),
            sample_batch_size=c.batch_size * c.grad_updates_per_step,
        )  # fmt: skip
        alpha_loss, critic_loss, actor_loss = sac_losses.make_losses(
            sac_network=network, reward_scaling=s.reward_scaling, discounting=c.discounting,
            action_size=action_size,
        )  # fmt: skip
        alpha_update = gradients.gradient_update_fn(alpha_loss, alpha_optimizer, None)
        critic_update = gradients.gradient_update_fn(critic_loss, q_optimizer, None)
        actor_update = gradients.gradient_update_fn(actor_loss, policy_optimizer, None)
        tau, num_envs = s.tau, c.num_envs

        def init(design, seed_key):
            """brax's `train` up to the prefill, on one device (process 0)."""
            rng, _ = jax.random.split(seed_key)  # brax: the second key randomizes envs
            global_key, local_key = jax.random.split(rng)
            local_key = jax.random.fold_in(local_key, 0)
            key_policy, key_q = jax.random.split(global_key)
            log_alpha = jnp.asarray(0.0, dtype=jnp.float32)
            policy_params = network.policy_network.init(key_policy)
            q_params = network.q_network.init(key_q)
            state = TrainingState(
                policy_optimizer_state=policy_optimizer.init(policy_params),
                policy_params=policy_params,
                q_optimizer_state=q_optimizer.init(q_params),
                q_params=q_params,
                target_q_params=q_params,
                gradient_steps=types.UInt64(hi=0, lo=0),
                env_steps=types.UInt64(hi=0, lo=0),
                alpha_optimizer_state=alpha_optimizer.init(log_alpha),
                alpha_params=log_alpha,
                normalizer_params=running_statistics.init_state(
                    specs.Array((obs_size,), jnp.dtype("float32"))
                ),
            )
            local_key, rb_key, env_key, eval_key = jax.random.split(local_key, 4)
            with train_env.design_from(design):
                env_state = train_env.reset(jax.random.split(env_key, num_envs))
            buffer_state = buffer.init(jax.random.split(rb_key, 1)[0])
            prefill_key, local_key = jax.random.split(local_key)
            return state, env_state, buffer_state, jax.random.split(prefill_key, 1)[0], \
                local_key, eval_key  # fmt: skip

        def sgd_step(carry, transitions):
            state, key = carry
            key, key_alpha, key_critic, key_actor = jax.random.split(key, 4)
            _, alpha_params, alpha_optimizer_state = alpha_update(
                state.alpha_params, state.policy_params, state.normalizer_params, transitions,
                key_alpha, optimizer_state=state.alpha_optimizer_state,
            )  # fmt: skip
            alpha = jnp.exp(state.alpha_params)
            _, q_params, q_optimizer_state = critic_update(
                state.q_params, state.policy_params, state.normalizer_params,
                state.target_q_params, alpha, transitions, key_critic,
                optimizer_state=state.q_optimizer_state,
            )  # fmt: skip
            _, policy_params, policy_optimizer_state = actor_update(
                state.policy_params, state.normalizer_params, state.q_params, alpha,
                transitions, key_actor, optimizer_state=state.policy_optimizer_state,
            )  # fmt: skip
            target_q_params = jax.tree_util.tree_map(
                lambda x, y: x * (1 - tau) + y * tau, state.target_q_params, q_params
            )
            state = state.replace(
                policy_optimizer_state=policy_optimizer_state, policy_params=policy_params,
                q_optimizer_state=q_optimizer_state, q_params=q_params,
                target_q_params=target_q_params, gradient_steps=state.gradient_steps + 1,
                alpha_optimizer_state=alpha_optimizer_state, alpha_params=alpha_params,
            )  # fmt: skip
            return (state, key), ()

        def get_experience(state, env_state, buffer_state, key):
            policy = make_policy((state.normalizer_params, state.policy_params))
            env_state, transitions = acting.actor_step(
                train_env, env_state, policy, key, extra_fields=("truncation",)
            )
            normalizer_params = running_statistics.update(
                state.normalizer_params, transitions.observation
            )
            buffer_state = buffer.insert(buffer_state, transitions)
            state = state.replace(
                normalizer_params=normalizer_params, env_steps=state.env_steps + num_envs
            )
            return state, env_state, buffer_state

        def training_step(state, env_state, buffer_state, key):
            experience_key, training_key = jax.random.split(key)
            state, env_state, buffer_state = get_experience(
                state, env_state, buffer_state, experience_key
            )
            buffer_state, transitions = buffer.sample(buffer_state)
            transitions = jax.tree_util.tree_map(
                lambda x: jnp.reshape(x, (c.grad_updates_per_step, -1) + x.shape[1:]),
                transitions,
            )
            (state, _), _ = jax.lax.scan(sgd_step, (state, training_key), transitions)
            return state, env_state, buffer_state

        def prefill(state, env_state, buffer_state, key):
            def f(carry, _):
                state, env_state, buffer_state, key = carry
                key, new_key = jax.random.split(key)
                state, env_state, buffer_state = get_experience(state, env_state, buffer_state, key)
                return (state, env_state, buffer_state, new_key), ()

            carry = (state, env_state, buffer_state, key)
            return jax.lax.scan(f, carry, (), length=sch.prefill_actor_steps)[0][:3]

        def epoch(state, env_state, buffer_state, local_key):
            """One brax epoch (`training_epoch`), with the epoch key split off as brax's
            host loop splits it; returns the next local key."""
            epoch_key, local_key = jax.random.split(local_key)

            def f(carry, _):
                state, env_state, buffer_state, k = carry
                k, new_key = jax.random.split(k)
                state, env_state, buffer_state = training_step(state, env_state, buffer_state, k)
                return (state, env_state, buffer_state, new_key), ()

            carry = (state, env_state, buffer_state, jax.random.split(epoch_key, 1)[0])
            (state, env_state, buffer_state, _), _ = jax.lax.scan(
                f, carry, (), length=sch.steps_per_epoch
            )
            return state, env_state, buffer_state, local_key

        def evaluate(eval_design, normalizer_params, policy_params, eval_key):
            """brax's `Evaluator.run_evaluation` on device: every episode's reward."""
            eval_key, unroll_key = jax.random.split(eval_key)
            with eval_wrapped.design_from(eval_design):
                first = eval_wrapped.reset(jax.random.split(unroll_key, c.train_eval_envs))
            policy = make_policy((normalizer_params, policy_params), deterministic=True)
            final, _ = acting.generate_unroll(
                eval_wrapped, first, policy, unroll_key, unroll_length=c.episode_length
            )
            return final.info["eval_metrics"].episode_metrics["reward"], eval_key

        rollouts = make_policy_rollouts(
            eval_env, make_policy, episode_length=c.episode_length,
            num_rollouts=c.eval_rollouts, record_stride=stride_for(c.episode_length),
        )  # fmt: skip
        # one design's functions, unmapped and not jitted
        self.per_design = dict(init=init, prefill=prefill, epoch=epoch, evaluate=evaluate,
                               fitness=rollouts)  # fmt: skip
        self.init = mapped(init)
        self.prefill = mapped(prefill, donate=(0, 1, 2))
        self.epoch = mapped(epoch, donate=(0, 1, 2))
        self.evaluate = mapped(evaluate)
        self.fitness = mapped(rollouts)
        self.peaks: dict[int, int] = {}  # B -> `peak_bytes` of its compiled programs

    def compile(self, designs: Any, eval_designs: Any) -> dict[str, jax.stages.Compiled]:
        """Compile the five programs for the B of `designs` and `eval_designs` (stacked
        as `train_batch` stacks them: arrays or `jax.ShapeDtypeStruct`s) before a
        training needs them; each `mapped` keeps its executable, and `peaks[B]` their
        memory. Returns the executables by program name."""
        b = _batch_of((designs,))
        keys = jax.eval_shape(lambda: jnp.stack([jax.random.PRNGKey(0)] * b))
        out = {"init": self.init.compile(designs, keys)}
        state, env_state, buffer_state, prefill_keys, local_keys, eval_keys = jax.eval_shape(
            self.init.jitted(b), designs, keys
        )
        out["prefill"] = self.prefill.compile(state, env_state, buffer_state, prefill_keys)
        out["epoch"] = self.epoch.compile(state, env_state, buffer_state, local_keys)
        policy = (state.normalizer_params, state.policy_params)
        out["evaluate"] = self.evaluate.compile(eval_designs, *policy, eval_keys)
        out["fitness"] = self.fitness.compile(policy, keys, eval_designs)
        # and the small eager ops `train_batch` runs between the programs (a design's
        # policy taken out of the batch and the chosen ones stacked again, the keys)
        zeros = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), policy)
        stack([lane(zeros, k) for k in range(b)])
        jnp.stack([jax.random.PRNGKey(k) for k in range(b)])
        peak = peak_bytes(out)
        if peak is not None:
            self.peaks[b] = peak
        return out


def peak_bytes(compiled: dict[str, jax.stages.Compiled]) -> int | None:
    """The most device memory a training of these programs holds at once, from XLA's
    memory analysis: the largest of each program's argument + output + temporary bytes,
    where the evaluations (curve points and fitness) also count the training state
    they run beside (the epoch's arguments: parameters, optimizer states, env states,
    replay buffers). Donated arguments are counted as if they were not (an upper
    bound). None where the backend gives no analysis."""
    stats = {}
    for name, c in compiled.items():
        try:
            stats[name] = c.memory_analysis()
        except Exception:  # a backend without it
            return None
        if stats[name] is None:
            return None

    def held(name: str) -> int:
        m = stats[name]
        return m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes

    live = stats["epoch"].argument_size_in_bytes
    return max(held("init"), held("prefill"), held("epoch"),
               held("evaluate") + live, held("fitness") + live)  # fmt: skip


class mapped:  # noqa: N801  a function's jitted form, named as the function it wraps
    """`fn` over the leading (design) axis of its arguments, jitted: `vmap` for B ≥ 2;
    for B = 1, `fn` itself between taking lane 0 and restoring the axis, which is the
    program brax runs on its one device (the tests' design alone trains bitwise as
    `sac.run` trains it). A `vmap` over one lane rounds differently from the unmapped
    function (the tests' first curve point: -6.2991400 against -6.2989960).

    `compile(*args)` compiles the program of the arguments' B ahead of its first call
    (`jit(...).lower(...).compile()`; abstract `jax.ShapeDtypeStruct`s will do) and
    keeps the executable: a call with arguments of those types runs it, however JAX's
    own caches were cleared meanwhile (`runtime.release_programs`)."""

    def __init__(self, fn, donate: tuple[int, ...] = ()) -> None:
        self._many = jax.jit(jax.vmap(fn), donate_argnums=donate)
        self._one = jax.jit(lambda *args: _with_axis(fn(*lane(args, 0))), donate_argnums=donate)
        self.compiled: dict[int, jax.stages.Compiled] = {}  # B -> its executable

    def jitted(self, b: int):
        return self._one if b == 1 else self._many

    def compile(self, *args) -> jax.stages.Compiled:
        b = _batch_of(args)
        self.compiled[b] = compiled = self.jitted(b).lower(*args).compile()
        return compiled

    def __call__(self, *args):
        b = _batch_of(args)
        compiled = self.compiled.get(b)
        if compiled is not None:
            try:
                return compiled(*args)
            except (TypeError, ValueError):  # other argument types or shardings than
                pass  # it was compiled for (checked before it runs, so nothing was
                # donated): the jit compiles its own
        return self.jitted(b)(*args)


def _batch_of(args: tuple) -> int:
    return jax.tree.leaves(args)[0].shape[0]


def _with_axis(tree: Any) -> Any:
    return jax.tree.map(lambda x: jnp.asarray(x)[None], tree)


class ProgramCache:
    """The `BatchedSAC` program sets of the last `capacity` (topology, settings) keys,
    least recently used dropped first: a later batch of a kept topology neither traces
    nor compiles again (jit keeps one executable per batch size). Its owner decides how
    long programs live: the warm evaluator process holds one for its lifetime
    (`robomorph.shared.coordination.evaluator_process`); `train_batch` without one builds the
    programs for that call alone.

    Dropping a set also drops every executable JAX holds in memory
    (`runtime.release_programs`: JAX's own caches would keep the dropped set's, and a
    process that trains topology after topology would grow until the kernel's map
    limit, docs/reliability.md); the kept sets then trace again on their next use,
    loading their executables from the persistent compilation cache where it is on."""

    def __init__(self, capacity: int = PROGRAMS_KEPT) -> None:
        if capacity < 1:
            raise ValueError(f"a ProgramCache keeps at least one program set, not {capacity}")
        self.capacity = capacity
        self._sets: OrderedDict[tuple, BatchedSAC] = OrderedDict()
        self._lock = threading.Lock()  # a compile ahead asks from another thread
        self._release_due = False

    def get(
        self, env: LocomotionEnv, eval_env: LocomotionEnv, config: SimConfig, *,
        release: bool = True,
    ) -> BatchedSAC:  # fmt: skip
        """The `BatchedSAC` of this topology and these settings: built once, then kept.
        `release` False (a compile ahead, while a training may run on another thread):
        a set dropped to make room leaves JAX's caches as they are until the next call
        that may release them, so the running training never traces again."""
        key = (env.program_signature(), eval_env.program_signature(), config)
        with self._lock:
            if key in self._sets:
                self._sets.move_to_end(key)
                programs = self._sets[key]
            else:
                while len(self._sets) >= self.capacity:
                    self._sets.popitem(last=False)
                    self._release_due = True
                programs = None
            if release and self._release_due:  # before a new set is built
                self._release_due = False
                runtime.release_programs()
            if programs is None:
                programs = self._sets[key] = BatchedSAC(env, eval_env, config)
        return programs

    def __contains__(self, envs_and_config: tuple) -> bool:
        env, eval_env, config = envs_and_config
        with self._lock:
            return (env.program_signature(), eval_env.program_signature(), config) in self._sets


def stack(trees: Sequence[Any]) -> Any:
    """One pytree whose leaves stack the trees' leaves on a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def lane(tree: Any, i: int) -> Any:
    """Design `i`'s slice of a stacked pytree."""
    return jax.tree.map(lambda x: x[i], tree)


def check_batchable(tasks: Sequence[Task]) -> SimConfig:
    """The one `SimConfig` of `tasks`, or BatchError: none, or settings that differ
    (only the seed may), or settings that keep the design out of the programs."""
    if not tasks:
        raise BatchError("train_batch needs at least one task", code="empty_batch")
    config = tasks[0].config
    for i, t in enumerate(tasks[1:], 1):
        if t.config != config:
            a, b = config.model_dump(), t.config.model_dump()
            diff = sorted(k for k in a if a[k] != b[k])
            raise BatchError(
                f"task {i}'s settings differ from task 0's ({', '.join(diff)}): a batch "
                "trains with one SimConfig", code="settings_mismatch",
            )  # fmt: skip
    if not config.model_in_state:
        raise BatchError(
            "batched training passes each design as an argument: it needs "
            "model_in_state=True", code="not_batchable",
        )  # fmt: skip
    return config


def _check_topology(envs: Sequence[tuple[int, LocomotionEnv, LocomotionEnv]]) -> None:
    _, env0, eval0 = envs[0]
    sig, eval_sig = env0.program_signature(), eval0.program_signature()
    for i, env, eval_env in envs[1:]:
        which = [name for name, a, b in (
            ("training", env.program_signature(), sig),
            ("evaluation", eval_env.program_signature(), eval_sig),
        ) if a != b]  # fmt: skip
        if which:
            raise BatchError(
                f"task {i}'s {' and '.join(which)} model has another topology than task "
                f"{envs[0][0]}'s (static structure, array shapes or site indices differ): "
                "a batch holds designs of one topology",
                code="topology_mismatch",
            )


def program_groups(tasks: Sequence[Task]) -> list[list[int]]:
    """The tasks' indices grouped by the programs they train in (equal
    `program_signature`s of both envs; the settings are the caller's to match), in
    order, each group a batch for `train_batch`. A task whose model MJX rejects is a
    group of its own, whose `train_batch` reports why."""
    groups: dict[object, list[int]] = {}
    for i, task in enumerate(tasks):
        try:
            env, eval_env = make_envs(task)
            key: object = (env.program_signature(), eval_env.program_signature())
        except SimulationError:
            key = ("alone", i)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def choose_batch(
    peaks: Mapping[int, int], free_bytes: int, *, most: int, margin: float = MEMORY_MARGIN
) -> int:
    """The largest B ≤ `most` whose training fits in `free_bytes` less a `margin`
    (a fraction), from the `peak_bytes` measured at some batch sizes (`peaks`, B ->
    bytes). A B that was not measured is bounded from each measured k as
    `peaks[k] × max(1, B / k)`: a batch's memory grows with B, at most in proportion
    (its per-design arrays scale with B, the rest stays), so the bound is never below
    the need. At least 1: a design alone is always tried (and fails alone if it does
    not fit)."""
    if not peaks:
        raise ValueError("choose_batch needs the memory of at least one compiled batch size")
    budget = free_bytes * (1.0 - margin)

    def need(b: int) -> float:
        return min(peak * max(1.0, b / k) for k, peak in peaks.items())

    fits = [b for b in range(1, most + 1) if need(b) <= budget]
    return max(fits, default=1)


def stacked_designs(live: Sequence[tuple[int, LocomotionEnv, LocomotionEnv]]) -> tuple[Any, Any]:
    """The training and the evaluation models of `live`'s designs, stacked (the
    programs' `designs` and `eval_designs`)."""
    designs = stack(with_hfield_bound([env.params for _, env, _ in live]))
    eval_designs = stack(with_hfield_bound([eval_env.params for _, _, eval_env in live]))
    return designs, eval_designs


def compile_batch(tasks: Sequence[Task], *, programs: ProgramCache) -> BatchedSAC:
    """Compile, ahead of `train_batch(tasks, programs=programs)`, the programs it will
    train in (those of the tasks' topology, settings and B) and keep them in `programs`
    (not releasing JAX's caches: a training may run on another thread meanwhile); the
    program set, whose `peaks[B]` holds their memory. Raises `BatchError` where
    `train_batch` would, and `SimulationError` where a task's model is rejected (a
    design that `train_batch` would leave out changes the batch's B: nothing to
    compile ahead)."""
    tasks = list(tasks)
    config = check_batchable(tasks)
    live = [(i, *make_envs(task)) for i, task in enumerate(tasks)]
    _check_topology(live)
    p = programs.get(live[0][1], live[0][2], config, release=False)
    p.compile(*stacked_designs(live))
    return p


def train_batch(
    tasks: Sequence[Task], *, programs: ProgramCache | None = None
) -> list[ControllerRun | SimulationError]:
    """Train and score B designs of one topology with one settings (`task.config`, seeds
    apart) in one set of programs; per task, in order, its `ControllerRun` or the
    `SimulationError` that failed it alone. Raises `BatchError` for tasks that cannot
    share the programs; what fails every design at once (out of memory) raises too.
    `programs`: where the compiled programs are looked up and kept (None: built for
    this call only)."""
    tasks = list(tasks)
    config = check_batchable(tasks)
    schedule = schedule_for(config)
    out: list[ControllerRun | SimulationError | None] = [None] * len(tasks)
    live: list[tuple[int, LocomotionEnv, LocomotionEnv]] = []
    for i, task in enumerate(tasks):
        try:
            live.append((i, *make_envs(task)))
        except SimulationError as e:  # MJX rejects this model: it alone fails
            out[i] = e
    if not live:
        return out  # type: ignore[return-value]
    _check_topology(live)
    programs = programs if programs is not None else ProgramCache(1)
    p = programs.get(live[0][1], live[0][2], config)
    live_tasks = [tasks[i] for i, _, _ in live]
    recorders = [CurveRecorder(t) for t in live_tasks]
    failed: dict[int, SimulationError] = {}  # lane -> what failed it
    designs, eval_designs = stacked_designs(live)
    seed_keys = jnp.stack([jax.random.PRNGKey(t.seed) for t in live_tasks])

    t0 = time.monotonic()
    state, env_state, buffer_state, prefill_keys, local_keys, eval_keys = p.init(designs, seed_keys)

    def curve_point(step: int) -> None:
        nonlocal eval_keys
        rewards, eval_keys = p.evaluate(
            eval_designs, state.normalizer_params, state.policy_params, eval_keys
        )
        rewards = np.asarray(rewards)
        params = (state.normalizer_params, state.policy_params)
        record_point(recorders, failed, step, rewards, params)

    if schedule.initial_eval:
        curve_point(0)
    state, env_state, buffer_state = p.prefill(state, env_state, buffer_state, prefill_keys)
    step = schedule.prefill_env_steps
    for _ in range(schedule.epochs):
        if len(failed) == len(live):
            break
        state, env_state, buffer_state, local_keys = p.epoch(
            state, env_state, buffer_state, local_keys
        )
        step += schedule.steps_per_epoch * config.num_envs
        curve_point(step)
    train_s = time.monotonic() - t0

    final = (state.normalizer_params, state.policy_params)
    chosen, steps = [], []
    for k, rec in enumerate(recorders):
        params, policy_step = rec.policy(lane(final, k))
        chosen.append(params)
        steps.append(policy_step)
        if k not in failed:
            try:
                live_tasks[k].check_deadline("train")
                live_tasks[k].on_phase("evaluate")
            except SimulationError as e:
                failed[k] = e
    t1 = time.monotonic()
    eval_keys = jnp.stack([jax.random.PRNGKey(t.seed + EVAL_SEED_OFFSET) for t in live_tasks])
    rollouts = jax.device_get(p.fitness(stack(chosen), eval_keys, eval_designs))
    eval_s = time.monotonic() - t1
    for k, (i, _, eval_env) in enumerate(live):
        if k in failed:
            out[i] = failed[k]
            continue
        run = controller_run(
            tasks[i], eval_env, lane(rollouts, k), curve=recorders[k].curve,
            policy_step=steps[k], train_s=train_s, eval_s=eval_s,
        )  # fmt: skip
        out[i] = dataclasses.replace(run, batch_size=len(live))
    return out  # type: ignore[return-value]


def record_point(
    recorders: Sequence[CurveRecorder],
    failed: dict[int, SimulationError],
    step: int,
    rewards: np.ndarray,
    params: Any,
) -> None:
    """One training-curve point for every design still training: its mean episode
    reward (`rewards[k]`, one row of episodes per design, averaged as brax's evaluator
    averages) and, for `keep_policy` "best", its parameters (lane k of `params`). A
    design whose point fails (a non-finite reward, its deadline) goes into `failed`."""
    for k, rec in enumerate(recorders):
        if k in failed:
            continue
        if rec.task.config.keep_policy == "best":
            rec.scored(lane(params, k))
        try:
            rec(step, {"eval/episode_reward": np.mean(rewards[k])})
        except SimulationError as e:
            failed[k] = e
