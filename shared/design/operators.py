"""Grammar operators: random sampling, mutation and crossover (seeded, always valid).

Sampling follows RoboGrammar's random search (§5.2): from the start symbol, apply a
uniformly chosen applicable rule (at its first match) until the graph is complete, up
to the depth limit; a rollout that runs out of depth, or a robot the checker rejects,
is thrown away and tried again. Mutation and crossover edit body plans and re-derive a
design from the result, so every output is grammar-valid by construction and checked.
"""

from __future__ import annotations

import random
from dataclasses import replace

from robomorph.shared.design.check import DEFAULT_LIMITS, Limits, validate_design
from robomorph.shared.design.convert import from_rule_indices
from robomorph.shared.design.derive import derive
from robomorph.shared.design.language import Design
from robomorph.shared.design.plan import (
    BODY_JOINTS,
    LIMB_JOINTS,
    LINK_LENGTHS,
    BodyPlan,
    Leg,
    LegLink,
    Segment,
    body_plan,
    plan_to_design,
)
from robomorph.shared.errors import DesignError, GenerationError
from robomorph.shared.grammar import Grammar, apply_rule, initial_graph, load_grammar
from robomorph.shared.grammar.rewrite import applicable_matches, is_complete

MAX_TRIES = 1000


def _rng(seed: int | random.Random) -> random.Random:
    return seed if isinstance(seed, random.Random) else random.Random(seed)


def sample_rule_indices(rng: random.Random, grammar: Grammar, max_steps: int) -> list[int] | None:
    graph = initial_graph(grammar)
    seq: list[int] = []
    while not is_complete(graph):
        if len(seq) >= max_steps:
            return None
        options = [(r, ms[0]) for r in grammar.rules if (ms := applicable_matches(r, graph))]
        rule, match = rng.choice(options)
        graph = apply_rule(grammar, rule, graph, match)
        seq.append(rule.index)
    return seq


def sample_design(
    seed: int | random.Random,
    grammar: Grammar | None = None,
    limits: Limits = DEFAULT_LIMITS,
    *,
    canonical: bool = True,
) -> Design:
    """One random complete design. `canonical` rewrites the sampled derivation in the
    tidy plan order (same robot), which is easier for a language model to read."""
    grammar = grammar or load_grammar()
    rng = _rng(seed)
    for _ in range(MAX_TRIES):
        seq = sample_rule_indices(rng, grammar, limits.max_steps)
        if seq is None:
            continue
        design = from_rule_indices(seq, grammar)
        try:
            derivation = validate_design(design, grammar, limits)
        except DesignError:
            continue
        if not canonical:
            return design
        plan = body_plan(derivation.graph, grammar)
        out = plan_to_design(
            plan, grammar, title="Random design",
            reason=f"Sampled at random from the grammar: {plan.describe()}.",
        )  # fmt: skip
        try:
            validate_design(out, grammar, limits)
        except DesignError:
            continue
        return out
    raise GenerationError(f"no valid design in {MAX_TRIES} random rollouts", code="sampling_failed")


def sample_designs(
    seed: int, count: int, grammar: Grammar | None = None, limits: Limits = DEFAULT_LIMITS
) -> list[Design]:
    rng = random.Random(seed)
    return [sample_design(rng, grammar, limits) for _ in range(count)]


def _random_link(rng: random.Random) -> LegLink:
    return LegLink(rng.choice(LIMB_JOINTS), rng.choice(LINK_LENGTHS))


def _legs(plan: BodyPlan) -> list[int]:
    return [i for i, s in enumerate(plan.segments) if s.legs]


def _set_leg(plan: BodyPlan, i: int, leg: Leg | None) -> BodyPlan:
    segs = list(plan.segments)
    segs[i] = Segment(leg)
    return replace(plan, segments=tuple(segs))


