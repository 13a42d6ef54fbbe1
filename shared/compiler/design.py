"""`compile_design(design, terrain, options) -> str`: a design to MuJoCo MJCF XML
(`compile_for_evaluation`: the training and evaluation pair).

The design is checked (a `DesignError` names what is wrong), its graph is unfolded into
links in a canonical order, so two texts that build the same robot (same design id)
compile to byte-identical XML, then `compile_links` writes the model.
"""

from __future__ import annotations

import json
from dataclasses import replace

from robomorph.shared.compiler.mjcf import CompileOptions, compile_links
from robomorph.shared.compiler.terrains import Terrain
from robomorph.shared.design import Design, validate_design
from robomorph.shared.design.check import DEFAULT_LIMITS, Limits
from robomorph.shared.design.identity import canonical_tree
from robomorph.shared.grammar import Graph, Link, build_links
from robomorph.shared.grammar.rewrite import Edge


def canonical_graph(graph: Graph) -> Graph:
    """The same graph with every node's out-edges in a canonical order (by the edge's
    joint and the canonical tree hanging below it), which fixes the link order."""
    below: dict[int, str] = {}

    def key(e: Edge) -> str:
        if e.head not in below:
            below[e.head] = json.dumps(canonical_tree(graph, e.head), sort_keys=True)
        attrs = [
            getattr(e.attrs, k) for k in ("type", "offset", "axis_angle", "joint_axis", "mirror")
        ]
        return json.dumps([attrs, below[e.head]], sort_keys=True, default=str)

    return replace(graph, edges=tuple(sorted(graph.edges, key=key)))


def design_links(design: Design, limits: Limits = DEFAULT_LIMITS) -> list[Link]:
    derivation = validate_design(design, limits=limits)
    return build_links(canonical_graph(derivation.graph))


def compile_design(
    design: Design, terrain: str | Terrain = "flat", options: CompileOptions | None = None
) -> str:
    return compile_links(design_links(design), terrain, options)


def compile_for_evaluation(
    design: Design, terrain: str | Terrain = "flat", options: CompileOptions | None = None
) -> tuple[str, str]:
    """The two models one evaluation needs, as the paper has them: (training XML with
    self-collisions off, evaluation XML with them on), both with `options` otherwise
    (`SimConfig.compile_options()`: the actuation). The design is derived once."""
    links = design_links(design)
    base = options if options is not None else CompileOptions()
    return (
        compile_links(links, terrain, replace(base, self_collisions=False)),
        compile_links(links, terrain, replace(base, self_collisions=True)),
    )
