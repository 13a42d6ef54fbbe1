"""Test designs: MJCF that follows the compiler's XML contract, for the simulation tests.

Until `robomorph.shared.compiler.mjcf.compile_links` exists, `fixture_xml` is a small stand-in
compiler that follows the contract exactly (z up, robot facing +x; root body `link0` with
`<freejoint name="root"/>`; bodies `link{i}`; hinges `joint{i}`; one actuator `act{i}`
per hinge, a `<motor ctrlrange="-1 1">` for torque joints and a velocity servo for wheel
joints; a site `head` at link0's centre of mass; terrain geoms `terrain_*`; robot geoms
`contype=1`, `conaffinity` 0 or 1; `timestep=0.005`). `design_xml` uses the real
compiler when it is importable and falls back to the fixture otherwise.

The geometry is RoboGrammar's (ROBOGRAMMAR.md §2.3-§2.5): y-up link frames, the robot
turned 180 degrees about y so the base segment leads, then rotated into z-up.
"""

from __future__ import annotations

import functools

import numpy as np

from robomorph.shared.grammar import (
    applicable_matches,
    apply_rule,
    build_links,
    initial_graph,
    load_grammar,
)
from robomorph.shared.grammar.robot import Link, link_frames

TERRAINS = ("flat", "frozen", "ridged", "beams")

SEQUENCES = {
    "flat": [0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1,
             3, 2, 12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3],
    "frozen": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3,
               9, 8],
    "ridged": [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8,
               9, 9, 8],
    # Two segments: front legs ending in wheels (rule 20, velocity servos), rear legs.
    "wheels": [0, 1, 7, 6, 13, 2, 16, 8, 20, 2, 16, 9, 5],
}  # fmt: skip

# A design-language text: one body segment with a leg pair of one long link. Its
# `make_long_limb_link` -> `make_normal_limb_link` twin differs only in a number (same
# topology); ending the leg in a wheel changes the topology.
ONE_LEG_PAIR = """1. make_robot robot => head, body1, tail
2. end_head head
3. end_tail tail
4. make_body_with_legs body1 => mount1, link1, limb1
5. end_limb limb1
6. make_long_limb_link link1
7. make_obtuse_lift_limb_joint mount1->link1
"""

# RoboGrammar world (x forward, y up, z lateral) after its 180-degree turn about y,
# expressed in MuJoCo's z-up world: (x, y, z) -> (-x, z, y).
_RG_TO_MJ = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


@functools.cache
def links_for(name: str) -> tuple[Link, ...]:
    grammar = load_grammar()
    graph = initial_graph(grammar)
    for i in SEQUENCES[name]:
        rule = grammar.rules[i]
        graph = apply_rule(grammar, rule, graph, applicable_matches(rule, graph)[0])
    return tuple(build_links(graph))


def design_xml(name: str, terrain: str, *, self_collisions: bool) -> str:
    """The real compiler's XML when it is available, else the contract fixture."""
    try:
        from robomorph.shared.compiler.mjcf import CompileOptions, compile_links
    except ImportError:
        return fixture_xml(links_for(name), terrain, self_collisions=self_collisions)
    return compile_links(
        list(links_for(name)), terrain, CompileOptions(self_collisions=self_collisions)
    )


def _quat(rot: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, rot.flatten())
    return q


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def terrain_xml(terrain: str) -> str:
    floor = '<geom name="terrain_floor" type="plane" size="0 0 0.1" contype="0" conaffinity="1" priority="1" friction="{mu} 0.005 0.0001"/>'
    if terrain == "flat":
        return floor.format(mu=0.45)
    if terrain == "frozen":
        return floor.format(mu=0.045)
    if terrain == "ridged":
        ridges = [
            f'<geom name="terrain_ridge{i}" type="capsule" size="0.1" '
            f'fromto="{x:.3f} -10 {h - 0.1:.3f} {x:.3f} 10 {h - 0.1:.3f}" '
            f'contype="0" conaffinity="1" priority="1" friction="0.45 0.005 0.0001"/>'
            for i, (x, h) in enumerate(
                zip([0.676, 1.540, 2.598, 3.724], [0.02, 0.04, 0.06, 0.08], strict=True)
            )
        ]
        return floor.format(mu=0.45) + "".join(ridges)
    if terrain == "beams":
        beams = [
            f'<geom name="terrain_beam{i}" type="capsule" size="0.03" '
            f'fromto="{x:.3f} -10 0.35 {x:.3f} 10 0.35" contype="0" conaffinity="1"/>'
            for i, x in enumerate([1.0, 2.0, 3.0])
        ]
        return floor.format(mu=0.45) + "".join(beams)
    raise ValueError(f"unknown terrain {terrain!r}; valid: {', '.join(TERRAINS)}")


