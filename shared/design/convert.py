"""Conversion between RoboGrammar rule-index sequences and the design language.

Indices -> design: replay with RoboGrammar's semantics (always the first applicable
match) and name what each step expanded.

Design -> indices: a design may expand nonterminals in an order RoboGrammar's
"first match" cannot express directly, so the steps are re-ordered: a step may move
ahead of another only if the two touch no common node (then they commute), and it is
emitted only when RoboGrammar's first applicable match of its rule is exactly the
step's own match. A small depth-first search finds such an order; the result is
checked to rebuild the same robot (same design id).
"""

from __future__ import annotations

from robomorph.shared.design.derive import derive
from robomorph.shared.design.identity import design_id
from robomorph.shared.design.language import Design, Step
from robomorph.shared.errors import DesignError
from robomorph.shared.grammar import Grammar, apply_rule, initial_graph, load_grammar
from robomorph.shared.grammar.rewrite import applicable_matches, focus_of


def parse_rule_indices(text: str) -> list[int]:
    """'0, 7, 1, ...' (commas and/or spaces, optional brackets) -> [0, 7, 1, ...]."""
    cleaned = text.strip().strip("[]()")
    parts = [p for p in cleaned.replace(",", " ").split() if p]
    if not parts:
        raise DesignError("no rule indices given", code="empty_design", line=1, column=1)
    out = []
    col = 1
    for p in parts:
        if not p.isdigit():
            pos = text.find(p)
            raise DesignError(
                f"{p!r} is not a rule index (a non-negative integer)",
                code="bad_rule_index", line=1, column=(pos + 1) if pos >= 0 else col,
            )  # fmt: skip
        out.append(int(p))
    return out


def from_rule_indices(indices: list[int], grammar: Grammar | None = None) -> Design:
    """A RoboGrammar rule-index sequence written in the design language."""
    grammar = grammar or load_grammar()
    graph = initial_graph(grammar)
    steps: list[Step] = []
    for number, index in enumerate(indices, start=1):
        if not 0 <= index < len(grammar.rules):
            raise DesignError(
                f"rule index {index} at position {number} is out of range 0..{len(grammar.rules) - 1}",
                code="unknown_rule", line=1, column=1, step=number,
            )  # fmt: skip
        rule = grammar.rules[index]
        matches = applicable_matches(rule, graph)
        if not matches:
            raise DesignError(
                f"rule {index} ({rule.name}) at position {number} has no applicable match",
                code="inapplicable_step", line=1, column=1, step=number,
            )  # fmt: skip
        steps.append(Step(rule.name, focus_of(rule, graph, matches[0])))
        graph = apply_rule(grammar, rule, graph, matches[0])
    return Design(steps=tuple(steps))


def to_rule_indices(
    design: Design, grammar: Grammar | None = None, *, budget: int = 20000
) -> list[int]:
    """A RoboGrammar rule-index sequence that builds the same robot as `design`."""
    grammar = grammar or load_grammar()
    d = derive(design, grammar, require_complete=False)
    n = len(d.steps)
    deps = [{j for j in range(i) if d.steps[i].conflicts_with(d.steps[j])} for i in range(n)]
    target_id = design_id(d.graph)
    calls = 0

    def search(graph, done: frozenset[int], names: dict[str, str], out: list[int]):
        nonlocal calls
        calls += 1
        if calls > budget:
            return None
        if len(done) == n:
            return list(out)
        for i in range(n):
            if i in done or not deps[i] <= done:
                continue
            applied = d.steps[i]
            rule = applied.rule
            matches = applicable_matches(rule, graph)
            if not matches:
                continue
            first = matches[0]
            got = tuple(names.get(graph.nodes[k].name) for k in first.node_map)
            if got != applied.touched:
                continue
            before = {node.name for node in graph.nodes}
            new = apply_rule(grammar, rule, graph, first)
            made = [node.name for node in new.nodes if node.name not in before]
            new_names = dict(names)
            new_names.update(zip(made, applied.created, strict=True))
            res = search(new, done | {i}, new_names, out + [rule.index])
            if res is not None:
                return res
        return None

    start = initial_graph(grammar)
    result = search(start, frozenset(), {n.name: n.name for n in start.nodes}, [])
    if result is None:
        raise DesignError(
            "this design has no RoboGrammar rule-index sequence that builds it in this "
            "step order (RoboGrammar always expands the first matching nonterminal)",
            code="no_rule_sequence",
        )
    check = derive(from_rule_indices(result, grammar), grammar, require_complete=False)
    if design_id(check.graph) != target_id:  # pragma: no cover - a bug, not bad input
        raise DesignError("rule-index conversion rebuilt a different robot", code="internal")
    return result
