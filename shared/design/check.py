"""The design checker: every step applicable, the derivation complete, and limits.

`check_design` returns problems (empty list: valid); `validate_design` raises the first.
Limits follow RoboGrammar's search (at most 40 rule applications) plus caps on links and
joints so that one design cannot blow up simulation cost.
"""

from __future__ import annotations

from dataclasses import dataclass

from robomorph.shared.design.derive import Derivation, derive
from robomorph.shared.design.language import Design
from robomorph.shared.errors import DesignError
from robomorph.shared.grammar import Grammar, build_links


@dataclass(frozen=True)
class Limits:
    max_steps: int = 40
    max_links: int = 48
    max_joints: int = 32
    min_actuated: int = 1


DEFAULT_LIMITS = Limits()


def check_design(
    design: Design, grammar: Grammar | None = None, limits: Limits = DEFAULT_LIMITS
) -> list[DesignError]:
    try:
        validate_design(design, grammar, limits)
    except DesignError as exc:
        return [exc]
    return []


def validate_design(
    design: Design, grammar: Grammar | None = None, limits: Limits = DEFAULT_LIMITS
) -> Derivation:
    """The derivation of a valid design; `DesignError` naming the first problem otherwise."""
    if len(design.steps) > limits.max_steps:
        step = design.steps[limits.max_steps]
        raise DesignError(
            f"the design has {len(design.steps)} steps; at most {limits.max_steps} rule "
            "applications are allowed",
            code="too_many_steps", line=step.line, column=1, step=limits.max_steps + 1,
        )  # fmt: skip
    derivation = derive(design, grammar)
    links = build_links(derivation.graph)
    hinges = sum(1 for link in links if link.actuated)
    if len(links) > limits.max_links:
        raise DesignError(
            f"the robot has {len(links)} links; at most {limits.max_links} are allowed",
            code="too_many_links",
        )
    if hinges > limits.max_joints:
        raise DesignError(
            f"the robot has {hinges} actuated joints; at most {limits.max_joints} are allowed",
            code="too_many_joints",
        )
    if hinges < limits.min_actuated:
        raise DesignError(
            "the robot has no actuated joint, so no controller can move it: make at least "
            "one body or limb joint a hinge (any joint rule except make_fixed_body_joint)",
            code="no_actuated_joint",
        )
    return derivation
