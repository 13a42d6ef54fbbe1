"""compile_design: the design layer on top of compile_links."""

import mujoco
import pytest

from robomorph.shared.compiler import CompileOptions, compile_design, compile_for_evaluation
from robomorph.shared.design import Design, from_rule_indices, parse_design
from robomorph.shared.errors import DesignError
from tests.conftest import ROBOGRAMMAR_DESIGNS
from tests.design.test_language import QUADRUPED


@pytest.mark.parametrize("name", sorted(ROBOGRAMMAR_DESIGNS))
def test_published_designs_compile_and_load(name):
    xml = compile_design(
        from_rule_indices(ROBOGRAMMAR_DESIGNS[name]), name if name != "gap" else "gap"
    )
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.nu > 0


def test_same_robot_same_xml():
    d = parse_design(QUADRUPED)
    steps = list(d.steps)
    reordered = Design(
        tuple(steps[:10] + [steps[12], steps[10], steps[11]]), title="other", reason="words"
    )
    for collisions in (False, True):
        opts = CompileOptions(self_collisions=collisions)
        assert compile_design(d, "ridged", opts) == compile_design(reordered, "ridged", opts)


def test_no_design_text_reaches_the_xml():
    evil = '"><include file="/etc/passwd"/></mujoco><!--'
    text = QUADRUPED.replace("title: Two-pair walker", f"title: {evil}").replace(
        "-- front legs", f"-- {evil}"
    )
    xml = compile_design(parse_design(text), "flat")
    assert "passwd" not in xml and "<include" not in xml and "Two-pair" not in xml
    mujoco.MjModel.from_xml_string(xml)


def test_invalid_design_is_a_design_error():
    with pytest.raises(DesignError):
        compile_design(parse_design("1. make_robot robot\n"), "flat")


def test_the_evaluation_pair_is_training_without_and_evaluation_with_self_collisions():
    design = parse_design(QUADRUPED)
    train, evaluation = compile_for_evaluation(design, "frozen")
    assert train == compile_design(design, "frozen", CompileOptions(self_collisions=False))
    assert evaluation == compile_design(design, "frozen", CompileOptions(self_collisions=True))
    assert train != evaluation
