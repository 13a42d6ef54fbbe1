"""Terrains: every parameter in one place, seeded placement, MJCF worldbody geoms.

Each terrain is a frozen dataclass; `TERRAINS` maps a name to its default instance and
`get_terrain(name)` looks one up (an unknown name raises `UnknownTerrainError`, code
`unknown_terrain`, which is both a `NotFoundError` and a `CompileError`). A custom
variant is `dataclasses.replace(get_terrain("ridged"), count=5)`.

Frame: MuJoCo's, z up, the robot starts with its front-most point at x = 0 and walks
toward +x; y is lateral. The ground under the robot's start (x <= 0) is always flat at
z = 0. Random placement follows RoboGrammar (`numpy.random.RandomState(seed)`, one draw
per obstacle, in order), so a seed fixes the layout (ROBOGRAMMAR.md §3.2).

Contact conventions (MJX_BRAX.md §2.3-§2.5):

- every terrain geom is named `terrain_*`, has `contype="0" conaffinity="1"` (it collides
  with robot geoms, never with another terrain geom) and `priority="1"`, so the contact
  uses the terrain's friction instead of the element-wise max with the robot's;
- MJX-JAX has no real broadphase: every robot-geom x terrain-geom pair is computed every
  step. Obstacles are therefore few, long primitives: ridges and beams are horizontal
  capsules across the path (capsule-capsule is a cheap 1-contact primitive), side walls
  are planes, and only platforms, steps and slalom walls are boxes. Terrains with more
  than a plane declare `pairs_per_robot_geom` / `contacts_per_robot_geom`, from which the
  compiler sizes MJX's `max_geom_pairs` / `max_contact_points` numerics.

Parameters, beyond the paper's four terrains (flat, frozen, ridged, beams):

| terrain | geometry | friction |
|---|---|---|
| flat    | plane | 1.0 |
| frozen  | plane | 0.05 (RoboGrammar's effective 0.9 x 0.05 = 0.045) |
| ridged  | plane + 10 capsules r 0.1 along y, x = N(0.5, 0.1) + i, tops 0.02 (i+1) | 1.0 |
| beams   | plane + 8 capsules r 0.05 along y, x = N(1, 0.1) + i, clearance 0.40 - 0.02 i | 1.0 |
| gap     | 11 platforms (18 boxes: the first, from x = -3, and the 5 m last one tiled into <= 1 m boxes) between 10 gaps at N(0.5, 0.1) + i, widths 0.1..0.5, tops N(0, 0.01 i); catch plane at z = -1 | 1.0 |
| stepped | 17 steps (23 boxes, tiled likewise), edges at N(0.5, 0.1) + 0.5 i, tops a random walk N(0, min(0.015 i, 0.1)); catch plane at z = -1 | 1.0 |
| wall    | plane, side-wall planes at y = +-0.95, 8 slalom boxes (0.1 x 0.9 x 0.5 m) at x = N(1 + 1.5 i, 0.1), y = -+0.5 | 1.0 |
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from robomorph.shared.errors import CompileError, NotFoundError

Vec3 = tuple[float, float, float]

# Rolling/torsional friction of terrain geoms (used only with condim 4/6; kept at
# MuJoCo's defaults so the friction attribute is explicit and complete).
TORSIONAL_FRICTION = 0.005
ROLLING_FRICTION = 0.0001


# The catch floor under gaps and steps: landing on it is a fall, so it is not ground the
# robot stands on (`robomorph.shared.sim.model.ground_of`).
CATCH_GEOM = "terrain_catch"


class UnknownTerrainError(NotFoundError, CompileError):
    """A terrain name that is not in `TERRAINS` (code `unknown_terrain`)."""

    code = "unknown_terrain"


def fmt(x: float) -> str:
    """A float as MJCF text: deterministic, at most 9 decimals, no `-0`."""
    x = round(float(x), 9)
    if x == 0.0:
        return "0"
    s = format(x, ".12g")
    return s


def fmt_vec(values) -> str:
    return " ".join(fmt(v) for v in values)


@dataclass(frozen=True)
class TerrainGeom:
    """One static world geom (MuJoCo frame)."""

    name: str  # always starts with "terrain_"
    type: str  # "plane" | "box" | "capsule"
    size: tuple[float, ...]
    friction: float
    material: str
    pos: Vec3 | None = None
    quat: tuple[float, float, float, float] | None = None
    fromto: tuple[float, float, float, float, float, float] | None = None

    def element(self) -> ET.Element:
        attrs = {"name": self.name, "type": self.type}
        if self.fromto is not None:
            attrs["fromto"] = fmt_vec(self.fromto)
        if self.pos is not None:
            attrs["pos"] = fmt_vec(self.pos)
        if self.quat is not None:
            attrs["quat"] = fmt_vec(self.quat)
        attrs.update(
            size=fmt_vec(self.size),
            contype="0",
            conaffinity="1",
            condim="3",
            priority="1",
            friction=fmt_vec((self.friction, TORSIONAL_FRICTION, ROLLING_FRICTION)),
            material=self.material,
        )
        return ET.Element("geom", attrs)


def _check(cond: bool, terrain: str, message: str) -> None:
    if not cond:
        raise CompileError(f"terrain {terrain!r}: {message}", code="invalid_terrain")


@dataclass(frozen=True)
class Terrain:
    """Base of all terrains. Subclasses set `name` and implement `_geoms(rng)`."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    friction: float = 1.0
    # MJX pruning, per robot collision geom (None: the terrain is a plane, no pruning).
    pairs_per_robot_geom: ClassVar[int | None] = None
    contacts_per_robot_geom: ClassVar[int | None] = None

    def geoms(self, seed: int = 0) -> tuple[TerrainGeom, ...]:
        """The terrain's geoms for `seed` (deterministic)."""
        _check(
            math.isfinite(self.friction) and self.friction > 0, self.name, "friction must be > 0"
        )
        return tuple(self._geoms(np.random.RandomState(seed)))

    def elements(self, seed: int = 0) -> list[ET.Element]:
        """The terrain's `<geom>` elements for MJCF `<worldbody>`."""
        return [g.element() for g in self.geoms(seed)]

    def _geoms(self, rng: np.random.RandomState) -> list[TerrainGeom]:
        raise NotImplementedError

    def _floor(
        self,
        *,
        z: float = 0.0,
        name: str = "terrain_floor",
        half: float = 40.0,
        material: str = "floor",
    ) -> TerrainGeom:
        return TerrainGeom(name=name, type="plane", pos=(0.0, 0.0, z), size=(half, half / 4, 0.05),
                           friction=self.friction, material=material)  # fmt: skip


