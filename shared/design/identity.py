"""Design ids: a hash of the canonical robot graph.

Two texts that build the same robot get the same id, whatever their formatting,
comments, reasons, node names or the order of independent steps: the id hashes the
complete graph unfolded from its root into a tree, each node by its physical attributes
and each child subtree sorted, so neither node order nor names enter it.
"""

from __future__ import annotations

import hashlib
import json

from robomorph.shared.grammar import Graph
from robomorph.shared.grammar.robot import find_root

ID_PREFIX = "d"
_NODE_KEYS = ("shape", "length", "radius", "density", "friction", "base")
_EDGE_KEYS = (
    "type", "offset", "axis_angle", "joint_axis", "kp", "kd", "torque", "control_mode", "mirror",
)  # fmt: skip


def _value(v: object) -> object:
    if isinstance(v, float):
        return round(v, 9)
    if isinstance(v, tuple):
        return [_value(x) for x in v]
    return v


def canonical_tree(graph: Graph, root: int | None = None) -> object:
    """A nested, order-free JSON value describing the robot (or the part below `root`)."""

    def node(i: int, depth: int) -> list[object]:
        if depth > len(graph.edges) + 1:  # a cycle: not a tree grammar, but never loop
            return ["cycle"]
        attrs = graph.nodes[i].attrs
        here = {k: _value(getattr(attrs, k)) for k in _NODE_KEYS}
        children = []
        for e in graph.edges:
            if e.tail == i:
                ea = {k: _value(getattr(e.attrs, k)) for k in _EDGE_KEYS}
                children.append([ea, node(e.head, depth + 1)])
        children.sort(key=lambda c: json.dumps(c, sort_keys=True))
        return [here, children]

    return node(find_root(graph) if root is None else root, 0)


def design_id(graph: Graph) -> str:
    """`d` + 16 hex digits of SHA-256 over the canonical tree."""
    blob = json.dumps(canonical_tree(graph), sort_keys=True, separators=(",", ":"))
    return ID_PREFIX + hashlib.sha256(blob.encode()).hexdigest()[:16]
