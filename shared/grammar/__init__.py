"""RoboGrammar-style graph grammar: data file, rewriting semantics, graph to links.

Implements RoboGrammar's rule application exactly (first applicable match, node and
edge re-ordering, shared mirrored limbs), so RoboGrammar rule-index sequences replay
to the same robots. See `../shared/reference/ROBOGRAMMAR.md` §1-§2 in the design notes.
"""

from robomorph.shared.grammar.model import (
    DEFAULT_GRAMMAR,
    EdgeAttrs,
    Grammar,
    NodeAttrs,
    Rule,
    load_grammar,
)
from robomorph.shared.grammar.rewrite import (
    Edge,
    Graph,
    Match,
    Node,
    applicable_matches,
    apply_rule,
    initial_graph,
    is_complete,
)
from robomorph.shared.grammar.robot import Link, build_links

__all__ = [
    "DEFAULT_GRAMMAR",
    "Edge",
    "EdgeAttrs",
    "Grammar",
    "Graph",
    "Link",
    "Match",
    "Node",
    "NodeAttrs",
    "Rule",
    "applicable_matches",
    "apply_rule",
    "build_links",
    "initial_graph",
    "is_complete",
    "load_grammar",
]