@dataclass(frozen=True)
class FlatTerrain(Terrain):
    name: ClassVar[str] = "flat"
    description: ClassVar[str] = "a featureless high-friction plane"
    friction: float = 1.0

    def _geoms(self, rng):
        return [self._floor()]


@dataclass(frozen=True)
class FrozenTerrain(Terrain):
    name: ClassVar[str] = "frozen"
    description: ClassVar[str] = "a low-friction (frozen lake) plane"
    friction: float = 0.05

    def _geoms(self, rng):
        return [self._floor(material="ice")]


@dataclass(frozen=True)
class RidgedTerrain(Terrain):
    """Ridges across the path: horizontal capsules along y, partly sunk into the floor.

    Ridge i's centre line is at x = N(first, jitter) + spacing * i and its top at
    min(height_step * (i + 1), 2 * radius) (RoboGrammar: 20 box bumps, tops 0.02 .. 0.40).
    """

    name: ClassVar[str] = "ridged"
    description: ClassVar[str] = "periodic ridges across the path, rising 2 cm per ridge"
    pairs_per_robot_geom: ClassVar[int | None] = 3
    contacts_per_robot_geom: ClassVar[int | None] = 4
    count: int = 10
    first: float = 0.5
    spacing: float = 1.0
    jitter: float = 0.1
    radius: float = 0.1
    height_step: float = 0.02
    half_width: float = 10.0

    def _geoms(self, rng):
        _check(self.count >= 0 and self.radius > 0 and self.half_width > 0, self.name, "bad size")
        geoms = [self._floor()]
        for i in range(self.count):
            x = rng.normal(self.first, self.jitter) + self.spacing * i
            top = min(self.height_step * (i + 1), 2.0 * self.radius)
            z = top - self.radius
            geoms.append(
                TerrainGeom(
                    name=f"terrain_ridge{i}",
                    type="capsule",
                    size=(self.radius,),
                    fromto=(x, -self.half_width, z, x, self.half_width, z),
                    friction=self.friction,
                    material="obstacle",
                )  # fmt: skip
            )
        return geoms


@dataclass(frozen=True)
class BeamsTerrain(Terrain):
    """Overhead beams across the path (horizontal capsules along y above the floor).

    Beam i's centre line is at x = N(first, jitter) + spacing * i; the free height under
    it is max(clearance - clearance_step * i, min_clearance): from 0.40 m down to 0.26 m,
    so tall or upright designs get stuck while low ones (a wheel-on-limb robot with 0.1 m
    wheels lying flat is about 0.2 m tall) pass.
    """

    name: ClassVar[str] = "beams"
    description: ClassVar[str] = "overhead beams that block tall designs"
    pairs_per_robot_geom: ClassVar[int | None] = 3
    contacts_per_robot_geom: ClassVar[int | None] = 4
    count: int = 8
    first: float = 1.0
    spacing: float = 1.0
    jitter: float = 0.1
    radius: float = 0.05
    clearance: float = 0.40
    clearance_step: float = 0.02
    min_clearance: float = 0.25
    half_width: float = 10.0

    def _geoms(self, rng):
        _check(self.count >= 0 and self.radius > 0 and self.half_width > 0, self.name, "bad size")
        _check(self.min_clearance > 0, self.name, "min_clearance must be > 0")
        geoms = [self._floor()]
        for i in range(self.count):
            x = rng.normal(self.first, self.jitter) + self.spacing * i
            free = max(self.clearance - self.clearance_step * i, self.min_clearance)
            z = free + self.radius
            geoms.append(
                TerrainGeom(
                    name=f"terrain_beam{i}",
                    type="capsule",
                    size=(self.radius,),
                    fromto=(x, -self.half_width, z, x, self.half_width, z),
                    friction=self.friction,
                    material="obstacle",
                )  # fmt: skip
            )
        return geoms


