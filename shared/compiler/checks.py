"""MuJoCo-backed checks of compiled designs (imports `mujoco` on call, never JAX).

`load_model(xml)` compiles XML into an `MjModel` or raises CompileError
`mujoco_rejected`. `rest_self_contacts(links)` lists the link pairs that interpenetrate
in the rest pose, after MuJoCo's filters (same body, welded, parent-child): RoboGrammar
rejects such designs before simulating them (§2.4), and with self-collisions on they
start with large contact forces. By default wheels are checked with their real cylinder
(RoboGrammar's validity); `wheels="sphere"` checks the collision spheres the compiled
model simulates instead.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence

from robomorph.shared.compiler.mjcf import CompileOptions, compile_links
from robomorph.shared.errors import CompileError
from robomorph.shared.grammar.robot import Link


def load_model(xml: str):
    """`mujoco.MjModel.from_xml_string(xml)`, raising CompileError `mujoco_rejected`."""
    import mujoco

    try:
        return mujoco.MjModel.from_xml_string(xml)
    except Exception as e:  # MuJoCo raises ValueError with the parser's message
        raise CompileError(f"MuJoCo rejected the model: {e}", code="mujoco_rejected") from e


def rest_self_contacts(
    links: Sequence[Link], *, wheels: str = "cylinder", tolerance: float = 1e-4
) -> list[tuple[int, int, float]]:
    """(link a, link b, penetration depth in m) for every pair of links whose collision
    geoms overlap by more than `tolerance` in the rest pose, a < b, sorted.

    `wheels`: "cylinder" (the real wheel shape; native MuJoCo collides cylinders with
    everything) or "sphere" (the compiled model's MJX-compatible collider).
    """
    import mujoco

    if wheels not in ("cylinder", "sphere"):
        raise ValueError(f"wheels must be 'cylinder' or 'sphere', got {wheels!r}")
    xml = compile_links(links, "flat", CompileOptions(self_collisions=True))
    if wheels == "cylinder":
        root = ET.fromstring(xml)
        for body in root.iter("body"):
            geoms = {g.get("name"): g for g in body.findall("geom")}
            for name, visual in geoms.items():
                if name.startswith("visual"):
                    collider = geoms["geom" + name[len("visual") :]]
                    keep = {
                        k: collider.get(k) for k in ("name", "contype", "conaffinity", "condim")
                    }
                    collider.attrib.clear()
                    collider.attrib.update(keep, type="cylinder", fromto=visual.get("fromto"),
                                           size=visual.get("size"), mass="0")  # fmt: skip
        xml = ET.tostring(root, encoding="unicode")
    model = load_model(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    found: dict[tuple[int, int], float] = {}
    for c in data.contact[: data.ncon]:
        names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in (c.geom1, c.geom2)
        ]
        if not all(n.startswith("geom") for n in names) or c.dist >= -tolerance:
            continue
        a, b = sorted(int(n[len("geom") :]) for n in names)
        found[(a, b)] = max(found.get((a, b), 0.0), -float(c.dist))
    return [(a, b, depth) for (a, b), depth in sorted(found.items())]
