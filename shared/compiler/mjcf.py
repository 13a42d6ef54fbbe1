"""Links (RoboGrammar robots) to MuJoCo MJCF XML, for MuJoCo and MJX.

`compile_links(links, terrain, options) -> str` is pure and deterministic: the same
input gives byte-identical XML. It needs neither MuJoCo nor JAX (numpy and
xml.etree only). Names come only from the compiler, never from design text.

THE XML CONTRACT (the simulator is written against it)

- z up, `gravity="0 0 -9.81"`, the robot faces +x. RoboGrammar's frame (y up) is turned
  180 deg about its up axis (so the chain extends toward -x and the base link leads) and
  then made z-up: a RoboGrammar vector (x, y, z) becomes MuJoCo (-x, z, y). That rotation
  (`RG_TO_MJ`, quaternion `ROOT_QUAT` = (0, 0, 1/sqrt2, 1/sqrt2)) is the root body's
  orientation; inside the tree the bodies keep RoboGrammar's local frames: a link's long
  axis is its local +x, a child body sits at `pos = (joint_pos * parent.length, 0, 0)`
  with `quat = conj(joint_rot)` (the mirrored rotation), hinge axes are in the child frame.
- Root body `link0` with `<freejoint name="root"/>` (first in qpos/qvel). Link i is body
  `link{i}` (i in the breadth-first order of `build_links`) with collision geom `geom{i}`;
  a hinge link has `<joint name="joint{i}" type="hinge" axis=joint_axis>` at the body
  origin (the pivot); a `fixed` link has no joint (welded to its parent; brax's loader
  fuses such bodies into their parent). Joints are unlimited (RoboGrammar never uses its
  limits). MuJoCo numbers bodies, joints and dofs depth-first (XML order), which is not
  link order: look joints up by name (`jnt_qposadr`, `jnt_dofadr`).
- Capsule links: `<geom type="capsule" fromto="0 0 0 L 0 0" size="r">`. Masses follow
  RoboGrammar (§2.3): mass = length x density on `geom{i}` (`mass=`; a wheel's is on its
  `visual{i}`, see below), where every body link (radius 0.045) gets density
  `body_mass / total body length`, so the body weighs 0.45 kg whatever its number of
  segments; limb links keep 1 kg/m (0.1 or 0.15 kg); a wheel is 0.05 kg.
- Wheels (rule 20, a cylinder of length 0.05 and radius 0.1 spinning about its own
  axis): MJX-JAX cannot collide a cylinder with a box or a height field (`mjx.put_model`
  raises NotImplementedError), so the wheel's collision geom `geom{i}` is a SPHERE of the
  wheel's radius centred on the axle at the wheel's outer face (`pos="L 0 0"`). A sphere
  collides with every terrain primitive (plane, capsule, box, hfield) with one contact
  per pair, the cheapest possible, and rolls like the wheel (contact under the axle at
  the wheel radius) as long as the wheel stands upright. Centred on the outer face rather
  than the middle, it stays clear of the limb the wheel hangs from (the sphere is wider
  than the 5 cm disc: it reaches 0.1 m along the axle on either side of its centre), so
  no contact exclusions are needed with self-collisions on. The sphere is massless and in
  geom group 3 (hidden in renders); the visual-only cylinder `visual{i}` (`contype="0"
  conaffinity="0" group="1"`) shows the real wheel and carries its mass (true centre of
  mass and disc inertia).
- Actuators in link order, one per hinge, named `act{i}`, every one `ctrlrange="-1 1"`.
  Position-mode joints, by `CompileOptions.actuation`:
  `"position"` (the default; RoboGrammar's joints are position servos, ROBOGRAMMAR.md
  §2.6): a PD servo `<general joint="joint{i}" gainprm="kp*range" biastype="affine"
  biasprm="0 -kp -kv" forcerange="-torque torque"/>`, i.e. torque =
  clip(kp (range u - q) - kv qdot, +-torque): the control u in (-1, 1) is a target angle
  of u x `servo_range` rad from the rest pose (q = 0 is the rest pose), tracked with the
  force capped at the joint's torque. `"torque"` (the paper's text): `<motor
  joint="joint{i}" gear="{torque}"/>`, the control a share of the joint's torque.
  Velocity-mode joints (wheels), either way: a velocity servo `<general joint="joint{i}"
  ctrlrange="-1 1" gainprm="wheel_speed*kv" biastype="affine" biasprm="0 0 -kv"
  forcerange="-torque torque"/>`, i.e. torque = clip(kv (wheel_speed u - qvel), +-torque):
  target velocity 5 u rad/s like RoboGrammar, force limited to the joint's torque.
- A site `head` at the centre of mass of the base link `link0` (the front body segment).
- Placement: the rest-pose extents of all collision geoms (numpy forward kinematics) put
  the lowest point at z = `clearance` (1 mm) and the front-most point at x = 0, y = 0 is
  RoboGrammar's (no lateral shift).
- Robot geoms: `contype="1" conaffinity="0"` with self-collisions off, `conaffinity="1"`
  with them on (MuJoCo's filters then skip same-body, welded and parent-child pairs,
  close to Bullet's). Terrain geoms: `terrain_*`, `contype="0" conaffinity="1"
  priority="1"` with the terrain's friction (see `terrains.py`).
- `<option timestep="0.005" solver="Newton" iterations="1" ls_iterations="4">` with
  `<flag eulerdamp="disable"/>` (brax's Ant on MJX). Every hinge has `armature` and every
  torque joint `damping` (defaults below, chosen so that the lightest links, e.g. a limb
  link rolling about its own axis with ~3e-5 kg m^2, stay stable at dt = 5 ms under
  bang-bang torques); wheel joints get no damping, their servo's kv damps them.
- Terrains with more than a plane get `<custom><numeric name="max_contact_points">` and
  `<numeric name="max_geom_pairs">` sized from the robot's collision-geom count n
  (4 n contacts, 2-3 n pairs; MJX pruning, MuJoCo C ignores them; on the stepped terrain
  it made a 17-geom design 7x faster on CPU, 846 -> 6001 steps/s, losing no penetrating
  contact in a sweep along every obstacle terrain). With self-collisions on they are left out: the
  bounding-sphere ranking of `max_geom_pairs` puts long terrain geoms first and would
  drop robot-robot pairs.
- For pictures and videos: a checker floor, a skybox, a light, and a camera `track`
  (`mode="trackcom"`) on link0 looking at the robot from its right side (-y).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robomorph.shared.compiler.terrains import Terrain, fmt, fmt_vec, get_terrain
from robomorph.shared.errors import CompileError
from robomorph.shared.grammar.robot import Link, conjugate, link_frames

# RoboGrammar local (x along the base, y up, z lateral), turned 180 deg about y, in z-up.
RG_TO_MJ = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
ROOT_QUAT = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))  # the same rotation, (w, x, y, z)

BODY_LINK_RADIUS = 0.045  # RoboGrammar marks body links by their radius (§2.3)
ACTUATIONS = ("position", "torque")  # CompileOptions.actuation; SimConfig.actuation

# Camera "track": offset from link0's pivot and viewing direction, in the world frame.
_CAMERA_OFFSET = np.array([0.3, -1.5, 0.55])
_CAMERA_TARGET = np.array([-0.3, 0.0, 0.05])


@dataclass(frozen=True)
class CompileOptions:
    """How a design is turned into MJCF. Defaults are the training configuration."""

    self_collisions: bool = False
    timestep: float = 0.005
    solver: str = "Newton"
    iterations: int = 1
    ls_iterations: int = 4
    cone: str = "pyramidal"
    joint_damping: float = 0.05  # N m s / rad
    joint_armature: float = 0.005  # kg m^2, added to every hinge
    wheel_kv: float = 0.1  # velocity-servo gain, N m s / rad
    wheel_speed: float = 5.0  # target wheel velocity per unit control, rad/s (RoboGrammar)
    body_mass: float = 0.45  # total mass of the body links, kg (RoboGrammar §2.3)
    terrain_seed: int = 0
    clearance: float = 1e-3  # gap between the lowest point and the ground at rest, m
    # How position-mode (non-wheel) joints are driven: "position" servos or "torque"
    # motors (module docstring, "Actuators"). Servo gains: kp 5 N m/rad saturates the
    # 1 N m of a normal joint 0.2 rad from its target, so the range (+-1 rad) is reached
    # only against no load, and kv 0.2 N m s/rad damps a limb swing within ~0.1 s. Under
    # Euler the damping term is explicit: it stays stable while kv dt / I < 1, with I at
    # least the armature (0.2 x 0.005 / 0.005 = 0.2 here); __post_init__ refuses gains
    # past that bound. Measured choices: docs/results.md, "Joint actuation".
    actuation: str = "position"
    servo_kp: float = 5.0  # N m / rad
    servo_kv: float = 0.2  # N m s / rad
    servo_range: float = 1.0  # rad: the target for u = +-1, from the rest pose

    def __post_init__(self) -> None:
        def bad(msg: str) -> CompileError:
            return CompileError(f"invalid compile option: {msg}", code="invalid_option")

        if not isinstance(self.self_collisions, bool):
            raise bad(f"self_collisions must be a bool, got {self.self_collisions!r}")
        positive = ("timestep", "wheel_kv", "wheel_speed", "body_mass", "servo_kp", "servo_range")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise bad(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("joint_damping", "joint_armature", "clearance", "servo_kv"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise bad(f"{name} must be a finite number >= 0, got {v!r}")
        for name in ("iterations", "ls_iterations"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise bad(f"{name} must be an integer >= 1, got {v!r}")
        if self.solver not in ("Newton", "CG", "PGS"):
            raise bad(f"solver must be Newton, CG or PGS, got {self.solver!r}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise bad(f"cone must be pyramidal or elliptic, got {self.cone!r}")
        if self.actuation not in ACTUATIONS:
            raise bad(f"actuation must be one of {', '.join(ACTUATIONS)}, got {self.actuation!r}")
        kv = self.servo_kv
        if self.actuation == "position" and kv * self.timestep >= self.joint_armature:
            raise bad(
                f"servo_kv {kv:g} is unstable under the explicit Euler integrator with "
                f"timestep {self.timestep:g} and joint_armature {self.joint_armature:g}: it "
                f"needs servo_kv x timestep < joint_armature (kv < "
                f"{self.joint_armature / self.timestep:g})"
            )
        if not isinstance(self.terrain_seed, int) or isinstance(self.terrain_seed, bool):
            raise bad(f"terrain_seed must be an integer, got {self.terrain_seed!r}")
        if not 0 <= self.terrain_seed < 2**32:
            raise bad(f"terrain_seed must be in [0, 2**32), got {self.terrain_seed}")


@dataclass(frozen=True)
class CollisionShape:
    """A link's collision primitive in the link frame (sphere: from == to)."""

    type: str  # "capsule" | "sphere"
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float


