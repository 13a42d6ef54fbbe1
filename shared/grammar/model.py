"""The grammar as data: node and edge attributes, rules, and the loader.

A grammar file (`data/*.json`) mirrors RoboGrammar's DOT files: each rule lists its
nodes in file order, each marked as left-hand side (`L`), right-hand side (`R`) or both
(`LR`, a *common* node), with the attributes the DOT file gives it; edges are listed in
file order with their side. Rule indices are the order of the rules in the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, replace
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from robomorph.shared.errors import GrammarError

DEFAULT_GRAMMAR = "robogrammar-apr30-wheel.v1"

SHAPES = (None, "capsule", "cylinder")
JOINT_TYPES = (None, "free", "fixed", "hinge")
CONTROL_MODES = ("position", "velocity")


@dataclass(frozen=True)
class NodeAttrs:
    """Attributes of a graph node; a node with no `shape` is a nonterminal."""

    label: str = ""
    shape: str | None = None
    length: float = 1.0
    radius: float = 0.05
    density: float = 1.0  # mass per metre of segment length (RoboGrammar's convention)
    friction: float = 0.9
    base: bool = False
    color: tuple[float, float, float] = (0.45, 0.5, 0.55)
    require_label: str = ""


@dataclass(frozen=True)
class EdgeAttrs:
    """Attributes of a graph edge (a joint); an edge with no `type` is a nonterminal."""

    id: str = ""
    label: str = ""
    type: str | None = None
    offset: float = 1.0  # joint position along the parent link: 0 start, 1 end
    axis_angle: tuple[float, float, float, float] | None = None  # x y z degrees
    joint_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kp: float = 0.01
    kd: float = 0.5
    torque: float = 1.0
    control_mode: str = "position"
    mirror: bool = False
    color: tuple[float, float, float] = (1.0, 0.5, 0.3)
    require_label: str = ""


_NODE_DEFAULTS = NodeAttrs()
_EDGE_DEFAULTS = EdgeAttrs()


def copy_nondefault(dest: Any, src: Any) -> Any:
    """RoboGrammar's copyNondefaultAttributes: every field of `src` that differs from
    the default overwrites the same field of `dest`."""
    defaults = _NODE_DEFAULTS if isinstance(src, NodeAttrs) else _EDGE_DEFAULTS
    changes = {
        f.name: getattr(src, f.name)
        for f in fields(src)
        if getattr(src, f.name) != getattr(defaults, f.name)
    }
    return replace(dest, **changes)


@dataclass(frozen=True)
class RuleNode:
    name: str
    in_lhs: bool
    in_rhs: bool
    attrs: NodeAttrs


@dataclass(frozen=True)
class RuleEdge:
    """An edge of a rule graph; `tail` is the parent node, `head` the child (indices
    into the rule's own LHS or RHS node list)."""

    tail: int
    head: int
    attrs: EdgeAttrs


@dataclass(frozen=True)
class Rule:
    """One production. Node lists follow RoboGrammar's order: the rule graph's nodes in
    file order, filtered by side."""

    index: int
    name: str
    summary: str
    lhs_nodes: tuple[RuleNode, ...]
    rhs_nodes: tuple[RuleNode, ...]
    lhs_edges: tuple[RuleEdge, ...]
    rhs_edges: tuple[RuleEdge, ...]
    # common node i is lhs_nodes[common_lhs[i]] and rhs_nodes[common_rhs[i]]
    common_lhs: tuple[int, ...]
    common_rhs: tuple[int, ...]
    # common edge j is lhs_edges[common_edge_lhs[j]] and rhs_edges[common_edge_rhs[j]]
    common_edge_lhs: tuple[int, ...]
    common_edge_rhs: tuple[int, ...]
    # the element this rule expands: ("node", lhs index) or ("edge", lhs edge index)
    focus: tuple[str, int]

    @property
    def focus_label(self) -> str:
        kind, i = self.focus
        if kind == "node":
            return self.lhs_nodes[i].attrs.require_label
        return self.lhs_edges[i].attrs.require_label

    @property
    def focus_is_edge(self) -> bool:
        return self.focus[0] == "edge"


@dataclass(frozen=True)
class Grammar:
    name: str
    version: str
    source: str
    rules: tuple[Rule, ...]
    start_label: str
    start_name: str
    name_prefixes: dict[str, str] = field(hash=False, compare=False)
    unnumbered: frozenset[str] = frozenset()

    @property
    def id(self) -> str:
        return f"{self.name}.v{self.version}"

    def rule(self, name: str) -> Rule:
        for r in self.rules:
            if r.name == name:
                return r
        raise GrammarError(
            f"unknown rule {name!r}; valid rules: {', '.join(self.rule_names)}",
            code="unknown_rule",
        )

    @property
    def rule_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.rules)

    def node_name(self, label: str, number: int) -> str:
        """The design-language name of the `number`-th node created with `label`."""
        prefix = self.name_prefixes.get(label, label or "node")
        if number == 1 and label in self.unnumbered:
            return prefix
        return f"{prefix}{number}"


def _tuple(value: Any) -> Any:
    return tuple(float(v) for v in value) if isinstance(value, list) else value


