"""The design language and everything that reads or writes designs.

Public API: `parse_design`, `print_design`, `derive`, `validate_design`, `check_design`,
`design_id`, `from_rule_indices`, `to_rule_indices`, `body_plan`, `plan_to_design`,
`sample_design`, `mutate_design`, `crossover_designs`, `canonical_text`.
"""

from robomorph.shared.design.check import DEFAULT_LIMITS, Limits, check_design, validate_design
from robomorph.shared.design.convert import from_rule_indices, parse_rule_indices, to_rule_indices
from robomorph.shared.design.derive import Derivation, derive
from robomorph.shared.design.identity import design_id
from robomorph.shared.design.language import Design, Step, parse_design, print_design
from robomorph.shared.design.operators import (
    crossover_designs,
    mutate_design,
    sample_design,
    sample_designs,
)
from robomorph.shared.design.plan import BodyPlan, Leg, LegLink, Segment, body_plan, plan_to_design


def canonical_text(design: Design) -> str:
    """The canonical printed form, with the names each step creates."""
    return print_design(design, derive(design, require_complete=False).created)


__all__ = [
    "DEFAULT_LIMITS", "BodyPlan", "Derivation", "Design", "Leg", "LegLink", "Limits",
    "Segment", "Step", "body_plan", "canonical_text", "check_design", "crossover_designs",
    "derive", "design_id", "from_rule_indices", "mutate_design", "parse_design",
    "parse_rule_indices", "plan_to_design", "print_design", "sample_design",
    "sample_designs", "to_rule_indices", "validate_design",
]  # fmt: skip