def is_body_link(link: Link) -> bool:
    return abs(link.radius - BODY_LINK_RADIUS) < 1e-6


def link_masses(links: Sequence[Link], body_mass: float = 0.45) -> list[float]:
    """Mass of every link: length x density, body links normalized to `body_mass`."""
    body_length = sum(lk.length for lk in links if is_body_link(lk))
    masses = []
    for lk in links:
        density = body_mass / body_length if is_body_link(lk) else lk.density
        masses.append(lk.length * density)
    return masses


def collision_shape(link: Link) -> CollisionShape:
    """The collision primitive standing in for a link (see the module docstring)."""
    length, r = link.length, link.radius
    if link.shape == "cylinder" and length <= 2 * r:  # a disc (wheel): sphere on the axle,
        c = (length, 0.0, 0.0)  # centred on the outer face, clear of the limb behind it
        return CollisionShape("sphere", c, c, r)
    return CollisionShape("capsule", (0.0, 0.0, 0.0), (length, 0.0, 0.0), r)


def _validate(links: Sequence[Link]) -> None:
    if not links:
        raise CompileError("the design has no links", code="empty_design")
    for i, lk in enumerate(links):
        where = f"link {i} ({lk.node!r})"
        if not isinstance(lk, Link):
            raise CompileError(f"link {i} is not a Link", code="invalid_link")
        if lk.index != i:
            raise CompileError(f"{where} has index {lk.index}", code="invalid_link")
        if i == 0:
            if lk.parent != -1:
                raise CompileError("link 0 must be the base (parent -1)", code="invalid_link")
        elif not 0 <= lk.parent < i:
            raise CompileError(
                f"{where} has parent {lk.parent}; parents must come first", code="invalid_link"
            )
        if lk.shape not in ("capsule", "cylinder"):
            raise CompileError(
                f"{where} has no shape ({lk.shape!r}): the design still has a nonterminal "
                f"node", code="incomplete_design",
            )  # fmt: skip
        if i > 0 and lk.joint_type not in ("hinge", "fixed"):
            raise CompileError(
                f"{where} has joint type {lk.joint_type!r}: the design still has a "
                f"nonterminal edge (valid: hinge, fixed)", code="incomplete_design",
            )  # fmt: skip
        numbers = (lk.length, lk.radius, lk.density, lk.friction, lk.torque, lk.joint_pos,
                   *lk.joint_rot, *lk.joint_axis)  # fmt: skip
        if not all(isinstance(x, int | float) and math.isfinite(x) for x in numbers):
            raise CompileError(f"{where} has a non-finite number", code="invalid_link")
        if lk.length <= 0 or lk.radius <= 0 or lk.density <= 0:
            raise CompileError(f"{where} needs length, radius and density > 0", code="invalid_link")
        if lk.friction <= 0:
            raise CompileError(f"{where} needs friction > 0", code="invalid_link")
        if i > 0 and lk.joint_type == "hinge":
            if math.sqrt(sum(a * a for a in lk.joint_axis)) < 1e-9:
                raise CompileError(f"{where} has a zero hinge axis", code="invalid_link")
            if lk.torque <= 0:
                raise CompileError(f"{where} needs torque > 0", code="invalid_link")
            if lk.control_mode not in ("position", "velocity"):
                raise CompileError(
                    f"{where} has control mode {lk.control_mode!r} (valid: position, "
                    f"velocity)", code="invalid_link",
                )  # fmt: skip
        if i > 0 and math.sqrt(sum(q * q for q in lk.joint_rot)) < 1e-9:
            raise CompileError(f"{where} has a zero joint rotation", code="invalid_link")
    if sum(lk.length for lk in links if is_body_link(lk)) <= 0:
        raise CompileError("the design has no body link (radius 0.045)", code="invalid_link")


