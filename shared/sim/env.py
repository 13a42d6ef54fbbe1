"""One locomotion environment for every design, on MJX (paper §Experimental Setup, eq. 1).

`LocomotionEnv(xml)` implements brax's `Env` interface over a plain `mjx.Model`, in the
style of mujoco_playground's `MjxEnv`, rather than subclassing brax's `PipelineEnv`:

* one `MjModel` compiled from the XML serves MJX, the native MuJoCo paths (MPPI on a CPU,
  the pre-flight) and the tests, because brax's loader fuses jointless bodies (renaming
  them) and edits the MjModel's ranges in place;
* the state is `mjx.Data` and the model a plain `mjx.Model` pytree, which is what a
  training loop that takes the model as a jit argument (MJX_BRAX.md §3.4) or MJX-Warp
  needs later; brax's `System` adds fields nothing here uses.
brax's trainers only need `reset`, `step`, `observation_size`, `action_size`, `backend`.

Observation (10 + 2·n_hinges floats, then the optional extras). The paper's state is
every joint's position and velocity; a free-floating robot also needs to sense how it is
lying to balance, so the root's state is added in its own frame (invariant to where it is
and which way it faces):
  root height (1), gravity direction in the root frame (3), root linear velocity in the
  root frame (3), root angular velocity (3), hinge positions, hinge velocities.
Extras (`SimConfig.terrain_scan`, `SimConfig.clock_hz`; off by default):
  the terrain's height under points `terrain_scan` metres ahead of the head along +x (one
  vertical ray each, `mjx.ray` against the world body's geoms, i.e. the terrain), relative
  to the root's height and clipped to [-SCAN_DEPTH, SCAN_TOP] (a ray that finds nothing,
  e.g. over a gap whose floor is deeper, reads -SCAN_DEPTH); then sin and cos of
  2π f t for each f in `clock_hz`, t the simulated time since reset (a phase a gait can
  follow).

Action: one value per actuator in (-1, 1), clipped and written to `ctrl` (the contract
gives every actuator ctrlrange -1..1: torque motors, wheel velocity servos).

Reward (eq. 1): forward (+x) velocity of the `head` site over the control step,
(x_head(t+1) - x_head(t)) / dt, with dt = n_frames physics steps; positions come from a
kinematics pass after the step, so they belong to the new state. A non-finite step gives
reward 0 and a zeroed observation (so NaN never reaches a replay buffer) and ends the
episode.

Where the model lives (`model_in_state`; `SimConfig` turns it on, the class's own default
is off). Off, the `mjx.Model` and the design's own
numbers (rest pose, head offset, height threshold) are attributes, so every program brax
compiles holds them as constants: two designs that differ only in link lengths or joint
axes compile everything again (MJX_BRAX.md §3). With `model_in_state=True` they travel in
`State.info["env"]` (an `EnvParams`), which brax's training programs take as an argument
like the rest of the env state; designs of one topology (same static structure) then
lower to the same programs, and JAX's persistent cache serves the second one. Only
`reset` still bakes them in, and what calls it inside one program: brax's initial reset;
brax's evaluator rollout resets with the design from its donated state instead
(`robomorph.shared.sim.compat`). A batch of envs shares one copy: `vmap_env` maps every part of the state over the
batch except `info["env"]` (brax's own `VmapWrapper` would copy the model into every env;
`robomorph.shared.sim.controllers._brax` wraps with ours). XLA cannot fold the model's values into
the physics any more, so floats differ in the last bits from the default programs.

Termination ("unhealthy", paper: "based on z-height"): the head below
`robomorph.shared.sim.model.min_head_height` above the ground under it (`Ground.fall_line`; by
default a quarter of its rest height; with
`health_rule="lift"` a share of its rest height above lying on its body, so that a legged
design that collapses onto its belly is down), or the root's rest-pose up axis pointing
below the horizon (upside down), or a non-finite state.

`alive_bonus` (training only, `SimConfig.alive_bonus`): a constant added to the reward of
every step on which the robot is still healthy after it, so that ending an episode
never pays more than living under SAC's entropy term. The evaluation env keeps it 0:
the fitness is eq. 2's head speed alone. `terminate` and `fall_penalty` (training only,
`SimConfig.train_termination`, `SimConfig.fall_penalty`): whether an unhealthy step ends
the training rollout, and a constant taken off the reward of every unhealthy step, so
that a flip costs the learner something beyond the reward it stops. Episode length is not the env's business:
brax's EpisodeWrapper and the fitness loop truncate at `SimConfig.episode_length`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from robomorph.shared.sim._mjx import mjx  # before brax: keeps mjx's warp notice quiet

# isort: split
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from robomorph.shared.errors import SimulationError
from robomorph.shared.sim.config import HealthRule
from robomorph.shared.sim.model import LoadedModel, load_model, min_head_height

FREE_QPOS = 7  # free joint: 3 position + 4 quaternion
FREE_QVEL = 6
SCAN_TOP = 0.5  # m above the root: where the terrain scan's rays start, and its largest reading
SCAN_DEPTH = 1.0  # m below the root: the scan's lowest reading (gap's catch plane is 1 m down)


def put_model(model: LoadedModel) -> mjx.Model:
    """`mjx.put_model` with MJX's refusals mapped to `SimulationError("mjx_unsupported")`."""
    try:
        return mjx.put_model(model.fresh_model())
    except NotImplementedError as e:
        raise SimulationError(f"MJX cannot simulate this model: {e}", code="mjx_unsupported") from e
    except Exception as e:
        raise SimulationError(f"MJX rejected the model: {e}", code="mjx_unsupported") from e


