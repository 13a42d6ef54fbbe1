"""The prompt (paper §Method, "Prompt Structure" and "Best-Shot Prompting").

Three parts: a system prompt that teaches the grammar (its rules, building blocks, how
they assemble, how to write a design) and asks for step-by-step reasoning ending in a
```design block; the paper's fixed user instruction; and the few-shot examples, each a
canonical design text with its reasoning (its fitness only when configured: the paper
omits it). The rule and block listings are generated from the grammar data file, the
prose lives in versioned templates (`prompts/*.v1.txt`), and every prompt is recorded as
a `Prompt` (template version, messages, hash) so a design can be stored with the exact
prompt that produced it.

Message layout: `[system, user]`, the user message being the few-shot block followed by
the instruction (zero-shot: the instruction alone). Few-shots come best first.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from functools import cache
from importlib import resources
from string import Template

from pydantic import BaseModel, ConfigDict

from robomorph.shared.design import (
    DEFAULT_LIMITS,
    BodyPlan,
    Leg,
    LegLink,
    Limits,
    Segment,
    canonical_text,
    plan_to_design,
    sample_design,
    validate_design,
)
from robomorph.shared.errors import DesignError, GenerationError
from robomorph.shared.grammar import Grammar, Rule

PROMPT_VERSION = "v2"  # v2: the system prompt says how the joints are driven

# How the joints are driven (SimConfig.actuation), as the system prompt says it.
DRIVES = {
    "position": (
        "Every hinge joint is driven by a position servo: the controller chooses a target "
        "angle near the joint's rest angle, and the servo turns the joint toward it with at "
        "most the joint's torque, so a leg holds a pose under the robot's weight and "
        "returns to it. A wheel is driven at a chosen speed."
    ),
    "torque": (
        "Every hinge joint is driven by a motor: the controller chooses its torque, up to "
        "the joint's limit, and nothing else holds the joint in place. A wheel is driven "
        "at a chosen speed."
    ),
}
# A few-shot's reasoning is cut to this many characters so one verbose reply cannot
# crowd the prompt.
MAX_FEWSHOT_REASONING = 6000


class FewShot(BaseModel):
    """One few-shot example: a canonical design text and its reasoning trace."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    design_text: str
    reasoning: str = ""
    fitness: float | None = None  # None: never evaluated (an initial random design)
    design_id: str | None = None