def rest_extents(links: Sequence[Link]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo, hi) of all collision geoms in the rest pose, in the
    MuJoCo world frame, with link0's pivot at the origin."""
    frames = link_frames(list(links))
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for lk, (pos, rot) in zip(links, frames, strict=True):
        shape = collision_shape(lk)
        for p in (shape.start, shape.end):
            w = RG_TO_MJ @ (pos + rot @ np.array(p))
            lo = np.minimum(lo, w - shape.radius)
            hi = np.maximum(hi, w + shape.radius)
    return lo, hi


def root_position(links: Sequence[Link], clearance: float = 1e-3) -> np.ndarray:
    """Where link0's pivot goes: lowest point at z = clearance, front-most at x = 0."""
    lo, hi = rest_extents(links)
    return np.array([-hi[0], 0.0, -lo[2] + clearance])


def _normalized(q: Sequence[float]) -> tuple[float, ...]:
    n = math.sqrt(sum(x * x for x in q))
    return tuple(x / n for x in q)


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, attrs)


def _camera_axes() -> tuple[np.ndarray, np.ndarray]:
    look = _CAMERA_TARGET - _CAMERA_OFFSET
    zc = -look / np.linalg.norm(look)
    xc = np.cross(np.array([0.0, 0.0, 1.0]), zc)
    xc /= np.linalg.norm(xc)
    return xc, np.cross(zc, xc)