def _mutations(plan: BodyPlan, rng: random.Random) -> list[tuple[str, BodyPlan]]:
    """Every kind of edit that applies to this plan, each drawn at random."""
    out: list[tuple[str, BodyPlan]] = []
    legs = _legs(plan)
    n = len(plan.segments)
    if plan.joints:
        k = rng.randrange(len(plan.joints))
        joints = list(plan.joints)
        joints[k] = rng.choice([j for j in BODY_JOINTS if j != joints[k]])
        out.append(("change body joint", replace(plan, joints=tuple(joints))))
    if legs:
        i = rng.choice(legs)
        leg = plan.segments[i].legs
        assert leg is not None
        j = rng.randrange(len(leg.links))
        links = list(leg.links)
        links[j] = replace(
            links[j], joint=rng.choice([x for x in LIMB_JOINTS if x != links[j].joint])
        )
        out.append(("change limb joint", _set_leg(plan, i, replace(leg, links=tuple(links)))))
        links = list(leg.links)
        links[j] = replace(links[j], length="long" if links[j].length == "normal" else "normal")
        out.append(("change link length", _set_leg(plan, i, replace(leg, links=tuple(links)))))
        links = list(leg.links)
        links.insert(rng.randrange(len(links) + 1), _random_link(rng))
        out.append(("add limb link", _set_leg(plan, i, replace(leg, links=tuple(links)))))
        if len(leg.links) > 1:
            links = list(leg.links)
            del links[rng.randrange(len(links))]
            out.append(("remove limb link", _set_leg(plan, i, replace(leg, links=tuple(links)))))
        out.append(("toggle wheel", _set_leg(plan, i, replace(leg, wheel=not leg.wheel))))
        out.append(("remove leg pair", _set_leg(plan, i, None)))
    bare = [i for i, s in enumerate(plan.segments) if not s.legs]
    if bare:
        i = rng.choice(bare)
        out.append(("add leg pair", _set_leg(plan, i, Leg((_random_link(rng),)))))
    k = rng.randrange(n + 1)
    segs = list(plan.segments)
    segs.insert(k, Segment(rng.choice([None, Leg((_random_link(rng),))])))
    joints = list(plan.joints)
    joints.insert(min(k, len(joints)), rng.choice(BODY_JOINTS))
    out.append(("add body segment", BodyPlan(tuple(segs), tuple(joints))))
    if n > 1:
        k = rng.randrange(n)
        segs = list(plan.segments)
        del segs[k]
        joints = list(plan.joints)
        del joints[min(k, len(joints) - 1)]
        out.append(("remove body segment", BodyPlan(tuple(segs), tuple(joints))))
    return out


def _finish(
    plan: BodyPlan, grammar: Grammar, limits: Limits, title: str, reason: str
) -> Design | None:
    try:
        design = plan_to_design(plan, grammar, title=title, reason=reason)
        validate_design(design, grammar, limits)
    except DesignError:
        return None
    return design


def mutate_design(
    design: Design,
    seed: int | random.Random,
    grammar: Grammar | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Design:
    """One random structural edit of a valid design: change a joint type or a link
    length, add or remove a limb link, a leg pair, a wheel or a body segment."""
    grammar = grammar or load_grammar()
    rng = _rng(seed)
    plan = body_plan(derive(design, grammar).graph, grammar)
    for _ in range(MAX_TRIES):
        options = _mutations(plan, rng)
        what, new = rng.choice(options)
        out = _finish(
            new,
            grammar,
            limits,
            "Mutated design",
            f"Mutation ({what}) of a parent: {new.describe()}.",
        )
        if out is not None:
            return out
    raise GenerationError("no valid mutation found", code="mutation_failed")


def crossover_designs(
    a: Design,
    b: Design,
    seed: int | random.Random,
    grammar: Grammar | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Design:
    """A child of two valid designs: one-point exchange of body segments (with their
    legs and joints), or one parent's leg pair grafted onto the other's segment."""
    grammar = grammar or load_grammar()
    rng = _rng(seed)
    pa = body_plan(derive(a, grammar).graph, grammar)
    pb = body_plan(derive(b, grammar).graph, grammar)
    for _ in range(MAX_TRIES):
        if rng.random() < 0.5:
            i = rng.randrange(1, len(pa.segments) + 1)
            j = rng.randrange(len(pb.segments))
            segs = pa.segments[:i] + pb.segments[j:]
            joints = pa.joints[: i - 1] + (rng.choice(BODY_JOINTS),) + pb.joints[j:]
            child, what = BodyPlan(segs, joints[: len(segs) - 1]), "exchange body segments"
        else:
            donors = [s.legs for s in pb.segments if s.legs]
            if not donors:
                continue
            i = rng.randrange(len(pa.segments))
            child, what = _set_leg(pa, i, rng.choice(donors)), "exchange limbs"
        out = _finish(
            child,
            grammar,
            limits,
            "Crossed design",
            f"Crossover ({what}) of two parents: {child.describe()}.",
        )
        if out is not None:
            return out
    raise GenerationError("no valid crossover found", code="crossover_failed")