class EnvParams(NamedTuple):
    """Everything design-specific that the env's step reads (a pytree; see the module
    docstring, "Where the model lives")."""

    model: mjx.Model
    qpos0: jax.Array  # (nq,) rest pose
    up_local: jax.Array  # (3,) the root's rest-pose up axis in its own frame
    head_offset: jax.Array  # (3,) head site in the root frame
    min_head_z: jax.Array  # () unhealthy below this height above the ground


class LocomotionEnv(Env):
    """Forward-locomotion task for any contract-following XML (see module docstring)."""

    def __init__(
        self,
        xml: str | LoadedModel,
        *,
        n_frames: int = 4,
        reset_noise_scale: float = 0.05,
        min_head_height_ratio: float = 0.25,
        health_rule: HealthRule = "height",
        min_up_z: float = 0.0,
        alive_bonus: float = 0.0,
        terminate: bool = True,
        fall_penalty: float = 0.0,
        terrain_scan: Sequence[float] = (),
        clock_hz: Sequence[float] = (),
        model_in_state: bool = False,
    ) -> None:
        self.model = xml if isinstance(xml, LoadedModel) else load_model(xml)
        self.n_frames = int(n_frames)
        self.reset_noise_scale = float(reset_noise_scale)
        self.min_up_z = float(min_up_z)
        self.alive_bonus = float(alive_bonus)
        self.terminate = bool(terminate)
        self.fall_penalty = float(fall_penalty)
        self.terrain_scan = tuple(float(x) for x in terrain_scan)
        self.clock_hz = tuple(float(f) for f in clock_hz)
        self.model_in_state = bool(model_in_state)
        m = self.model.mj_model
        if self.terrain_scan:
            self._scan_poses, self._robot_bodies = _terrain_poses(m)
        self._head = self.model.head_site
        self._root = self.model.root_body
        # The contract puts `head` on the root body: its pose then follows from qpos
        # alone, which saves a kinematics pass (≈3.5 s of XLA compile on a CPU) per program.
        self._head_on_root = int(m.site_bodyid[self._head]) == self._root
        self.params = EnvParams(
            model=put_model(self.model),
            qpos0=jnp.asarray(m.qpos0, dtype=jnp.float32),
            up_local=jnp.asarray(self.model.up_local, dtype=jnp.float32),
            head_offset=jnp.asarray(m.site_pos[self._head], dtype=jnp.float32),
            min_head_z=jnp.asarray(
                min_head_height(self.model, min_head_height_ratio, health_rule), dtype=jnp.float32
            ),
        )

    @property
    def mjx_model(self) -> mjx.Model:
        return self.params.model

    def program_signature(self) -> tuple:
        """What this env's compiled programs hold as constants: the model's static
        structure (the pytree definition, which carries MJX's numpy fields, and every
        array's shape and dtype), the site and body indices, the control step and the
        env's settings. Two envs with equal signatures run one program, each with its own
        `params` as an argument (`model_in_state`): they share a topology. MJX's one
        static number field, the heightfield collision bound, is left out: a batch
        takes its largest (`with_hfield_bound`)."""
        (params,) = with_hfield_bound([self.params], bound=0.0)
        leaves, treedef = jax.tree.flatten(params)
        arrays = tuple((tuple(x.shape), str(x.dtype)) for x in leaves)
        return (
            treedef, arrays, self.dt, self._head, self._root, self._head_on_root,
            self.n_frames, self.reset_noise_scale, self.min_up_z, self.alive_bonus,
            self.terminate, self.fall_penalty, self.terrain_scan, self.clock_hz,
            self.model.ground.key(), self.model_in_state,
        )  # fmt: skip

    # -- brax Env interface ---------------------------------------------------------------

    @property
    def dt(self) -> float:
        return float(self.model.mj_model.opt.timestep) * self.n_frames

    @property
    def observation_size(self) -> int:
        # brax's default runs reset() eagerly, op by op: ~40 s per model on a CPU.
        return int(jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        return self.reset_with(self.params, rng)

    def reset_with(self, p: EnvParams, rng: jax.Array) -> State:
        """`reset` for the design `p` (an argument of the caller's program, not a constant)."""
        m = p.model
        k_pos, k_vel = jax.random.split(rng)
        s = self.reset_noise_scale
        nq, nv = p.qpos0.shape[0], m.nv
        hinge_noise = jax.random.uniform(k_pos, (nq - FREE_QPOS,), minval=-s, maxval=s)
        qpos = p.qpos0.at[FREE_QPOS:].add(hinge_noise)
        qvel = jax.random.uniform(k_vel, (nv,), minval=-s, maxval=s)
        data = mjx.make_data(m).replace(qpos=qpos, qvel=qvel)
        if not self._head_on_root:
            data = mjx.kinematics(m, data)
        zero = jnp.zeros(())
        head, _ = self._head_and_root_rot(p, data)
        metrics = {"head_vx": zero, "head_z": head[2], "nonfinite": zero}
        info = {"env": p} if self.model_in_state else {}
        return State(data, self._obs(p, data), zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        p = state.info["env"] if self.model_in_state else self.params
        m = p.model
        before = state.pipeline_state
        ctrl = jnp.clip(action, -1.0, 1.0)

        def physics_step(d, _):
            return mjx.step(m, d), None

        data, _ = jax.lax.scan(physics_step, before.replace(ctrl=ctrl), None, self.n_frames)
        if not self._head_on_root:
            data = mjx.kinematics(m, data)  # positions of the new state, not the last substep

        head0, _ = self._head_and_root_rot(p, before)
        head, rot = self._head_and_root_rot(p, data)
        vx = (head[0] - head0[0]) / self.dt
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        finite = finite & jnp.isfinite(vx)
        up_z = (rot @ p.up_local)[2]
        fallen = head[2] < self.model.ground.fall_line(head[0], p.min_head_z, jnp)
        unhealthy = fallen | (up_z < self.min_up_z) | ~finite

        obs = self._obs(p, data)
        obs = jnp.where(finite & jnp.all(jnp.isfinite(obs)), obs, jnp.zeros_like(obs))
        speed = jnp.where(finite, vx, 0.0)
        reward = speed
        if self.alive_bonus:  # a Python constant: without it the program is unchanged
            reward = speed + jnp.where(unhealthy, 0.0, self.alive_bonus)
        if self.fall_penalty:  # Python constants, as the bonus
            reward = reward - jnp.where(unhealthy, self.fall_penalty, 0.0)
        done = unhealthy.astype(jnp.float32) if self.terminate else jnp.zeros(())
        metrics = dict(state.metrics)  # wrappers (brax's EvalWrapper) add their own keys
        metrics.update(
            head_vx=speed,
            head_z=jnp.where(finite, head[2], 0.0),
            nonfinite=(~finite).astype(jnp.float32),
        )
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics
        )

    # -- observation ----------------------------------------------------------------------

    def _head_and_root_rot(self, p: EnvParams, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
        """World position of the head site and the root's rotation (root frame -> world)."""
        if not self._head_on_root:
            return data.site_xpos[self._head], data.xmat[self._root]
        rot = quat_to_mat(data.qpos[3:7])
        return data.qpos[0:3] + rot @ p.head_offset, rot

    def _obs(self, p: EnvParams, data: mjx.Data) -> jax.Array:
        head, rot = self._head_and_root_rot(p, data)
        gravity_local = rot.T @ jnp.array([0.0, 0.0, -1.0])
        lin_vel_local = rot.T @ data.qvel[0:3]  # free joint: linear velocity in world frame
        ang_vel_local = data.qvel[3:6]  # free joint: angular velocity in the body frame
        parts = [
            data.qpos[2:3],
            gravity_local,
            lin_vel_local,
            ang_vel_local,
            data.qpos[FREE_QPOS:],
            data.qvel[FREE_QVEL:],
        ]
        if self.terrain_scan:
            parts.append(self._scan(p, data, head))
        if self.clock_hz:
            phase = 2 * jnp.pi * jnp.asarray(self.clock_hz, dtype=jnp.float32) * data.time
            parts += [jnp.sin(phase), jnp.cos(phase)]
        return jnp.concatenate(parts)

    def _scan(self, p: EnvParams, data: mjx.Data, head: jax.Array) -> jax.Array:
        """The terrain's height under each `terrain_scan` point, relative to the root."""
        xpos, xmat = self._scan_poses
        # The terrain is static: its geoms' poses are the model's, whatever `data` holds
        # (mjx.make_data's are zeros until a kinematics pass the step does not need).
        terrain = data.replace(geom_xpos=jnp.asarray(xpos), geom_xmat=jnp.asarray(xmat))
        root_z = data.qpos[2]
        down = jnp.array([0.0, 0.0, -1.0])

        def height(dx: jax.Array) -> jax.Array:
            start = jnp.stack([head[0] + dx, head[1], root_z + SCAN_TOP])
            dist, _ = mjx.ray(p.model, terrain, start, down, bodyexclude=self._robot_bodies)
            hit = (dist >= 0) & (dist <= SCAN_TOP + SCAN_DEPTH)
            return jnp.where(hit, SCAN_TOP - dist, -SCAN_DEPTH)

        return jax.vmap(height)(jnp.asarray(self.terrain_scan, dtype=jnp.float32))


def with_hfield_bound(params: list[EnvParams], bound: float | None = None) -> list[EnvParams]:
    """`params` with one value of MJX's `geom_rbound_hfield` (`bound` for every geom, or,
    by default, each geom's largest over `params`), so that designs of one topology
    stack into one pytree. It is a static numpy field: the radius around each geom
    within which MJX collides it with a heightfield's cells, read at trace time to size
    that sub-grid. A larger radius than a geom's own only adds cells that miss it (more
    work, the same contacts); designs without a heightfield never read it."""
    fields = [p.model._impl.geom_rbound_hfield for p in params]
    value = np.max(fields, axis=0) if bound is None else np.full_like(fields[0], bound)
    return [
        p._replace(model=p.model.replace(_impl=p.model._impl.replace(geom_rbound_hfield=value)))
        for p in params
    ]


def state_axes(state: State) -> State:
    """`vmap` axes for a batch of `LocomotionEnv` states: 0 everywhere, except the
    design's `EnvParams` in `info["env"]` (one copy for the batch: None)."""
    axes = jax.tree.map(lambda _: 0, state)
    if "env" in state.info:
        axes = axes.replace(info={**axes.info, "env": None})
    return axes


def vmap_env(env: LocomotionEnv):
    """(reset, step) over a batch of envs that share one design (`state_axes`):
    `reset(params, rngs)` (params: `env.params`, or that of another design of the same
    topology), `step(states, actions)`. Without `model_in_state` these are plain vmaps."""

    def step(states: State, actions: jax.Array) -> State:
        axes = state_axes(states)  # wrappers add their own info keys: take the batch's
        return jax.vmap(env.step, in_axes=(axes, 0), out_axes=axes)(states, actions)

    axes = state_axes(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))
    return jax.vmap(env.reset_with, in_axes=(None, 0), out_axes=axes), step


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix of a (w, x, y, z) quaternion, normalised first (as MuJoCo does)."""
    w, x, y, z = q / jnp.linalg.norm(q)
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _terrain_poses(m) -> tuple[tuple[np.ndarray, np.ndarray], tuple[int, ...]]:
    """((every geom's world position, orientation) in the rest pose, the robot's bodies):
    the world body's geoms (the terrain; the robot's root is free, so none of it is welded
    to the world) keep these poses; `mjx.ray` is told to skip the robot's bodies."""
    import mujoco  # native MuJoCo: one kinematics pass at construction

    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    xpos = np.asarray(d.geom_xpos, dtype=np.float32)
    xmat = np.asarray(d.geom_xmat, dtype=np.float32).reshape(-1, 3, 3)
    return (xpos, xmat), tuple(range(1, m.nbody))


def observation_size_for(
    model: LoadedModel, *, terrain_scan: Sequence[float] = (), clock_hz: Sequence[float] = ()
) -> int:
    """Observation length without building an env: 10 + 2 × hinges + the extras."""
    return 10 + 2 * model.n_hinges + len(terrain_scan) + 2 * len(clock_hz)
