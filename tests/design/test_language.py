"""The design language: parser, printer, conversion, ids and the checker."""

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robomorph.shared.design import (
    Design,
    Step,
    canonical_text,
    derive,
    design_id,
    from_rule_indices,
    parse_design,
    parse_rule_indices,
    print_design,
    to_rule_indices,
    validate_design,
)
from robomorph.shared.design.check import Limits
from robomorph.shared.errors import DesignError
from tests.conftest import ROBOGRAMMAR_DESIGNS

QUADRUPED = """\
title: Two-pair walker
reason: A short body with a leg pair at each end.
# comments are ignored
1. make_robot robot => head, body1, tail -- start
2. append_body tail => body2
3. end_head head
4. end_tail tail
5. make_body_with_legs body1 => mount1, link1, limb1 -- front legs
6. end_limb limb1
7. make_normal_limb_link link1
8. make_swing_limb_joint mount1->link1
9. make_body_with_legs body2 => mount2, link2, limb2 -- back legs
10. end_limb limb2
11. make_long_limb_link link2
12. make_obtuse_lift_limb_joint mount2->link2
13. make_roll_body_joint body1->body2
"""


def test_parse_reads_header_steps_and_reasons():
    d = parse_design(QUADRUPED)
    assert d.title == "Two-pair walker"
    assert d.reason == "A short body with a leg pair at each end."
    assert len(d.steps) == 13
    assert d.steps[4] == Step("make_body_with_legs", "body1", "front legs")
    assert d.steps[7].target == "mount1->link1"
    assert d.steps[0].line == 4


def test_print_then_parse_is_identity():
    d = parse_design(QUADRUPED)
    assert parse_design(print_design(d)) == d
    assert parse_design(canonical_text(d)) == d


@pytest.mark.parametrize("name", sorted(ROBOGRAMMAR_DESIGNS))
def test_robogrammar_sequences_convert_both_ways(name):
    seq = ROBOGRAMMAR_DESIGNS[name]
    design = from_rule_indices(seq)
    assert to_rule_indices(design) == seq
    text = canonical_text(design)
    assert to_rule_indices(parse_design(text)) == seq
    validate_design(design)


def test_design_id_ignores_format_comments_reasons_and_independent_order():
    d = parse_design(QUADRUPED)
    base = design_id(derive(d).graph)
    noisy = "\n\n# another comment\n" + QUADRUPED.replace(" -- front legs", " -- other words")
    assert design_id(derive(parse_design(noisy)).graph) == base
    # steps 11-12 (back leg) and 13 (body joint) commute: move the body joint earlier
    steps = list(d.steps)
    reordered = steps[:10] + [steps[12], steps[10], steps[11]]
    assert design_id(derive(Design(tuple(reordered))).graph) == base
    # a real change gives another id
    changed = QUADRUPED.replace("make_long_limb_link link2", "make_normal_limb_link link2")
    assert design_id(derive(parse_design(changed)).graph) != base


def test_canonical_form_of_a_robogrammar_design_keeps_its_id():
    from robomorph.shared.design import body_plan, plan_to_design

    d = derive(from_rule_indices(ROBOGRAMMAR_DESIGNS["flat"]))
    canon = plan_to_design(body_plan(d.graph))
    assert design_id(derive(canon).graph) == design_id(d.graph)
    assert to_rule_indices(canon)  # expressible as RoboGrammar indices


def test_rule_index_text_parsing():
    assert parse_rule_indices("[0, 7, 1,13]") == [0, 7, 1, 13]
    with pytest.raises(DesignError) as info:
        parse_rule_indices("0, 7, x")
    assert info.value.code == "bad_rule_index"


def _error(text, **kw) -> DesignError:
    with pytest.raises(DesignError) as info:
        validate_design(parse_design(text), **kw)
    return info.value


def test_unknown_rule_names_line_and_valid_rules():
    err = _error(QUADRUPED.replace("append_body tail", "append_bod tail"))
    assert (err.code, err.line, err.step) == ("unknown_rule", 5, 2)
    assert "append_body" in err.message


def test_inapplicable_step_names_valid_targets():
    err = _error(
        QUADRUPED.replace("7. make_normal_limb_link link1", "7. make_normal_limb_link body2")
    )
    assert err.code == "inapplicable_step"
    assert err.line == 10
    assert "link1" in err.message  # what make_normal_limb_link can expand


def test_unknown_target():
    err = _error(QUADRUPED.replace("end_limb limb1", "end_limb limb9"))
    assert err.code == "unknown_target" and "limb1" in err.message


def test_created_names_are_checked():
    err = _error(QUADRUPED.replace("=> body2", "=> body7"))
    assert err.code == "created_mismatch" and "body2" in err.message


def test_incomplete_derivation_lists_what_is_left():
    lines = QUADRUPED.splitlines()[:-1]
    err = _error("\n".join(lines))
    assert err.code == "incomplete_derivation"
    assert "body1->body2" in err.message


def test_truncated_text():
    err = _error(QUADRUPED[: QUADRUPED.index("make_obtuse") + 6])
    assert err.code in ("unknown_rule", "missing_target")
    assert err.line == 15


@pytest.mark.parametrize(
    "data,code",
    [
        ("", "empty_design"),
        ("# only a comment\n\n", "empty_design"),
        ("1. make_robot robot\n3. end_head head\n", "step_number"),
        ("1. make_robot\n", "missing_target"),
        ("hello world\n", "bad_line"),
        ("1. make_robot robot\ntitle: late\n", "header_after_steps"),
        (b"1. make_robot \xff\xfe robot\n", "not_utf8"),
        ("1. make_robot robot\n" * 600_000, "too_large"),  # about 12 MB
    ],
)
def test_malformed_input_is_a_typed_error_with_a_line(data, code):
    with pytest.raises(DesignError) as info:
        parse_design(data)
    assert info.value.code == code
    assert info.value.line is not None and info.value.line >= 1
    assert info.value.one_line().startswith("line ")


def test_limits_are_enforced():
    d = from_rule_indices(ROBOGRAMMAR_DESIGNS["flat"])  # 36 rules
    with pytest.raises(DesignError) as info:
        validate_design(d, limits=Limits(max_steps=30))
    assert info.value.code == "too_many_steps"
    with pytest.raises(DesignError) as info:
        validate_design(d, limits=Limits(max_joints=3))
    assert info.value.code == "too_many_joints"
    with pytest.raises(DesignError) as info:
        validate_design(d, limits=Limits(max_links=5))
    assert info.value.code == "too_many_links"


def test_a_robot_without_actuated_joints_is_rejected():
    text = (
        "1. make_robot robot\n2. end_head head\n3. end_tail tail\n4. make_body_without_legs body1\n"
    )
    err = _error(text)
    assert err.code == "no_actuated_joint"


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=400), st.binary(max_size=400)))
def test_parser_raises_only_its_typed_error(data):
    try:
        design = parse_design(data)
    except DesignError:
        return
    try:
        validate_design(design)
    except DesignError:
        pass


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_rule_soups_give_typed_errors_or_designs(seed):
    rng = random.Random(seed)
    seq = [rng.randrange(21) for _ in range(rng.randrange(1, 30))]
    try:
        design = from_rule_indices(seq)
    except DesignError as exc:
        assert exc.code in ("inapplicable_step", "unknown_rule")
        return
    assert to_rule_indices(design) == seq