def _assets(root: ET.Element) -> None:
    visual = _sub(root, "visual")
    _sub(visual, "global", offwidth="1920", offheight="1080", azimuth="120", elevation="-20")
    _sub(visual, "quality", shadowsize="2048")
    _sub(visual, "headlight", ambient="0.3 0.3 0.3", diffuse="0.5 0.5 0.5", specular="0 0 0")
    asset = _sub(root, "asset")
    _sub(asset, "texture", name="skybox", type="skybox", builtin="gradient",
         rgb1="0.4 0.6 0.8", rgb2="0 0 0", width="256", height="256")  # fmt: skip
    _sub(asset, "texture", name="checker", type="2d", builtin="checker", mark="edge",
         rgb1="0.2 0.3 0.4", rgb2="0.1 0.2 0.3", markrgb="0.8 0.8 0.8",
         width="300", height="300")  # fmt: skip
    _sub(asset, "texture", name="ice_checker", type="2d", builtin="checker", mark="edge",
         rgb1="0.75 0.85 0.95", rgb2="0.65 0.78 0.9", markrgb="1 1 1",
         width="300", height="300")  # fmt: skip
    _sub(asset, "material", name="floor", texture="checker", texrepeat="1 1",
         texuniform="true", reflectance="0.2")  # fmt: skip
    _sub(asset, "material", name="ice", texture="ice_checker", texrepeat="1 1",
         texuniform="true", reflectance="0.4")  # fmt: skip
    _sub(asset, "material", name="obstacle", rgba="0.55 0.45 0.35 1")
    _sub(asset, "material", name="wall", rgba="0.6 0.6 0.65 0.5")
    _sub(asset, "material", name="body", rgba="0.45 0.5 0.55 1")
    _sub(asset, "material", name="limb", rgba="0.9 0.55 0.3 1")
    _sub(asset, "material", name="wheel", rgba="0.15 0.15 0.15 1")
    _sub(asset, "material", name="collider", rgba="0.9 0.2 0.2 0.3")


