"""The compiler's XML contract, checked once, and what every simulator path reads from it.

Contract (the compiler in `shared/compiler/` produces it): z up, robot facing +x; root
body `link0` with `<freejoint name="root"/>`; hinge joints `joint{i}`; one actuator per
hinge, `ctrlrange="-1 1"` (torque motors, velocity servos for wheels); a site `head` at the
front segment's centre of mass; terrain geoms `terrain_*`.

`load_model` turns an XML string into a `LoadedModel` (the native `MjModel` plus the
indices and rest-pose quantities the environment needs) or raises `SimulationError` with a
stable code (`load_mj_model` is the same compilation without the checks, for renderers).
`check_stability` is the cheap native pre-flight that catches models which
blow up before any XLA compilation is paid for. No JAX here: the native paths and the
pre-flight run without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robomorph.shared.compiler.terrains import CATCH_GEOM
from robomorph.shared.errors import SimulationError
from robomorph.shared.sim.config import HealthRule

HEAD_SITE = "head"
ROOT_JOINT = "root"
ROOT_BODY = "link0"


GROUND_STEP = 0.01  # m: the resolution of `Ground`'s profile along x


@dataclass(frozen=True)
class Ground:
    """The height of the ground a robot stands on, along the path (x): `tops[i]` at
    x = `x0` + i × `dx`, the ends held beyond the profile. One value: the same
    everywhere (a plane). Where the terrain has a catch floor (gap, stepped) the ground
    is its platforms' tops, and over a gap the lower of the two platforms beside it:
    the catch floor itself is where a fall lands."""

    x0: float
    dx: float
    tops: np.ndarray

    @classmethod
    def flat(cls, z: float = 0.0) -> Ground:
        tops = np.array([z], dtype=np.float32)
        tops.setflags(write=False)
        return cls(0.0, 1.0, tops)

    @property
    def constant(self) -> float | None:
        """The ground's one height where it is the same everywhere, else None."""
        return float(self.tops[0]) if len(self.tops) == 1 else None

    def index(self, x, xp=np):
        """The profile's index of positions `x` (`xp`: numpy, or jax.numpy in a program)."""
        i = xp.round((x - self.x0) / self.dx).astype(xp.int32)
        return xp.clip(i, 0, len(self.tops) - 1)

    def at(self, x: np.ndarray | float) -> np.ndarray:
        """The ground's height under positions `x` (numpy)."""
        return self.tops[self.index(np.asarray(x))]

    def fall_line(self, x, height, xp=np):
        """The head's z under which a robot whose head is at `x` has fallen: `height`
        above the ground there (`xp`: numpy, or jax.numpy in a program, which then holds
        the profile). On a plane at z = 0 that is `height` itself: the comparison, and a
        compiled program, are what they were before the ground was measured."""
        if self.constant is not None:
            return height if self.constant == 0.0 else height + self.constant
        return height + xp.asarray(self.tops)[self.index(x, xp)]

    def key(self) -> tuple:
        """Hashable: equal for equal profiles (a compiled program holds the profile)."""
        return (self.x0, self.dx, self.tops.tobytes())


@dataclass(frozen=True)
class LoadedModel:
    """A contract-checked model. Arrays are read-only copies; `mj_model` is not shared
    with MJX (brax/MJX loaders may edit an MjModel in place)."""

    xml: str
    mj_model: mujoco.MjModel
    head_site: int
    root_body: int
    head_z0: float  # head height in the rest pose (qpos0), above z = 0 (the start's ground)
    body_radius: float  # radius of the root body's collision capsule (0: none)
    up_local: np.ndarray  # world +z in the root frame at rest: "upright" for this design
    n_hinges: int
    ground: Ground  # the ground's height along x (`ground_of`)

    @property
    def nu(self) -> int:
        return int(self.mj_model.nu)

    def fresh_model(self, *, head_sensor: bool = False) -> mujoco.MjModel:
        """A new MjModel from the same XML (for code that edits or owns its model);
        `head_sensor` adds a `framepos` sensor on the head site (sensordata[0:3])."""
        return compile_xml(self.xml, head_sensor=head_sensor)