def fixture_xml(
    links: tuple[Link, ...] | list[Link],
    terrain: str,
    *,
    self_collisions: bool,
    option: str = "",
) -> str:
    """MJCF for `links` on `terrain` following the XML contract (see module docstring)."""
    links = list(links)
    frames = link_frames(links)
    body_length = sum(lk.length for lk in links if abs(lk.radius - 0.045) < 1e-6)
    # World-frame extent of the rest pose, to put the lowest point on z=0 and the front at x=0.
    points = []
    for lk, (pos, rot) in zip(links, frames, strict=True):
        for s in (0.0, lk.length):
            p = _RG_TO_MJ @ (pos + rot @ np.array([s, 0.0, 0.0]))
            points.append((p, lk.radius))
    zmin = min(p[2] - r for p, r in points)
    xmax = max(p[0] + r for p, r in points)
    root_pos = np.array([-xmax, 0.0, -zmin + 0.002])
    conaff = 1 if self_collisions else 0

    children: dict[int, list[int]] = {}
    for lk in links:
        children.setdefault(lk.parent, []).append(lk.index)
    actuators: list[str] = []

    def body(i: int) -> str:
        lk = links[i]
        if lk.parent < 0:
            pos, quat = root_pos, _quat(_RG_TO_MJ)
            joint = '<freejoint name="root"/>'
        else:
            parent = links[lk.parent]
            pos = np.array([lk.joint_pos * parent.length, 0.0, 0.0])
            w, x, y, z = lk.joint_rot
            quat = np.array([w, -x, -y, -z])
            joint = ""
            if lk.joint_type == "hinge":
                joint = f'<joint name="joint{i}" type="hinge" axis="{_fmt(lk.joint_axis)}"/>'
                if lk.control_mode == "velocity":
                    actuators.append(
                        f'<velocity name="act{i}" joint="joint{i}" kv="0.05" ctrlrange="-1 1" gear="5"/>'
                    )
                else:
                    actuators.append(
                        f'<motor name="act{i}" joint="joint{i}" gear="{lk.torque:g}" ctrlrange="-1 1"/>'
                    )
        density = 0.45 / body_length if abs(lk.radius - 0.045) < 1e-6 else lk.density
        mass = max(lk.length * density, 1e-3)
        if lk.shape == "cylinder":
            geom = (
                f'<geom name="geom{i}" type="cylinder" size="{lk.radius:g} {lk.length / 2:g}" '
                f'pos="{lk.length / 2:g} 0 0" zaxis="1 0 0" mass="{mass:.6g}" '
                f'contype="1" conaffinity="{conaff}" friction="0.9 0.005 0.0001"/>'
            )
        else:
            geom = (
                f'<geom name="geom{i}" type="capsule" fromto="0 0 0 {lk.length:g} 0 0" '
                f'size="{lk.radius:g}" mass="{mass:.6g}" contype="1" conaffinity="{conaff}" '
                f'friction="0.9 0.005 0.0001"/>'
            )
        site = f'<site name="head" pos="{lk.length / 2:g} 0 0" size="0.01"/>' if i == 0 else ""
        inner = "".join(body(c) for c in children.get(i, []))
        return f'<body name="link{i}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">{joint}{geom}{site}{inner}</body>'

    tree = body(0)
    return f"""<mujoco model="fixture">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="2" ls_iterations="6" solver="Newton" {option}>
    <flag eulerdamp="disable"/>
  </option>
  <default><joint damping="0.05" armature="0.01"/></default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    {terrain_xml(terrain)}
    {tree}
  </worldbody>
  <actuator>{"".join(actuators)}</actuator>
</mujoco>"""