def _attrs(cls: type, raw: dict[str, Any], where: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = set(raw) - known
    if unknown:
        raise GrammarError(f"{where}: unknown attributes {sorted(unknown)}")
    values = {k: _tuple(v) for k, v in raw.items()}
    if values.get("shape", None) not in SHAPES:
        raise GrammarError(f"{where}: shape must be one of {SHAPES[1:]}")
    if values.get("type", None) not in JOINT_TYPES:
        raise GrammarError(f"{where}: joint type must be one of {JOINT_TYPES[1:]}")
    if values.get("control_mode", "position") not in CONTROL_MODES:
        raise GrammarError(f"{where}: control_mode must be one of {CONTROL_MODES}")
    return cls(**values)


def _build_rule(index: int, raw: dict[str, Any]) -> Rule:
    name = raw["name"]
    nodes = []
    for n in raw["nodes"]:
        side = n["side"]
        if side not in ("L", "R", "LR"):
            raise GrammarError(f"rule {name}: node {n['name']} has side {side!r}")
        nodes.append(
            RuleNode(n["name"], "L" in side, "R" in side, _attrs(NodeAttrs, n["attrs"], name))
        )
    lhs = [n for n in nodes if n.in_lhs]
    rhs = [n for n in nodes if n.in_rhs]
    lhs_index = {n.name: i for i, n in enumerate(lhs)}
    rhs_index = {n.name: i for i, n in enumerate(rhs)}
    lhs_edges: list[RuleEdge] = []
    rhs_edges: list[RuleEdge] = []
    for e in raw["edges"]:
        attrs = _attrs(EdgeAttrs, e["attrs"], name)
        index_of, target = (lhs_index, lhs_edges) if e["side"] == "L" else (rhs_index, rhs_edges)
        if e["side"] not in ("L", "R"):
            raise GrammarError(f"rule {name}: an edge is in both sides; use ids instead")
        try:
            target.append(RuleEdge(index_of[e["from"]], index_of[e["to"]], attrs))
        except KeyError as exc:
            raise GrammarError(
                f"rule {name}: edge endpoint {exc} is not on side {e['side']}"
            ) from None
    common = [n.name for n in nodes if n.in_lhs and n.in_rhs]
    lhs_ids = {e.attrs.id: i for i, e in enumerate(lhs_edges) if e.attrs.id}
    rhs_ids = {e.attrs.id: i for i, e in enumerate(rhs_edges) if e.attrs.id}
    shared_ids = [i for i in lhs_ids if i in rhs_ids]
    focus: tuple[str, int] | None = None
    for i, n in enumerate(lhs):
        if n.attrs.require_label:
            focus = ("node", i)
            break
    if focus is None:
        for i, e in enumerate(lhs_edges):
            if e.attrs.require_label:
                focus = ("edge", i)
                break
    if focus is None:
        raise GrammarError(f"rule {name}: no left-hand element has a required label")
    return Rule(
        index=index,
        name=name,
        summary=raw.get("summary", ""),
        lhs_nodes=tuple(lhs),
        rhs_nodes=tuple(rhs),
        lhs_edges=tuple(lhs_edges),
        rhs_edges=tuple(rhs_edges),
        common_lhs=tuple(lhs_index[c] for c in common),
        common_rhs=tuple(rhs_index[c] for c in common),
        common_edge_lhs=tuple(lhs_ids[i] for i in shared_ids),
        common_edge_rhs=tuple(rhs_ids[i] for i in shared_ids),
        focus=focus,
    )


def loads_grammar(text: str) -> Grammar:
    """Parse a grammar from the JSON text of a grammar data file."""
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GrammarError(f"grammar file is not JSON: {exc}") from exc
    if raw.get("format") != "robomorph-grammar/1":
        raise GrammarError("grammar file format must be 'robomorph-grammar/1'")
    rules = tuple(_build_rule(i, r) for i, r in enumerate(raw["rules"]))
    names = [r.name for r in rules]
    if len(set(names)) != len(names):
        raise GrammarError("grammar has duplicate rule names")
    return Grammar(
        name=raw["name"],
        version=str(raw["version"]),
        source=raw.get("source", ""),
        rules=rules,
        start_label=raw["start"]["label"],
        start_name=raw["start"]["name"],
        name_prefixes=dict(raw.get("names", {})),
        unnumbered=frozenset(raw.get("unnumbered", ())),
    )


def available_grammars() -> list[str]:
    data = resources.files("robomorph.shared.grammar") / "data"
    return sorted(p.name.removesuffix(".json") for p in data.iterdir() if p.name.endswith(".json"))


@cache
def load_grammar(name_or_path: str = DEFAULT_GRAMMAR) -> Grammar:
    """Load a packaged grammar by id (e.g. `robogrammar-apr30-wheel.v1`) or a file path."""
    path = Path(name_or_path)
    if path.suffix == ".json" and path.exists():
        return loads_grammar(path.read_text(encoding="utf-8"))
    data = resources.files("robomorph.shared.grammar") / "data" / f"{name_or_path}.json"
    if not data.is_file():
        raise GrammarError(
            f"unknown grammar {name_or_path!r}; packaged grammars: {', '.join(available_grammars())}",
            code="unknown_grammar",
        )
    return loads_grammar(data.read_text(encoding="utf-8"))
