"""The prompt: generated from the grammar, the paper's instruction, few-shots, records."""

from __future__ import annotations

import re
from importlib import resources

from robomorph.shared.design import parse_design, validate_design
from robomorph.shared.evolution import (
    PROMPT_VERSION,
    FewShot,
    build_messages,
    build_prompt,
    build_system_prompt,
    build_user_prompt,
)
from robomorph.shared.evolution.prompts import build_repair_prompt

PAPER_INSTRUCTION = (
    "Your task is to design a single robot. Use the examples provided to guide your "
    "reasoning and explain your design step by step."
)

SHOT = FewShot(
    design_text="1. make_robot robot => head, body1, tail\n",
    reasoning="Start small.",
    fitness=1.23456,
    design_id="d1",
)


def test_system_prompt_lists_every_rule_with_its_target_and_summary(grammar):
    text = build_system_prompt(grammar)
    for rule in grammar.rules:
        line = next(x for x in text.splitlines() if x.startswith(f"- {rule.name} — "))
        assert rule.focus_label in line and rule.summary in line
    assert grammar.id in text
    assert "Creates: head, bodyN, tail." in text  # what make_robot creates
    assert "Creates: wheelN." in text


def test_system_prompt_explains_the_format_and_asks_for_reasoning_and_a_design_block(grammar):
    text = build_system_prompt(grammar)
    for needle in ("title:", "reason:", "=>", "--", "parent->child", "body1", "mount1",
                   "link1", "limb1", "wheel1", "`head` and `tail`", "step by step", "```design"):  # fmt: skip
        assert needle in text, needle


def test_system_prompt_example_is_a_valid_design(grammar):
    text = build_system_prompt(grammar)
    example = re.search(r"```design\n(.*?)```", text, re.DOTALL)
    assert example is not None
    validate_design(parse_design(example.group(1)), grammar)


def test_user_prompt_is_the_papers_fixed_instruction():
    assert build_user_prompt() == PAPER_INSTRUCTION


def test_zero_shot_messages_are_system_then_the_instruction(grammar):
    messages = build_messages(grammar, [], with_fitness=False)
    assert [m["role"] for m in messages] == ["system", "user"]
    assert messages[0]["content"] == build_system_prompt(grammar)
    assert messages[1]["content"] == PAPER_INSTRUCTION


def test_few_shots_carry_design_and_reasoning_and_fitness_only_when_asked(grammar):
    without = build_messages(grammar, [SHOT, SHOT], with_fitness=False)[1]["content"]
    assert "### Example 2" in without and "Start small." in without
    assert "```design\n1. make_robot robot => head, body1, tail\n```" in without
    assert "1.2346" not in without and "Fitness" not in without
    assert without.endswith(PAPER_INSTRUCTION)
    with_fitness = build_messages(grammar, [SHOT], with_fitness=True)[1]["content"]
    assert "Fitness: 1.2346" in with_fitness
    unevaluated = SHOT.model_copy(update={"fitness": None})
    assert "Fitness" not in build_messages(grammar, [unevaluated], with_fitness=True)[1]["content"]


def test_prompt_records_version_messages_and_a_content_hash(grammar):
    a = build_prompt(grammar, [SHOT], with_fitness=False)
    assert a.version == PROMPT_VERSION and a.as_messages() == build_messages(
        grammar, [SHOT], with_fitness=False
    )
    assert a == build_prompt(grammar, [SHOT], with_fitness=False)
    assert a.hash != build_prompt(grammar, [], with_fitness=False).hash
    assert a.hash != build_prompt(grammar, [SHOT], with_fitness=True).hash
    assert "===== system =====" in a.render() and "===== user =====" in a.render()


def test_repair_prompt_appends_the_reply_and_the_checkers_error(grammar):
    prompt = build_prompt(grammar, [], with_fitness=False)
    repair = build_repair_prompt(prompt, "my reply", "line 2: unknown_rule: no rule", "2. fly\n^")
    roles = [m["role"] for m in repair.as_messages()]
    assert roles == ["system", "user", "assistant", "user"]
    assert repair.messages[2].content == "my reply"
    assert "unknown_rule" in repair.messages[3].content and "2. fly" in repair.messages[3].content
    assert repair.version.startswith(PROMPT_VERSION + "+repair")


def test_templates_are_packaged_files():
    folder = resources.files("robomorph.shared.evolution") / "prompts"
    for name in ("system", "user", "fewshot", "fewshots", "repair"):
        assert (folder / f"{name}.{PROMPT_VERSION}.txt").is_file()
