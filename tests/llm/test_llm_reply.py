"""extract_design: finding the design text in the many shapes of a model's reply."""

from __future__ import annotations

import pytest
from fake_openai import GOOD_DESIGN

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm import extract_design, is_step_line

pytestmark = pytest.mark.timeout(15)

STEPS = """1. make_robot robot => head, body1, tail -- start from the robot symbol
2. append_body tail => body2
3. end_head head
"""


def test_a_bare_design_is_taken_as_is():
    extracted = extract_design(GOOD_DESIGN)
    assert extracted.design_text == GOOD_DESIGN
    assert extracted.reasoning == "" and extracted.raw == GOOD_DESIGN
    assert extracted.found_in == "plain_lines"


@pytest.mark.parametrize("info", ["design", "text", "", "robot", "Design"])
def test_fenced_designs_with_any_info_string(info):
    reply = f"Here you go:\n\n```{info}\n{GOOD_DESIGN}```\n\nThe wide stance helps."
    extracted = extract_design(reply)
    assert extracted.design_text == GOOD_DESIGN
    assert extracted.reasoning == "Here you go:\n\nThe wide stance helps."
    assert extracted.found_in == "fenced_block"


def test_tilde_fences_and_crlf_line_ends():
    reply = "Design below.\r\n~~~\r\n" + STEPS.replace("\n", "\r\n") + "~~~\r\n"
    extracted = extract_design(reply)
    assert extracted.design_text == STEPS and extracted.reasoning == "Design below."


def test_a_reasoning_section_with_numbered_points_is_not_the_design():
    reply = f"""Reasoning:
1. A wide stance keeps the robot upright.
2. Four legs share the load.

Design:
{GOOD_DESIGN}"""
    extracted = extract_design(reply)
    assert extracted.design_text == GOOD_DESIGN
    assert extracted.reasoning == (
        "1. A wide stance keeps the robot upright.\n2. Four legs share the load."
    )


def test_markdown_headings_and_bold_labels_are_dropped_from_reasoning():
    reply = f"## Reasoning\nLong legs.\n\n**Design:**\n\n```\n{STEPS}```"
    extracted = extract_design(reply)
    assert extracted.design_text == STEPS and extracted.reasoning == "Long legs."


def test_inline_reasoning_label_keeps_its_text():
    extracted = extract_design(f"Reasoning: it must be stable.\n\n{STEPS}")
    assert extracted.reasoning == "it must be stable."


def test_a_design_fence_wins_over_other_code_blocks():
    reply = (
        f"```python\nprint('1. make_robot robot')\n```\n```design\n{STEPS}```\n```json\n{{}}\n```"
    )
    assert extract_design(reply).design_text == STEPS


def test_among_fences_a_complete_design_beats_fragments_and_the_last_one_wins():
    fragment = "4. make_body_with_legs body1 => mount1, link1, limb1\n"
    reply = f"Step 4 will be:\n```design\n{fragment}```\nFull:\n```design\n{STEPS}```\nSo:\n```\n{fragment}```"
    assert extract_design(reply).design_text == STEPS
    revised = STEPS.replace("end_head head", "end_tail tail")
    reply = f"Draft:\n```\n{STEPS}```\nFixed:\n```\n{revised}```"
    assert extract_design(reply).design_text == revised


def test_steps_quoted_while_reasoning_are_left_out_of_a_plain_design():
    reply = f"""Let me go through the rules.
1. make_robot robot => head, body1, tail -- the start
2. append_body tail => body2 -- one more segment
That gives a long body. Final design:

{GOOD_DESIGN}"""
    extracted = extract_design(reply)
    assert extracted.design_text == GOOD_DESIGN
    assert "2. append_body tail => body2 -- one more segment" in extracted.reasoning


def test_a_design_fence_without_steps_is_still_handed_to_the_parser():
    extracted = extract_design("```design\ntitle: Empty\nmake robot\n```")
    assert extracted.design_text == "title: Empty\nmake robot\n"


def test_prose_inside_a_fence_around_the_design_goes_to_reasoning():
    reply = f"```\nHere is my design:\n\n# a comment\n{GOOD_DESIGN}\nThat is all.\n```"
    extracted = extract_design(reply)
    assert extracted.design_text == "# a comment\n" + GOOD_DESIGN
    assert extracted.reasoning == "Here is my design:\n\nThat is all."


def test_a_reply_cut_off_inside_its_fence():
    extracted = extract_design(f"Sure!\n```design\n{STEPS}4. append_bo")
    assert extracted.design_text.startswith(STEPS)
    assert extracted.design_text.endswith("4. append_bo\n")


def test_unfenced_design_runs_from_its_header_to_its_last_step():
    reply = f"""I considered many options.
reason: this prose line is far from the design and is not its header.

After thinking it over, here it is.

{GOOD_DESIGN}
Let me know if you want changes."""
    extracted = extract_design(reply)
    assert extracted.design_text == GOOD_DESIGN
    assert extracted.reasoning.startswith("I considered many options.\nreason: this prose")
    assert extracted.reasoning.endswith("Let me know if you want changes.")


def test_prose_between_steps_is_kept_for_the_parser_to_report():
    reply = (
        "1. make_robot robot => head, body1, tail\nNow the tail:\n2. append_body tail => body2\n"
    )
    assert extract_design(reply).design_text == reply


def test_a_last_step_with_a_plain_rule_name_continues_the_numbering():
    reply = f"{STEPS}4. finish body2\n5. stop\n\nDone. 7. later"
    design = extract_design(reply).design_text
    assert design == STEPS + "4. finish body2\n5. stop\n"


def test_comments_and_blank_lines_inside_the_design_are_kept():
    body = "title: T\n\n# front\n1. make_robot robot => head, body1, tail\n\n# back\n2. end_head head\n"
    assert extract_design(body).design_text == body


def test_indented_designs_are_dedented():
    indented = "".join(f"    {line}\n" for line in STEPS.splitlines())
    assert extract_design(f"Design:\n{indented}").design_text == STEPS


def test_think_blocks_become_reasoning():
    reply = f"<think>Legs wide? Yes.</think>\n{STEPS}"
    extracted = extract_design(reply)
    assert extracted.design_text == STEPS and extracted.reasoning == "Legs wide? Yes."


def test_a_design_only_inside_think_is_still_found():
    extracted = extract_design(f"<think>\n{STEPS}</think>\nOK.")
    assert extracted.design_text == STEPS


@pytest.mark.parametrize(
    "reply",
    [
        None,
        "",
        "   \n ",
        "I'm sorry, I can't help with that.",
        "1. Make the body wide.\n2. Add four legs.\n3. done",
        "```python\nprint('hello')\n```",
    ],
)
def test_replies_without_a_design_are_unreadable(reply):
    with pytest.raises(GenerationError) as caught:
        extract_design(reply)
    assert caught.value.code == "unreadable_reply"


def test_the_unreadable_message_quotes_the_start_of_the_reply():
    with pytest.raises(GenerationError) as caught:
        extract_design("I'm sorry, Dave. " * 20)
    message = caught.value.message
    assert "I'm sorry, Dave." in message and "1. make_robot" in message and len(message) < 300


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("1. make_robot robot => head", True),
        ("12) append_body tail => body2", True),
        ("  3. end_head head", True),
        ("5. connect a->b", True),
        ("4. finish body2", False),
        ("1. A wide stance keeps it upright.", False),
        ("1.make_robot robot", True),
        ("2: append_body tail", True),
        ("10:30 meeting", False),
        ("title: x", False),
        ("# 1. make_robot", False),
    ],
)
def test_step_lines(line, expected):
    assert is_step_line(line) is expected