def compile_xml(xml: str, *, head_sensor: bool = False) -> mujoco.MjModel:
    """MuJoCo's compiler with `fusestatic`: welded (jointless) bodies are merged into their
    parent. The physics is the same; the kinematic tree is shallower, which MJX's
    per-depth-level scans (and XLA's compile time) pay for."""
    spec = mujoco.MjSpec.from_string(xml)
    spec.compiler.fusestatic = True
    if head_sensor:
        spec.add_sensor(
            name="robomorph_head_pos",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=HEAD_SITE,
        )
    return spec.compile()


def load_mj_model(xml: str) -> mujoco.MjModel:
    """The MjModel whose qpos a recorded `Trajectory` (`robomorph.shared.sim.result`) is in: the
    XML compiled exactly as `load_model` compiles it (`compile_xml`, fusestatic), without
    the contract checks. Renderers must load the evaluation XML with this, not with
    `MjModel.from_xml_string`: fusing welded bodies can change the body and joint order,
    so another loader's qpos layout is not guaranteed to match. Raises what MuJoCo's
    compiler raises (ValueError) for an XML it rejects."""
    return compile_xml(xml)


def load_model(xml: str) -> LoadedModel:
    """Compile `xml` with MuJoCo and check the XML contract.

    Raises SimulationError: `model_rejected` (MuJoCo cannot compile it) or
    `contract_violation` (no `head` site, no free root joint, an actuator outside
    ctrlrange -1..1, ...).
    """
    try:
        m = compile_xml(xml)
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise SimulationError(f"MuJoCo rejected the model: {e}", code="model_rejected") from e

    def violation(msg: str) -> SimulationError:
        return SimulationError(msg, code="contract_violation")

    head = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, HEAD_SITE)
    if head < 0:
        raise violation(f"no site named {HEAD_SITE!r} (the head link's centre of mass)")
    root_j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    if root_j < 0 or m.jnt_type[root_j] != mujoco.mjtJoint.mjJNT_FREE:
        raise violation(f"no free joint named {ROOT_JOINT!r} on the root body")
    if m.jnt_qposadr[root_j] != 0 or m.jnt_dofadr[root_j] != 0:
        raise violation("the root free joint must come first in qpos/qvel")
    others = [j for j in range(m.njnt) if j != root_j]
    bad = [j for j in others if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE]
    if bad:
        names = ", ".join(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or str(j) for j in bad)
        raise violation(f"only hinge joints may follow the root; found {names}")
    if m.nu == 0:
        raise violation("the model has no actuators")
    ranges = m.actuator_ctrlrange
    if not (np.all(m.actuator_ctrllimited == 1) and np.allclose(ranges, [-1.0, 1.0])):
        raise violation('every actuator needs ctrlrange="-1 1"')
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    root_body = int(m.jnt_bodyid[root_j])
    capsules = [
        g for g in range(m.ngeom)
        if m.geom_bodyid[g] == root_body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
    ]  # fmt: skip
    rot0 = d.xmat[root_body].reshape(3, 3)
    up_local = rot0.T @ np.array([0.0, 0.0, 1.0])
    up_local.setflags(write=False)
    return LoadedModel(
        xml=xml,
        mj_model=m,
        head_site=int(head),
        root_body=root_body,
        head_z0=float(d.site_xpos[head, 2]),
        body_radius=float(m.geom_size[capsules[0], 0]) if capsules else 0.0,
        up_local=up_local,
        n_hinges=len(others),
        ground=ground_of(m, d),
    )