def _platforms(prefix: str, x0: float, x1: float, top: float, bottom: float, half_width: float,
               friction: float, max_length: float) -> list[TerrainGeom]:  # fmt: skip
    """Boxes covering [x0, x1] from `bottom` to `top`, each at most `max_length` long.

    Long platforms are tiled so every box of a terrain has about the same bounding
    radius (dominated by `half_width`): MJX's `max_geom_pairs` ranks pairs by bounding-
    sphere distance, which then orders boxes by their distance along the path. One long
    box would rank behind short ones far away, and a robot standing on it could lose its
    ground contacts.
    """
    n = max(1, math.ceil((x1 - x0) / max_length - 1e-9))
    step = (x1 - x0) / n
    boxes = []
    for k in range(n):
        a, b = x0 + k * step, x0 + (k + 1) * step
        name = f"{prefix}" if n == 1 else f"{prefix}_{k}"
        boxes.append(
            TerrainGeom(
                name=name,
                type="box",
                pos=((a + b) / 2, 0.0, (top + bottom) / 2),
                size=((b - a) / 2, half_width, (top - bottom) / 2),
                friction=friction,
                material="obstacle",
            )  # fmt: skip
        )
    return boxes


@dataclass(frozen=True)
class GapTerrain(Terrain):
    """Platforms separated by gaps that widen along the path, a catch floor below.

    Gap i is centred at N(first, jitter) + spacing * i with width linspace(min_width,
    max_width)[i]; platform 0 (under the robot, from `back`) has its top at z = 0,
    platform i >= 1 at N(0, height_jitter * i); the last one runs `run_out` metres past
    the last gap. Platforms are boxes reaching down to the catch plane, tiled to at most
    `max_box_length`.
    """

    name: ClassVar[str] = "gap"
    description: ClassVar[str] = "platforms separated by widening gaps"
    pairs_per_robot_geom: ClassVar[int | None] = 3
    contacts_per_robot_geom: ClassVar[int | None] = 4
    count: int = 10
    first: float = 0.5
    spacing: float = 1.0
    jitter: float = 0.1
    min_width: float = 0.1
    max_width: float = 0.5
    height_jitter: float = 0.01
    floor_z: float = -1.0
    back: float = -3.0  # platform 0 starts here (behind the robot)
    run_out: float = 5.0  # length of the last platform
    max_box_length: float = 1.0
    half_width: float = 5.0

    def _geoms(self, rng):
        _check(self.count >= 1 and self.half_width > 0 and self.max_box_length > 0,
               self.name, "bad size")  # fmt: skip
        centres = [
            rng.normal(self.first, self.jitter) + self.spacing * i for i in range(self.count)
        ]
        widths = np.linspace(self.min_width, self.max_width, self.count)
        tops = [0.0] + [rng.normal(0.0, self.height_jitter * i) for i in range(1, self.count + 1)]
        edges = [self.back]
        for c, w in zip(centres, widths, strict=True):
            edges += [c - w / 2, c + w / 2]
        edges.append(edges[-1] + self.run_out)
        geoms = []
        for i in range(self.count + 1):
            x0, x1 = edges[2 * i], edges[2 * i + 1]
            _check(x1 > x0 and tops[i] > self.floor_z, self.name, "gaps overlap; lower jitter")
            geoms += _platforms(f"terrain_platform{i}", x0, x1, tops[i], self.floor_z,
                                self.half_width, self.friction, self.max_box_length)  # fmt: skip
        geoms.append(self._floor(z=self.floor_z, name=CATCH_GEOM))
        return geoms


