"""From a complete graph to a list of links: RoboGrammar's buildRobot (§2.2) and the
rest-pose geometry of §2.5.

The graph is a DAG: a mirrored limb pair is one chain of nodes reached by two parallel
edges, the second with `mirror=true`. A breadth-first walk unfolds it into a tree, one
link per path, XOR-ing the mirror flag along the path; a mirrored link's joint rotation
(w, x, y, z) becomes (w, -x, -y, z) and its joint axis's z is negated.

Frames (RoboGrammar's, y up): a link's long axis is its local +x; a child's pivot sits
at `offset * parent.length` along the parent's x from the parent's pivot; the child's
frame relative to its parent is the conjugate of the joint rotation; hinge axes are in
the child's frame.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from robomorph.shared.grammar.rewrite import Graph

Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class Link:
    index: int
    parent: int  # -1 for the base link
    node: str  # design-language name of the node it came from
    label: str
    joint_type: str  # "free" for the base, else "fixed" or "hinge"
    joint_pos: float
    joint_rot: Quat  # (w, x, y, z), mirror applied
    joint_axis: tuple[float, float, float]  # mirror applied
    shape: str
    length: float
    radius: float
    density: float
    friction: float
    kp: float
    kd: float
    torque: float
    control_mode: str
    mirror: bool

    @property
    def actuated(self) -> bool:
        return self.joint_type == "hinge"


def axis_angle_quat(axis_angle: tuple[float, float, float, float] | None) -> Quat:
    if axis_angle is None:
        return (1.0, 0.0, 0.0, 0.0)
    x, y, z, deg = axis_angle
    norm = math.sqrt(x * x + y * y + z * z)
    half = math.radians(deg) / 2.0
    s = math.sin(half) / norm
    return (math.cos(half), x * s, y * s, z * s)


def find_root(graph: Graph) -> int:
    """The node with `base=true`, else follow incoming edges back from node 0."""
    for i, n in enumerate(graph.nodes):
        if n.attrs.base:
            return i
    root = 0
    for _ in range(len(graph.edges)):
        parent = next((e.tail for e in graph.edges if e.head == root), None)
        if parent is None:
            break
        root = parent
    return root


def build_links(graph: Graph) -> list[Link]:
    """Unfold a complete graph into links in RoboGrammar's breadth-first order."""
    links: list[Link] = []
    queue: deque[tuple[int, int, object, bool]] = deque([(find_root(graph), -1, None, False)])
    while queue:
        node_i, parent, edge, mirror = queue.popleft()
        node = graph.nodes[node_i]
        if edge is None:
            joint = dict(
                joint_type="free", joint_pos=0.0, joint_rot=(1.0, 0.0, 0.0, 0.0),
                joint_axis=(0.0, 0.0, 0.0), kp=0.0, kd=0.0, torque=1.0,
                control_mode="position",
            )  # fmt: skip
        else:
            a = edge.attrs
            w, x, y, z = axis_angle_quat(a.axis_angle)
            ax, ay, az = a.joint_axis
            if mirror:
                x, y, az = -x, -y, -az
            joint = dict(
                joint_type=a.type or "none", joint_pos=a.offset, joint_rot=(w, x, y, z),
                joint_axis=(ax, ay, az), kp=a.kp, kd=a.kd, torque=a.torque,
                control_mode=a.control_mode,
            )  # fmt: skip
        index = len(links)
        n = node.attrs
        links.append(
            Link(
                index=index,
                parent=parent,
                node=node.name,
                label=n.label,
                shape=n.shape or "none",
                length=n.length,
                radius=n.radius,
                density=n.density,
                friction=n.friction,
                mirror=mirror,
                **joint,
            )  # fmt: skip
        )
        for e in graph.edges:
            if e.tail == node_i:
                queue.append((e.head, index, e, mirror != e.attrs.mirror))
    return links


def quat_to_matrix(q: Quat) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def conjugate(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def link_frames(links: list[Link]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rest-pose (position of the pivot, rotation matrix) of every link in the base
    link's pivot frame (RoboGrammar axes: x along the base link, y up, z lateral)."""
    frames: list[tuple[np.ndarray, np.ndarray]] = []
    for link in links:
        if link.parent < 0:
            frames.append((np.zeros(3), np.eye(3)))
            continue
        parent = links[link.parent]
        p_pos, p_rot = frames[link.parent]
        pos = p_pos + p_rot @ np.array([link.joint_pos * parent.length, 0.0, 0.0])
        rot = p_rot @ quat_to_matrix(conjugate(link.joint_rot))
        frames.append((pos, rot))
    return frames
