"""Body plans: the structure of a complete design, and its canonical derivation.

Every complete design of this grammar is a chain of body segments from front to back,
joined by body joints; each segment carries no legs or one mirrored leg pair; a leg is
a chain of limb links (each with a limb joint and a length) that may end in a wheel.
The plan names each part by the rule that made it, so it round-trips to a design:
`plan_to_design(body_plan(derivation))` builds the same robot (same design id) with a
tidy, readable derivation. Mutation, crossover and the diversity measures work on plans.
"""

from __future__ import annotations

from dataclasses import dataclass

from robomorph.shared.design.derive import apply_step
from robomorph.shared.design.language import Design, Step
from robomorph.shared.errors import DesignError
from robomorph.shared.grammar import Grammar, Graph, initial_graph, load_grammar
from robomorph.shared.grammar.robot import find_root

BODY_JOINTS = ("fixed", "roll", "swing", "lift")
LIMB_JOINTS = ("left_roll", "right_roll", "swing", "acute_lift", "obtuse_lift", "backwards_lift")
LINK_LENGTHS = ("normal", "long")


@dataclass(frozen=True)
class LegLink:
    joint: str  # one of LIMB_JOINTS: the joint that attaches this link to the one before
    length: str  # "normal" (0.10 m) or "long" (0.15 m)


@dataclass(frozen=True)
class Leg:
    links: tuple[LegLink, ...]
    wheel: bool = False


@dataclass(frozen=True)
class Segment:
    legs: Leg | None = None


@dataclass(frozen=True)
class BodyPlan:
    segments: tuple[Segment, ...]
    joints: tuple[str, ...]  # one of BODY_JOINTS between consecutive segments

    @property
    def leg_pairs(self) -> int:
        return sum(1 for s in self.segments if s.legs)

    @property
    def wheels(self) -> int:
        return sum(2 for s in self.segments if s.legs and s.legs.wheel)

    @property
    def hinges(self) -> int:
        body = sum(1 for j in self.joints if j != "fixed")
        limbs = sum(2 * (len(s.legs.links) + s.legs.wheel) for s in self.segments if s.legs)
        return body + limbs

    @property
    def links(self) -> int:
        return len(self.segments) + sum(
            2 * (1 + len(s.legs.links) + s.legs.wheel) for s in self.segments if s.legs
        )

    def describe(self) -> str:
        n = len(self.segments)
        parts = [f"{n} body segment{'s' * (n != 1)}"]
        if self.leg_pairs:
            parts.append(f"{self.leg_pairs} leg pair{'s' * (self.leg_pairs != 1)}")
        if self.wheels:
            parts.append(f"{self.wheels} wheels")
        if self.joints:
            parts.append("body joints " + ", ".join(self.joints))
        return "; ".join(parts)


def _rule_suffix(name: str, kind: str) -> str:
    return name.removeprefix("make_").removesuffix(f"_{kind}")


def _edge_kinds(grammar: Grammar) -> dict[tuple, tuple[str, str]]:
    """Edge attributes made by a joint rule -> (kind of joint, name in the plan)."""
    out = {}
    for rule in grammar.rules:
        if rule.focus_is_edge:
            kind = rule.focus_label  # body_joint / limb_joint
            attrs = rule.rhs_edges[0].attrs
            key = (attrs.type, attrs.axis_angle, attrs.joint_axis)
            out[key] = (kind, _rule_suffix(rule.name, kind))
    return out


def body_plan(graph: Graph, grammar: Grammar | None = None) -> BodyPlan:
    """The plan of a complete graph."""
    grammar = grammar or load_grammar()
    kinds = _edge_kinds(grammar)
    prefix = {v: k for k, v in grammar.name_prefixes.items()}

    def kind_of(i: int) -> str:
        name = graph.nodes[i].name.rstrip("0123456789")
        return prefix.get(name, name)

    def children(i: int):
        return [e for e in graph.edges if e.tail == i]

    def joint_name(e) -> str:
        key = (e.attrs.type, e.attrs.axis_angle, e.attrs.joint_axis)
        if key not in kinds:
            raise DesignError(
                f"edge {graph.edge_name(e)} is no joint of this grammar", code="not_a_plan"
            )
        return kinds[key][1]

    segments: list[Segment] = []
    joints: list[str] = []
    node = find_root(graph)
    while True:
        nxt = None
        legs = None
        for e in children(node):
            k = kind_of(e.head)
            if k == "body":
                nxt = e
            elif k == "limb_mount" and not e.attrs.mirror:
                links: list[LegLink] = []
                wheel = False
                cur = e.head
                while True:
                    out = children(cur)
                    if not out:
                        break
                    edge = out[0]
                    child = edge.head
                    if kind_of(child) == "wheel":
                        wheel = True
                        break
                    size = (
                        "long" if abs(graph.nodes[child].attrs.length - 0.15) < 1e-9 else "normal"
                    )
                    links.append(LegLink(joint_name(edge), size))
                    cur = child
                legs = Leg(tuple(links), wheel)
        segments.append(Segment(legs))
        if nxt is None:
            break
        joints.append(joint_name(nxt))
        node = nxt.head
    return BodyPlan(tuple(segments), tuple(joints))


def plan_to_design(
    plan: BodyPlan,
    grammar: Grammar | None = None,
    *,
    title: str | None = None,
    reason: str | None = None,
) -> Design:
    """The canonical derivation of a plan: segments front to back, then each segment's
    legs, then the body joints."""
    grammar = grammar or load_grammar()
    if not plan.segments:
        raise DesignError("a body plan needs at least one segment", code="not_a_plan")
    if len(plan.joints) != len(plan.segments) - 1:
        raise DesignError(
            "a body plan needs one joint between each two segments", code="not_a_plan"
        )
    graph = initial_graph(grammar)
    steps: list[Step] = []

    def step(rule: str, target: str, why: str | None = None) -> tuple[str, ...]:
        nonlocal graph
        s = Step(rule, target, why)
        graph, applied = apply_step(grammar, graph, s, len(steps) + 1)
        steps.append(s)
        return applied.created

    n = len(plan.segments)
    head, body1, tail = step("make_robot", grammar.start_name, "start from the robot symbol")
    bodies = [body1]
    for k in range(1, n):
        bodies.append(step("append_body", tail, f"add body segment {k + 1}")[0])
    step("end_head", head, "the first segment leads")
    step("end_tail", tail, "no more segments")
    for k, (seg, body) in enumerate(zip(plan.segments, bodies, strict=True), start=1):
        if seg.legs is None:
            step("make_body_without_legs", body, f"segment {k} carries no legs")
            continue
        leg = seg.legs
        mount, link, limb = step("make_body_with_legs", body, f"segment {k} carries a leg pair")
        links = [link]
        for _ in leg.links[1:]:
            links.append(step("append_limb_link", limb)[0])
        if leg.wheel:
            step("end_limb_with_wheel", limb, "the leg ends in a wheel")
        else:
            step("end_limb", limb)
        parent = mount
        for ll, name in zip(leg.links, links, strict=True):
            step(f"make_{ll.length}_limb_link", name)
            step(f"make_{ll.joint}_limb_joint", f"{parent}->{name}")
            parent = name
    for k, joint in enumerate(plan.joints):
        step(f"make_{joint}_body_joint", f"{bodies[k]}->{bodies[k + 1]}")
    return Design(steps=tuple(steps), title=title, reason=reason)
