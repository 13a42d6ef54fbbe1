"""Graph rewriting with RoboGrammar's exact semantics (ROBOGRAMMAR.md §2.1).

- Matches are found by depth-first backtracking: left-hand node i tries target nodes
  0, 1, 2, ... in order, so matches come out in lexicographic order of target indices.
  One left-hand edge maps to *all* parallel target edges between the matched pair.
- A match is applicable unless a deleted node would keep an edge outside the match
  (the dangling condition). RoboGrammar always applies the *first* applicable match.
- The result lists untouched target nodes first, then the matched common nodes in rule
  order (moved to the end), then new nodes; edges likewise. That order decides every
  later "first match", which is why a rule index means nothing without its history.

Beyond RoboGrammar, every node carries a stable design-language name (`body2`,
`link3`), given when the node is created, so a design can name what each step expands.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from robomorph.shared.grammar.model import EdgeAttrs, Grammar, NodeAttrs, Rule, copy_nondefault


@dataclass(frozen=True)
class Node:
    name: str
    attrs: NodeAttrs


@dataclass(frozen=True)
class Edge:
    """A directed edge: `tail` is the parent node index, `head` the child."""

    tail: int
    head: int
    attrs: EdgeAttrs


@dataclass(frozen=True)
class Graph:
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    # how many nodes of each label were ever created: names are never reused
    created: tuple[tuple[str, int], ...] = ()

    def node_index(self, name: str) -> int | None:
        for i, n in enumerate(self.nodes):
            if n.name == name:
                return i
        return None

    def nonterminal_nodes(self) -> list[int]:
        return [i for i, n in enumerate(self.nodes) if n.attrs.shape is None]

    def nonterminal_edges(self) -> list[int]:
        return [i for i, e in enumerate(self.edges) if e.attrs.type is None]

    def edge_name(self, edge: Edge) -> str:
        return f"{self.nodes[edge.tail].name}->{self.nodes[edge.head].name}"


@dataclass(frozen=True)
class Match:
    """node_map[i] is the target node of left-hand node i; edge_map[m] lists the target
    edges matched by left-hand edge m."""

    node_map: tuple[int, ...]
    edge_map: tuple[tuple[int, ...], ...]


def initial_graph(grammar: Grammar) -> Graph:
    start = Node(grammar.start_name, NodeAttrs(label=grammar.start_label))
    return Graph(nodes=(start,), edges=(), created=((grammar.start_label, 1),))


def is_complete(graph: Graph) -> bool:
    """No nonterminal left: every node has a shape and every edge a joint type."""
    return not graph.nonterminal_nodes() and not graph.nonterminal_edges()


def _edge_fits(rule_label: str, edge: Edge, tail: int, head: int) -> bool:
    return (
        edge.tail == tail
        and edge.head == head
        and (not rule_label or rule_label == edge.attrs.label)
    )


def find_matches(rule: Rule, graph: Graph) -> list[Match]:
    """All matches of the rule's left-hand side, in RoboGrammar's order."""
    pattern = rule.lhs_nodes
    n_target = len(graph.nodes)
    matches: list[Match] = []
    mapping: list[int] = []

    def consistent(i: int, j: int) -> bool:
        if j in mapping:
            return False
        required = pattern[i].attrs.require_label
        if required and required != graph.nodes[j].attrs.label:
            return False
        for pe in rule.lhs_edges:
            label = pe.attrs.require_label
            if pe.head == i and pe.tail <= i:
                tail = mapping[pe.tail] if pe.tail < i else j
                if not any(_edge_fits(label, e, tail, j) for e in graph.edges):
                    return False
            elif pe.tail == i and pe.head <= i:
                head = mapping[pe.head] if pe.head < i else j
                if not any(_edge_fits(label, e, j, head) for e in graph.edges):
                    return False
        return True

    def search(i: int) -> None:
        for j in range(n_target):
            if not consistent(i, j):
                continue
            mapping.append(j)
            if len(mapping) == len(pattern):
                edge_map = tuple(
                    tuple(
                        k
                        for k, e in enumerate(graph.edges)
                        if _edge_fits(pe.attrs.require_label, e, mapping[pe.tail], mapping[pe.head])
                    )
                    for pe in rule.lhs_edges
                )
                matches.append(Match(tuple(mapping), edge_map))
            else:
                search(i + 1)
            mapping.pop()

    search(0)
    return matches


def is_applicable(rule: Rule, graph: Graph, match: Match) -> bool:
    """RoboGrammar's dangling condition."""
    keep = {match.node_map[i] for i in rule.common_lhs}
    removed = set(match.node_map) - keep
    matched_edges = {k for ks in match.edge_map for k in ks}
    for k, e in enumerate(graph.edges):
        if k not in matched_edges and (e.head in removed or e.tail in removed):
            return False
    return True