def ground_of(m: mujoco.MjModel, d: mujoco.MjData) -> Ground:
    """The `Ground` of a model's terrain (the world body's geoms). Without a catch floor
    (`terrain_catch`) the ground is its upward plane (z = 0 for every terrain here; ridges
    and beams are obstacles on it). With one, the ground is the tops of the upward boxes
    over it (platforms, steps), on a `GROUND_STEP` grid; over a gap, the lower of the two
    tops beside it. On gap and stepped terrains platforms lie above and below the start's
    z = 0 (gap's last, from x = 9.8 m, at -0.085 m): a robot standing on one must not read
    as fallen, and one whose head sinks into a gap must."""
    planes, boxes, catch = [], [], False
    for g in np.flatnonzero(m.geom_bodyid == 0):
        if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) == CATCH_GEOM:
            catch = True
        elif d.geom_xmat[g].reshape(3, 3)[2, 2] > 0.999:  # upward-facing
            x, z = float(d.geom_xpos[g, 0]), float(d.geom_xpos[g, 2])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                planes.append(z)
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                half = float(m.geom_size[g, 0])
                boxes.append((x - half, x + half, z + float(m.geom_size[g, 2])))
    if not (catch and boxes):
        return Ground.flat(min(planes, default=0.0))
    x0 = min(b[0] for b in boxes)
    count = int(np.floor((max(b[1] for b in boxes) - x0) / GROUND_STEP + 1e-6)) + 1
    grid = x0 + GROUND_STEP * np.arange(count)
    tops = np.full(grid.shape, -np.inf)
    for lo, hi, top in boxes:
        covered = (grid >= lo - 1e-9) & (grid <= hi + 1e-9)
        tops[covered] = np.maximum(tops[covered], top)
    gap = np.isneginf(tops)
    if gap.any():  # the lower of the tops before and after each gap
        n = np.arange(len(tops))
        before = np.maximum.accumulate(np.where(gap, 0, n))
        after = np.minimum.accumulate(np.where(gap, len(tops) - 1, n)[::-1])[::-1]
        lower = np.fmin(np.where(gap[before], np.nan, tops[before]),
                        np.where(gap[after], np.nan, tops[after]))  # fmt: skip
        tops = np.where(gap, lower, tops)
    tops = tops.astype(np.float32)
    tops.setflags(write=False)
    return Ground(x0, GROUND_STEP, tops)


CONTACT_ALLOWANCE = 0.003  # m: soft contacts let a capsule sink ~1 mm; never "fallen"


def min_head_height(model: LoadedModel, ratio: float, rule: HealthRule = "height") -> float:
    """The head's height above the ground below which a rollout is over (unhealthy).

    "lift": below the height it has when the body lies on the floor (the body capsule's
    radius) plus `ratio` of its rest height above that: a legged design whose body sinks
    onto the ground has collapsed. The allowance keeps a design that rests on its body
    (no lift) from being "fallen" where it stands; it fails then only by flipping.
    "height": below `ratio` × the rest height (the old rule). For RoboGrammar's legged
    designs that is 0.012-0.039 m, under the body's 0.045 m radius, so on a plane it
    fired only through penetration and collapses were never counted.
    The height is above the ground under the head (`LoadedModel.ground`; on a plane
    z = 0, so there it is the head's z): the simulators compare the head's z with
    `ground.fall_line(head x, this)`. Before 2026-12-24 it was compared with z = 0, and on gap
    every robot that reached the last platform (top -0.085 m) read as fallen where it
    stood.
    """
    if rule == "height":
        return ratio * model.head_z0
    lift = max(0.0, model.head_z0 - model.body_radius)
    return model.body_radius - CONTACT_ALLOWANCE + ratio * lift


def check_stability(model: LoadedModel, *, steps: int = 400, seed: int = 0) -> None:
    """Native pre-flight: `steps` physics steps under random actions must stay finite.

    MuJoCo C resets diverging data on its own (mjWARN_BADQACC), so the warning counter is
    checked along with the state. Raises SimulationError `nan_state`.
    """
    m = model.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    for i in range(steps):
        if i % 10 == 0:
            d.ctrl[:] = rng.uniform(-1.0, 1.0, m.nu)
        mujoco.mj_step(m, d)
        diverged = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        if diverged or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise SimulationError(
                f"the simulation diverged (non-finite accelerations) after {i + 1} physics "
                f"steps of random actions; the model is numerically unstable",
                code="nan_state",
            )
