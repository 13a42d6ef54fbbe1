"""Give a design its meaning: apply each step to the graph, by name.

A step `rule target` applies `rule` at the applicable match whose expanded element is
`target`. Every failure is a `DesignError` that names the step, its line, and the valid
choices at that point, which is what a language model needs to repair its design.
"""

from __future__ import annotations

from dataclasses import dataclass

from robomorph.shared.design.language import Design, Step
from robomorph.shared.errors import DesignError, GrammarError
from robomorph.shared.grammar import (
    Grammar,
    Graph,
    Match,
    Rule,
    apply_rule,
    initial_graph,
    load_grammar,
)
from robomorph.shared.grammar.rewrite import applicable_matches, focus_of, is_complete


@dataclass(frozen=True)
class AppliedStep:
    rule: Rule
    match: Match
    focus: str
    # names of every graph node the match touched, the (parent, child) names of every
    # edge it matched, the nodes it deleted and the nodes it created
    touched: tuple[str, ...]
    created: tuple[str, ...]
    edges: frozenset[tuple[str, str]] = frozenset()
    deleted: frozenset[str] = frozenset()

    def conflicts_with(self, other: AppliedStep) -> bool:
        """True when the two steps do not commute (their relative order matters)."""
        return bool(
            self.focus == other.focus
            or set(self.touched) & set(other.created)
            or set(other.touched) & set(self.created)
            or self.edges & other.edges
            or self.deleted & set(other.touched)
            or other.deleted & set(self.touched)
        )


@dataclass(frozen=True)
class Derivation:
    design: Design
    graph: Graph
    steps: tuple[AppliedStep, ...]

    @property
    def created(self) -> list[tuple[str, ...]]:
        return [s.created for s in self.steps]

    @property
    def complete(self) -> bool:
        return is_complete(self.graph)


def _error(code: str, message: str, step: Step, number: int) -> DesignError:
    return DesignError(
        f"step {number} ({step.rule} {step.target}): {message}",
        code=code,
        line=step.line,
        column=1,
        step=number,
    )


def expansions(grammar: Grammar, graph: Graph) -> list[tuple[str, str]]:
    """Every (rule, target) pair that could be the next step."""
    out = []
    for rule in grammar.rules:
        for m in applicable_matches(rule, graph):
            out.append((rule.name, focus_of(rule, graph, m)))
    return out


def _choices(items: list[str], limit: int = 12) -> str:
    unique = list(dict.fromkeys(items))
    shown = ", ".join(unique[:limit])
    return shown + (f", ... ({len(unique)} in all)" if len(unique) > limit else "") or "none"


def apply_step(
    grammar: Grammar, graph: Graph, step: Step, number: int
) -> tuple[Graph, AppliedStep]:
    try:
        rule = grammar.rule(step.rule)
    except GrammarError:
        raise _error(
            "unknown_rule",
            f"no rule named {step.rule!r}; valid rules: {', '.join(grammar.rule_names)}",
            step, number,
        ) from None  # fmt: skip
    matches = applicable_matches(rule, graph)
    chosen = next((m for m in matches if focus_of(rule, graph, m) == step.target), None)
    if chosen is None:
        targets = [focus_of(rule, graph, m) for m in matches]
        here = [r for r, t in expansions(grammar, graph) if t == step.target]
        if step.targets_edge:
            names = [graph.edge_name(graph.edges[i]) for i in graph.nonterminal_edges()]
        else:
            names = [graph.nodes[i].name for i in graph.nonterminal_nodes()]
        if step.target not in names and not here:
            raise _error(
                "unknown_target",
                f"there is no nonterminal {step.target!r} now; "
                f"{rule.name} can expand: {_choices(targets)}",
                step, number,
            )  # fmt: skip
        raise _error(
            "inapplicable_step",
            f"{rule.name} cannot expand {step.target!r} (it expands "
            f"'{rule.focus_label}'); {rule.name} can expand: {_choices(targets)}; "
            f"rules for {step.target!r}: {_choices(here)}",
            step, number,
        )  # fmt: skip
    before = {n.name for n in graph.nodes}
    touched = tuple(graph.nodes[i].name for i in chosen.node_map)
    new_graph = apply_rule(grammar, rule, graph, chosen)
    after = {n.name for n in new_graph.nodes}
    created = tuple(n.name for n in new_graph.nodes if n.name not in before)
    edges = frozenset(
        (graph.nodes[graph.edges[k].tail].name, graph.nodes[graph.edges[k].head].name)
        for ks in chosen.edge_map
        for k in ks
    )
    if step.created is not None and tuple(step.created) != created:
        raise _error(
            "created_mismatch",
            f"this step creates {_choices(list(created))}, not {_choices(list(step.created))}",
            step, number,
        )  # fmt: skip
    deleted = frozenset(before - after)
    return new_graph, AppliedStep(rule, chosen, step.target, touched, created, edges, deleted)


def derive(
    design: Design, grammar: Grammar | None = None, *, require_complete: bool = True
) -> Derivation:
    """Apply every step of `design`; raise `DesignError` at the first step that fails and,
    when `require_complete`, if nonterminals are left at the end."""
    grammar = grammar or load_grammar()
    graph = initial_graph(grammar)
    applied: list[AppliedStep] = []
    for number, step in enumerate(design.steps, start=1):
        graph, a = apply_step(grammar, graph, step, number)
        applied.append(a)
    derivation = Derivation(design, graph, tuple(applied))
    if require_complete and not derivation.complete:
        left = [graph.nodes[i].name for i in graph.nonterminal_nodes()]
        left += [graph.edge_name(graph.edges[i]) for i in graph.nonterminal_edges()]
        nxt = [f"{r} {t}" for r, t in expansions(grammar, graph)]
        last = design.steps[-1].line if design.steps and design.steps[-1].line else None
        raise DesignError(
            f"the derivation is incomplete: nonterminals left: {_choices(left)}; "
            f"possible next steps: {_choices(nxt, 8)}",
            code="incomplete_derivation",
            line=last,
            column=1,
            step=len(design.steps) + 1,
        )
    return derivation