@dataclass(frozen=True)
class SteppedTerrain(Terrain):
    """Stairs: step edges at N(first, jitter) + spacing * i; the top after edge i changes
    by N(0, min(rise_step * i, max_rise)) (a random walk, up and down), starting at z = 0
    under the robot. Steps are boxes reaching down to a catch plane, tiled to at most
    `max_box_length`; the last step runs `run_out` metres."""

    name: ClassVar[str] = "stepped"
    description: ClassVar[str] = "stairs whose heights follow a random walk"
    pairs_per_robot_geom: ClassVar[int | None] = 3
    contacts_per_robot_geom: ClassVar[int | None] = 4
    count: int = 16  # step edges; count + 1 platforms
    first: float = 0.5
    spacing: float = 0.5
    jitter: float = 0.1
    rise_step: float = 0.015
    max_rise: float = 0.1
    floor_z: float = -1.0
    back: float = -3.0
    run_out: float = 4.0
    max_box_length: float = 1.0
    half_width: float = 5.0

    def _geoms(self, rng):
        _check(self.count >= 1 and self.half_width > 0 and self.max_box_length > 0,
               self.name, "bad size")  # fmt: skip
        edges = [rng.normal(self.first, self.jitter) + self.spacing * i for i in range(self.count)]
        tops = [0.0]
        for i in range(self.count):
            sigma = min(self.rise_step * i, self.max_rise)
            tops.append(tops[-1] + (rng.normal(0.0, sigma) if sigma > 0 else 0.0))
        xs = [self.back, *edges, edges[-1] + self.run_out]
        geoms = []
        for i in range(self.count + 1):
            x0, x1 = xs[i], xs[i + 1]
            _check(x1 > x0, self.name, "step edges out of order; lower jitter")
            top = max(tops[i], self.floor_z + 0.05)
            geoms += _platforms(f"terrain_step{i}", x0, x1, top, self.floor_z,
                                self.half_width, self.friction, self.max_box_length)  # fmt: skip
        geoms.append(self._floor(z=self.floor_z, name=CATCH_GEOM))
        return geoms


@dataclass(frozen=True)
class WallTerrain(Terrain):
    """A corridor (side walls as planes facing inward) with slalom walls: box i at
    x = N(first + spacing * i, jitter), blocking alternate halves of the corridor
    (RoboGrammar's NewWallTerrainTask sizes; its WallTerrainTask jitter)."""

    name: ClassVar[str] = "wall"
    description: ClassVar[str] = "a corridor with slalom walls"
    pairs_per_robot_geom: ClassVar[int | None] = 2
    contacts_per_robot_geom: ClassVar[int | None] = 4
    count: int = 8
    first: float = 1.0
    spacing: float = 1.5
    jitter: float = 0.1
    lateral_jitter: float = 0.05
    corridor_half_width: float = 0.95
    wall_half_thickness: float = 0.05
    wall_half_width: float = 0.45
    wall_height: float = 0.5

    def _geoms(self, rng):
        _check(self.corridor_half_width > 0 and self.wall_height > 0, self.name, "bad size")
        h = self.wall_height / 2
        s = math.sqrt(0.5)
        geoms = [self._floor()]
        # A plane's normal is its local z: rotate +-90 deg about x to face the corridor.
        for side, name, quat in (
            (1.0, "left", (s, s, 0.0, 0.0)),
            (-1.0, "right", (s, -s, 0.0, 0.0)),
        ):
            geoms.append(
                TerrainGeom(name=f"terrain_side_{name}", type="plane",
                            pos=(10.0, side * self.corridor_half_width, h), quat=quat,
                            size=(30.0, h, 0.05), friction=self.friction, material="wall")
            )  # fmt: skip
        for i in range(self.count):
            x = rng.normal(self.first + self.spacing * i, self.jitter)
            # RoboGrammar's lateral z = (i mod 2) - 0.5 is MuJoCo's y = -z.
            y = -rng.normal((i % 2) - 0.5, self.lateral_jitter)
            geoms.append(
                TerrainGeom(name=f"terrain_wall{i}", type="box", pos=(x, y, h),
                            size=(self.wall_half_thickness, self.wall_half_width, h),
                            friction=self.friction, material="obstacle")
            )  # fmt: skip
        return geoms


TERRAINS: Mapping[str, Terrain] = MappingProxyType(
    {
        t.name: t
        for t in (
            FlatTerrain(),
            FrozenTerrain(),
            RidgedTerrain(),
            BeamsTerrain(),
            GapTerrain(),
            SteppedTerrain(),
            WallTerrain(),
        )
    }
)

# The paper's four terrains (RoboMorph §Experiments); the others go beyond it.
PAPER_TERRAINS = ("flat", "frozen", "ridged", "beams")


def terrain_names() -> tuple[str, ...]:
    return tuple(TERRAINS)


def get_terrain(terrain: str | Terrain) -> Terrain:
    """A terrain by name (or a `Terrain` instance, returned as is)."""
    if isinstance(terrain, Terrain):
        return terrain
    if isinstance(terrain, str) and terrain in TERRAINS:
        return TERRAINS[terrain]
    raise UnknownTerrainError(f"unknown terrain {terrain!r}; valid terrains: {', '.join(TERRAINS)}")