def applicable_matches(rule: Rule, graph: Graph) -> list[Match]:
    return [m for m in find_matches(rule, graph) if is_applicable(rule, graph, m)]


def focus_of(rule: Rule, graph: Graph, match: Match) -> str:
    """The design-language name of what this match expands: a node name, or
    `parent->child` for an edge."""
    kind, i = rule.focus
    if kind == "node":
        return graph.nodes[match.node_map[i]].name
    pe = rule.lhs_edges[i]
    return (
        f"{graph.nodes[match.node_map[pe.tail]].name}->{graph.nodes[match.node_map[pe.head]].name}"
    )


def apply_rule(grammar: Grammar, rule: Rule, graph: Graph, match: Match) -> Graph:
    """RoboGrammar's applyRule, plus design-language names for new nodes."""
    in_match = set(match.node_map)
    nodes: list[Node] = []
    target_to_result: dict[int, int] = {}
    rhs_to_result: dict[int, int] = {}
    for i, node in enumerate(graph.nodes):
        if i not in in_match:
            target_to_result[i] = len(nodes)
            nodes.append(node)
    for lhs_i, rhs_i in zip(rule.common_lhs, rule.common_rhs, strict=True):
        t = match.node_map[lhs_i]
        common = rule.rhs_nodes[rhs_i].attrs
        attrs = copy_nondefault(graph.nodes[t].attrs, common)
        if common.require_label:
            attrs = replace(attrs, label=common.label)
        attrs = replace(attrs, require_label="")
        target_to_result[t] = rhs_to_result[rhs_i] = len(nodes)
        nodes.append(Node(graph.nodes[t].name, attrs))
    created = dict(graph.created)
    common_rhs = set(rule.common_rhs)
    for rhs_i, rn in enumerate(rule.rhs_nodes):
        if rhs_i in common_rhs:
            continue
        kind = rn.attrs.label or rn.name
        created[kind] = created.get(kind, 0) + 1
        rhs_to_result[rhs_i] = len(nodes)
        nodes.append(Node(grammar.node_name(kind, created[kind]), rn.attrs))

    matched_edges = {k for ks in match.edge_map for k in ks}
    edges: list[Edge] = []
    for k, e in enumerate(graph.edges):
        if k not in matched_edges:
            edges.append(replace(e, tail=target_to_result[e.tail], head=target_to_result[e.head]))
    for lhs_e, rhs_e in zip(rule.common_edge_lhs, rule.common_edge_rhs, strict=True):
        re_ = rule.rhs_edges[rhs_e]
        for k in match.edge_map[lhs_e]:
            edges.append(
                replace(graph.edges[k], tail=rhs_to_result[re_.tail], head=rhs_to_result[re_.head])
            )
    common_edges = set(rule.common_edge_rhs)
    for m, re_ in enumerate(rule.rhs_edges):
        if m not in common_edges:
            edges.append(Edge(rhs_to_result[re_.tail], rhs_to_result[re_.head], re_.attrs))
    return Graph(tuple(nodes), tuple(edges), tuple(sorted(created.items())))