class ChatMessage(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    role: str
    content: str


class Prompt(BaseModel):
    """The exact messages sent for one design, with the template version and a hash."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    version: str
    messages: tuple[ChatMessage, ...]
    hash: str

    def as_messages(self) -> list[dict[str, str]]:
        """OpenAI-style `[{"role": ..., "content": ...}, ...]`."""
        return [{"role": m.role, "content": m.content} for m in self.messages]

    def render(self) -> str:
        """Human-readable text of every message."""
        return (
            "\n\n".join(f"===== {m.role} =====\n{m.content.rstrip()}" for m in self.messages) + "\n"
        )


@cache
def load_template(name: str, version: str = PROMPT_VERSION) -> Template:
    """A packaged template, e.g. `load_template("system")` reads `prompts/system.v1.txt`."""
    path = resources.files("robomorph.shared.evolution") / "prompts" / f"{name}.{version}.txt"
    if not path.is_file():
        raise GenerationError(f"no prompt template {name}.{version}.txt", code="unknown_template")
    return Template(path.read_text(encoding="utf-8").rstrip("\n"))


# --- system prompt: generated from the grammar --------------------------------------


def _node_kind(grammar: Grammar, rule: Rule, rhs_index: int) -> str:
    node = rule.rhs_nodes[rhs_index]
    return node.attrs.label or node.name


def _rhs_names(grammar: Grammar, rule: Rule) -> list[str]:
    """How the design language names each right-hand node: a common node by the role it
    matched (`tail`, `parent`), a new one by its kind and `N` (`body` -> `bodyN`)."""
    common = set(rule.common_rhs)
    lhs_of = dict(zip(rule.common_rhs, rule.common_lhs, strict=True))
    names = []
    for i in range(len(rule.rhs_nodes)):
        if i in common:
            names.append(rule.lhs_nodes[lhs_of[i]].name)
            continue
        kind = _node_kind(grammar, rule, i)
        prefix = grammar.name_prefixes.get(kind, kind)
        names.append(prefix if kind in grammar.unnumbered else f"{prefix}N")
    return names


def _target(rule: Rule) -> str:
    if rule.focus_is_edge:
        edge = rule.lhs_edges[rule.focus[1]]
        tail = rule.lhs_nodes[edge.tail].name
        head = rule.lhs_nodes[edge.head].name
        return f"a {rule.focus_label} edge, written {tail}->{head}"
    return f"a {rule.focus_label} node"


def _rule_line(grammar: Grammar, rule: Rule) -> str:
    names = _rhs_names(grammar, rule)
    common = set(rule.common_rhs)
    created = [names[i] for i in range(len(rule.rhs_nodes)) if i not in common]
    fresh = [
        f"{names[i]} ({rule.rhs_nodes[i].attrs.label})"
        for i in range(len(rule.rhs_nodes))
        if i not in common and rule.rhs_nodes[i].attrs.shape is None
    ]
    shared_edges = set(rule.common_edge_rhs)
    fresh += [
        f"{names[e.tail]}->{names[e.head]} ({e.attrs.label})"
        for k, e in enumerate(rule.rhs_edges)
        if k not in shared_edges and e.attrs.type is None and e.attrs.label
    ]
    text = f"- {rule.name} — expands {_target(rule)}. {rule.summary}".rstrip()
    text += f" Creates: {', '.join(created)}." if created else " Creates no node."
    if fresh:
        text += f" New nonterminals: {', '.join(fresh)}."
    return text


def _parts(grammar: Grammar) -> list[str]:
    """Every terminal link the rules make, with the rules that make it."""
    makers: dict[str, list[str]] = {}
    for rule in grammar.rules:
        for i, node in enumerate(rule.rhs_nodes):
            a = node.attrs
            if a.shape is None:
                continue
            if a.shape == "cylinder":
                size = f"{a.radius:g} m radius, {a.length:g} m wide"
            else:
                size = f"{a.length:g} m long, {a.radius:g} m radius"
            key = f"{_node_kind(grammar, rule, i)}: {a.shape}, {size}"
            makers.setdefault(key, []).append(rule.name)
    return [f"- {key} (made by {', '.join(rules)})" for key, rules in makers.items()]


def _joints(grammar: Grammar) -> list[str]:
    """Every joint the rules make: a joint rule's joint by the rule, a joint that comes
    with a part (a limb mount, a wheel) by what it joins."""
    lines = []
    for rule in grammar.rules:
        names = _rhs_names(grammar, rule)
        shared_edges = set(rule.common_edge_rhs)
        for k, edge in enumerate(rule.rhs_edges):
            a = edge.attrs
            if (
                a.type is None
                or k in shared_edges
                or (edge.tail, edge.head) in _earlier_endpoints(rule, k)
            ):
                continue
            kind = (
                a.type if a.control_mode == "position" else f"{a.control_mode}-controlled {a.type}"
            )
            if a.axis_angle is not None and a.axis_angle[3]:
                kind += f", child turned {a.axis_angle[3]:g} degrees"
            if rule.focus_is_edge:
                lines.append(f"- {rule.name} ({rule.focus_label}): {kind}")
            else:
                parent, child = names[edge.tail], names[edge.head]
                lines.append(f"- {parent}->{child} (made by {rule.name}): {kind}")
    return list(dict.fromkeys(lines))


def _earlier_endpoints(rule: Rule, k: int) -> set[tuple[int, int]]:
    """Endpoints of the rule's earlier right-hand edges: a mirrored twin is listed once."""
    return {(e.tail, e.head) for e in rule.rhs_edges[:k]}


def _nonterminals(grammar: Grammar) -> list[str]:
    by_label: dict[str, list[str]] = {}
    edge_labels: set[str] = set()
    for rule in grammar.rules:
        by_label.setdefault(rule.focus_label, []).append(rule.name)
        if rule.focus_is_edge:
            edge_labels.add(rule.focus_label)
    return [
        f"- {label} ({'a joint edge' if label in edge_labels else 'a node'}): {', '.join(rules)}"
        for label, rules in by_label.items()
    ]


_EXAMPLE_PLAN = BodyPlan(
    segments=(
        Segment(Leg((LegLink("swing", "normal"), LegLink("acute_lift", "long")))),
        Segment(Leg((LegLink("obtuse_lift", "normal"),), wheel=True)),
    ),
    joints=("roll",),
)


def example_design_text(grammar: Grammar, limits: Limits = DEFAULT_LIMITS) -> str:
    """A valid worked example for the system prompt: a fixed two-segment plan when the
    grammar can build it, else a seeded random design."""
    try:
        design = plan_to_design(
            _EXAMPLE_PLAN, grammar, title="Roll-jointed walker on wheels",
            reason="A jointed front leg pair pulls, a wheeled rear pair rolls.",
        )  # fmt: skip
        validate_design(design, grammar, limits)
    except (DesignError, GenerationError, KeyError):
        design = sample_design(0, grammar, limits)
    return canonical_text(design)


def build_system_prompt(
    grammar: Grammar, limits: Limits = DEFAULT_LIMITS, actuation: str = "position"
) -> str:
    """The system prompt: the grammar's rules and building blocks, how the joints are
    driven (`actuation`, a key of `DRIVES`), the design format and the instruction to
    reason step by step and end with a ```design block."""
    return load_template("system").substitute(
        grammar_id=grammar.id,
        parts="\n".join(_parts(grammar)),
        joints="\n".join(_joints(grammar)),
        drive=DRIVES[actuation],
        nonterminals="\n".join(_nonterminals(grammar)),
        rules="\n".join(_rule_line(grammar, r) for r in grammar.rules),
        max_steps=limits.max_steps,
        max_links=limits.max_links,
        max_joints=limits.max_joints,
        example=example_design_text(grammar, limits),
    )


# --- user prompt and few-shots ------------------------------------------------------


def build_user_prompt() -> str:
    """The paper's fixed instruction."""
    return load_template("user").template


def _reasoning(text: str) -> str:
    text = text.strip()
    if len(text) > MAX_FEWSHOT_REASONING:
        text = text[: MAX_FEWSHOT_REASONING - 3].rstrip() + "..."
    return text or "(no reasoning given)"


def format_fewshot(number: int, shot: FewShot, *, with_fitness: bool) -> str:
    fitness = ""
    if with_fitness and shot.fitness is not None:
        fitness = f"Fitness: {shot.fitness:.4f}\n"
    design = shot.design_text if shot.design_text.endswith("\n") else shot.design_text + "\n"
    return load_template("fewshot").substitute(
        number=number, reasoning=_reasoning(shot.reasoning), fitness=fitness, design=design
    )


def build_user_message(fewshots: Sequence[FewShot], *, with_fitness: bool) -> str:
    instruction = build_user_prompt()
    if not fewshots:
        return instruction
    examples = "\n\n".join(
        format_fewshot(i, shot, with_fitness=with_fitness)
        for i, shot in enumerate(fewshots, start=1)
    )
    block = load_template("fewshots").substitute(count=len(fewshots), examples=examples)
    return f"{block}\n\n{instruction}"


def build_messages(
    grammar: Grammar,
    fewshots: Sequence[FewShot],
    *,
    with_fitness: bool,
    actuation: str = "position",
) -> list[dict[str, str]]:
    """OpenAI-style messages: the system prompt, then the few-shots and the instruction."""
    return [
        {"role": "system", "content": _system_prompt(grammar, actuation)},
        {"role": "user", "content": build_user_message(fewshots, with_fitness=with_fitness)},
    ]


@cache
def _system_prompt(grammar: Grammar, actuation: str) -> str:
    return build_system_prompt(grammar, actuation=actuation)


def prompt_hash(version: str, messages: Sequence[dict[str, str]]) -> str:
    blob = json.dumps({"version": version, "messages": list(messages)}, sort_keys=True)
    return "p" + hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_prompt(messages: Sequence[dict[str, str]], version: str = PROMPT_VERSION) -> Prompt:
    return Prompt(
        version=version,
        messages=tuple(ChatMessage(role=m["role"], content=m["content"]) for m in messages),
        hash=prompt_hash(version, messages),
    )


def build_prompt(
    grammar: Grammar,
    fewshots: Sequence[FewShot],
    *,
    with_fitness: bool,
    actuation: str = "position",
) -> Prompt:
    """`build_messages` as a `Prompt` record."""
    return make_prompt(
        build_messages(grammar, fewshots, with_fitness=with_fitness, actuation=actuation)
    )


def build_repair_prompt(prompt: Prompt, reply: str, error: str, excerpt: str | None) -> Prompt:
    """The conversation for the one repair round: the original messages, the model's
    reply, and the checker's error."""
    message = load_template("repair").substitute(error=error, excerpt=(excerpt or "").rstrip())
    messages = prompt.as_messages() + [
        {"role": "assistant", "content": reply},
        {
            "role": "user",
            "content": "\n".join(line for line in message.split("\n") if line.strip()),
        },
    ]
    return make_prompt(messages, version=f"{prompt.version}+repair.{PROMPT_VERSION}")
