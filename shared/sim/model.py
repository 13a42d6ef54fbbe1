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
    ground_z: float = 0.0  # the terrain's lowest standing surface (`ground_height`)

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
        ground_z=ground_height(m, d),
    )


def ground_height(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    """The lowest surface of the terrain a robot stands on: the lowest top of the world
    body's upward-facing planes and boxes, the catch floor under gaps and steps
    (`terrain_catch`) left out; 0 where there is none. Ridges and beams (capsules) are
    obstacles above the ground. On gap and stepped terrains a platform lies below the
    start's z = 0 (gap's last, from x = 9.8 m, at -0.085 m), and a robot standing there
    must not read as fallen."""
    tops = []
    for g in np.flatnonzero(m.geom_bodyid == 0):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
        if name == CATCH_GEOM or d.geom_xmat[g].reshape(3, 3)[2, 2] < 0.999:  # not upward
            continue
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            tops.append(float(d.geom_xpos[g, 2]))
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            tops.append(float(d.geom_xpos[g, 2] + m.geom_size[g, 2]))
    return min(tops, default=0.0)


CONTACT_ALLOWANCE = 0.003  # m: soft contacts let a capsule sink ~1 mm; never "fallen"


def min_head_height(model: LoadedModel, ratio: float, rule: HealthRule = "height") -> float:
    """The head height below which a rollout is over (unhealthy).

    "lift": below the height it has when the body lies on the floor (the body capsule's
    radius) plus `ratio` of its rest height above that: a legged design whose body sinks
    onto the ground has collapsed. The allowance keeps a design that rests on its body
    (no lift) from being "fallen" where it stands; it fails then only by flipping.
    "height": below `ratio` × the rest height (the old rule). For RoboGrammar's legged
    designs that is 0.012-0.039 m, under the body's 0.045 m radius, so on a plane it
    fired only through penetration and collapses were never counted.
    Both are measured from the terrain's lowest standing surface (`LoadedModel.ground_z`,
    0 on a plane at z = 0): before 2026-12-24 they were measured from z = 0, and on gap
    every robot that reached the last platform (top -0.085 m) read as fallen where it
    stood.
    """
    if rule == "height":
        return model.ground_z + ratio * model.head_z0
    lift = max(0.0, model.head_z0 - model.body_radius)
    return model.ground_z + model.body_radius - CONTACT_ALLOWANCE + ratio * lift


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