def compile_links(
    links: Sequence[Link], terrain: str | Terrain = "flat", options: CompileOptions | None = None
) -> str:
    """MJCF XML for `links` (from `robomorph.shared.grammar.build_links`) on `terrain`.

    Raises CompileError: `empty_design`, `incomplete_design` (a nonterminal node or edge
    is left), `invalid_link`, `invalid_option`, `unknown_terrain`, `invalid_terrain`.
    """
    opts = options if options is not None else CompileOptions()
    if not isinstance(opts, CompileOptions):
        raise CompileError("options must be a CompileOptions", code="invalid_option")
    terr = get_terrain(terrain)
    links = list(links)
    _validate(links)
    masses = link_masses(links, opts.body_mass)
    children: dict[int, list[int]] = {}
    for lk in links:
        children.setdefault(lk.parent, []).append(lk.index)
    conaffinity = "1" if opts.self_collisions else "0"

    root = ET.Element("mujoco", model="robomorph")
    _sub(root, "compiler", angle="radian", autolimits="true")
    option = _sub(root, "option", timestep=fmt(opts.timestep), gravity="0 0 -9.81",
                  integrator="Euler", solver=opts.solver, iterations=str(opts.iterations),
                  ls_iterations=str(opts.ls_iterations), cone=opts.cone)  # fmt: skip
    _sub(option, "flag", eulerdamp="disable")

    n_geoms = len(links)
    if not opts.self_collisions and terr.pairs_per_robot_geom is not None:
        custom = _sub(root, "custom")
        _sub(custom, "numeric", name="max_contact_points",
             data=str(terr.contacts_per_robot_geom * n_geoms))  # fmt: skip
        _sub(custom, "numeric", name="max_geom_pairs",
             data=str(terr.pairs_per_robot_geom * n_geoms))  # fmt: skip
    _assets(root)

    world = _sub(root, "worldbody")
    _sub(world, "light", name="sun", directional="true", pos="0 0 5", dir="-0.3 0.3 -1",
         diffuse="0.7 0.7 0.7", specular="0.1 0.1 0.1", castshadow="true")  # fmt: skip
    for el in terr.elements(opts.terrain_seed):
        world.append(el)

    root_pos = root_position(links, opts.clearance)

    def add_body(parent_el: ET.Element, i: int) -> None:
        lk = links[i]
        if i == 0:
            body = _sub(parent_el, "body", name="link0", pos=fmt_vec(root_pos),
                        quat=fmt_vec(ROOT_QUAT))  # fmt: skip
            _sub(body, "freejoint", name="root")
        else:
            parent = links[lk.parent]
            body = _sub(parent_el, "body", name=f"link{i}",
                        pos=fmt_vec((lk.joint_pos * parent.length, 0.0, 0.0)),
                        quat=fmt_vec(_normalized(conjugate(lk.joint_rot))))  # fmt: skip
            if lk.joint_type == "hinge":
                axis = np.array(lk.joint_axis, dtype=float)
                axis /= np.linalg.norm(axis)
                # A velocity servo damps its joint itself (kv); extra joint damping
                # would make it settle below its target velocity.
                damping = 0.0 if lk.control_mode == "velocity" else opts.joint_damping
                _sub(body, "joint", name=f"joint{i}", type="hinge", pos="0 0 0",
                     axis=fmt_vec(axis), damping=fmt(damping),
                     armature=fmt(opts.joint_armature))  # fmt: skip
        shape = collision_shape(lk)
        material = "body" if is_body_link(lk) else "limb"
        friction = fmt_vec((lk.friction, 0.005, 0.0001))
        wheel = lk.shape == "cylinder"
        common = dict(contype="1", conaffinity=conaffinity, condim="3", friction=friction,
                      mass="0" if wheel else fmt(masses[i]))  # fmt: skip
        if shape.type == "capsule":
            _sub(body, "geom", name=f"geom{i}", type="capsule",
                 fromto=fmt_vec((*shape.start, *shape.end)), size=fmt(shape.radius),
                 material=material, **common)  # fmt: skip
        else:
            _sub(body, "geom", name=f"geom{i}", type="sphere", pos=fmt_vec(shape.start),
                 size=fmt(shape.radius), group="3", material="collider", **common)  # fmt: skip
        if wheel:
            _sub(body, "geom", name=f"visual{i}", type="cylinder",
                 fromto=fmt_vec((0.0, 0.0, 0.0, lk.length, 0.0, 0.0)), size=fmt(lk.radius),
                 contype="0", conaffinity="0", group="1", mass=fmt(masses[i]),
                 material="wheel")  # fmt: skip
        if i == 0:
            _sub(body, "site", name="head", pos=fmt_vec((lk.length / 2, 0.0, 0.0)),
                 size="0.01", group="3")  # fmt: skip
            # trackcom keeps the world-frame offset to the subtree COM; pos/xyaxes are
            # given in link0's frame, hence the transpose of the root rotation.
            xc, yc = _camera_axes()
            _sub(body, "camera", name="track", mode="trackcom",
                 pos=fmt_vec(RG_TO_MJ.T @ _CAMERA_OFFSET),
                 xyaxes=fmt_vec((*(RG_TO_MJ.T @ xc), *(RG_TO_MJ.T @ yc))))  # fmt: skip
        for c in children.get(i, []):
            add_body(body, c)

    add_body(world, 0)

    # Actuators in link order (MuJoCo numbers joints depth-first, actuators as listed).
    hinges = [lk for lk in links if lk.index > 0 and lk.joint_type == "hinge"]
    if hinges:
        act = _sub(root, "actuator")
        act.extend(_actuator(lk, opts) for lk in hinges)

    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def _servo(lk: Link, gain: float, kp: float, kv: float) -> ET.Element:
    """torque = clip(gain u - kp q - kv qdot, +-the joint's torque): a wheel's velocity
    servo (kp 0) or a joint's position servo."""
    i = lk.index
    return ET.Element("general", {
        "name": f"act{i}", "joint": f"joint{i}", "ctrllimited": "true", "ctrlrange": "-1 1",
        "forcelimited": "true", "forcerange": fmt_vec((-lk.torque, lk.torque)),
        "gaintype": "fixed", "gainprm": fmt(gain),
        "biastype": "affine", "biasprm": fmt_vec((0.0, -kp, -kv)),
    })  # fmt: skip


def _actuator(lk: Link, opts: CompileOptions) -> ET.Element:
    i = lk.index
    if lk.control_mode == "velocity":
        return _servo(lk, opts.wheel_speed * opts.wheel_kv, 0.0, opts.wheel_kv)
    if opts.actuation == "position":
        return _servo(lk, opts.servo_kp * opts.servo_range, opts.servo_kp, opts.servo_kv)
    return ET.Element("motor", {
        "name": f"act{i}", "joint": f"joint{i}", "gear": fmt(lk.torque),
        "ctrllimited": "true", "ctrlrange": "-1 1",
    })  # fmt: skip
