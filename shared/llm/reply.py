"""Finding the design in a model's reply: `extract_design`.

Models wrap the design in prose, markdown fences, "Reasoning:" sections and sometimes
`<think>` blocks. This module only locates the design text; it does not check rules or
names (the design parser in `robomorph.shared.design` does, with line numbers, so a wrong guess
here becomes a loud parse error rather than a silently different robot).

Heuristics, in order:
1. A fenced block (``` or ~~~, any info string) holding numbered step lines; a
   ```design block wins over others, then one with a step 1, then the last one.
   Prose lines inside the fence before its header/comments or after its last step are
   moved to the reasoning.
2. Otherwise the lines from the header (`title:` / `reason:`) just above the first step
   line to the last step line; prose in between is kept, so the parser can point at it.
   If the numbering restarts at 1, the run starts at the last restart (earlier steps
   were quoted in the reasoning).
3. Otherwise GenerationError(code="unreadable_reply").
Whatever lies outside the design becomes `reasoning`.
"""

from __future__ import annotations

import re
import textwrap
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict

from robomorph.shared.errors import GenerationError

UNREADABLE_REPLY = "unreadable_reply"

# `N. rule_name ...` (or `N) ...`). The rule must be a lower-case identifier: numbered
# prose ("1. A wide stance keeps it upright.") starts with a capital or a plain word.
# Separators as the design parser takes them (`1.`, `1)`, `1:`, spaces optional).
_STEP = re.compile(r"^\s*(?P<num>\d+)\s*[.):]\s*(?P<rule>[a-z_][a-z0-9_]*)(?=\s|$)(?P<rest>.*)$")
_HEADER = re.compile(r"^\s*(?:title|reason)\s*:", re.IGNORECASE)
_COMMENT = re.compile(r"^\s*#")
_FENCE_OPEN = re.compile(r"^ {0,3}(?P<fence>`{3,}|~{3,})\s*(?P<info>[^\s`]*)[^`]*$")
_THINK = re.compile(r"<think>(.*?)(?:</think>|\Z)", re.DOTALL | re.IGNORECASE)
# Label lines like "Reasoning:", "## Design", "**Design:**" carry no content of their own.
_LABEL = re.compile(
    r"^\s*(?P<hash>#+)?\s*[*_]*(?P<label>reasoning|design|robot design|answer)\b[*_]*\s*"
    r"(?P<colon>:)?[*_]*\s*(?P<rest>.*?)\s*$",
    re.IGNORECASE,
)

_EXAMPLE_STEP = "1. make_robot robot => head, body1, tail"
_EXCERPT = 80


class ExtractedDesign(BaseModel):
    """A design text cut out of a reply, the prose around it, and the reply itself."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    design_text: str
    reasoning: str
    raw: str
    found_in: Literal["fenced_block", "plain_lines"]


@dataclass(frozen=True)
class _Fence:
    info: str
    open_line: int
    close_line: int  # index of the closing fence, or len(lines) if the reply was cut off
    body: list[str]


def extract_design(reply_text: str | None) -> ExtractedDesign:
    """The design in `reply_text`, or GenerationError(code="unreadable_reply")."""
    if reply_text is None or not reply_text.strip():
        raise GenerationError("the reply is empty", code=UNREADABLE_REPLY)
    raw = reply_text
    text = raw.replace("\r\n", "\n").replace("\r", "\n")
    thoughts = [match.strip() for match in _THINK.findall(text)]
    visible = _THINK.sub("", text)
    sources = [(visible, thoughts)]
    if thoughts:
        # Reasoning models sometimes put the only copy of the design inside <think>.
        sources.append((_THINK.sub(lambda match: match[1], text), []))

    for source, extra_reasoning in sources:
        found = _find(source.split("\n"))
        if found is not None:
            design_lines, outside, where = found
            prose = [*extra_reasoning, _clean_reasoning(outside)]
            return ExtractedDesign(
                design_text=_tidy(design_lines),
                reasoning="\n\n".join(part for part in prose if part),
                raw=raw,
                found_in=where,
            )
    raise GenerationError(
        f"no design found in the reply: expected numbered steps like {_EXAMPLE_STEP!r}; "
        f"the reply begins {_excerpt(visible or text)!r}",
        code=UNREADABLE_REPLY,
    )


def is_step_line(line: str) -> bool:
    """Whether `line` looks like a design step (a numbered snake_case rule, or arrows)."""
    match = _STEP.match(line)
    if match is None:
        return False
    # A bare lower-case word ("1. make it wide") is prose unless the rule has the
    # language's snake_case shape or the line names what it creates or joins.
    return "_" in match["rule"] or "=>" in match["rest"] or "->" in match["rest"]


def _find(
    lines: list[str],
) -> tuple[list[str], list[str], Literal["fenced_block", "plain_lines"]] | None:
    fence = _best_fence(_fences(lines))
    if fence is not None:
        before, after = lines[: fence.open_line], lines[fence.close_line + 1 :]
        span = _step_span(fence.body, keep_leading_comments=True)
        if span is None:  # a ```design block without recognisable steps: take it whole
            return fence.body, before + after, "fenced_block"
        start, end = span
        body = fence.body
        return (
            body[start : end + 1],
            before + body[:start] + body[end + 1 :] + after,
            "fenced_block",
        )
    span = _step_span(lines, keep_leading_comments=False)
    if span is not None:
        start, end = span
        return lines[start : end + 1], lines[:start] + lines[end + 1 :], "plain_lines"
    return None


def _fences(lines: list[str]) -> list[_Fence]:
    fences: list[_Fence] = []
    index = 0
    while index < len(lines):
        match = _FENCE_OPEN.match(lines[index])
        if match is None:
            index += 1
            continue
        marker = match["fence"]
        close = index + 1
        while close < len(lines) and not _closes(lines[close], marker):
            close += 1
        fences.append(_Fence(match["info"].lower(), index, close, lines[index + 1 : close]))
        index = close + 1
    return fences


def _closes(line: str, marker: str) -> bool:
    stripped = line.strip()
    return (
        len(stripped) >= len(marker)
        and set(stripped) == {marker[0]}
        and len(line) - len(line.lstrip(" ")) <= 3
    )


def _best_fence(fences: list[_Fence]) -> _Fence | None:
    ranked = []
    for position, fence in enumerate(fences):
        numbers = [_step_number(line) for line in fence.body if is_step_line(line)]
        tagged = fence.info == "design"
        # An explicit ```design block is the model telling us where the design is, even
        # if its steps are malformed; the parser will say how.
        if numbers or (tagged and any(line.strip() for line in fence.body)):
            # The prompt asks for the final design last, so among complete designs
            # (those with a step 1) the last wins; fragments quoted while reasoning lose.
            ranked.append((tagged, 1 in numbers, position, fence))
    if not ranked:
        return None
    return max(ranked, key=lambda entry: entry[:3])[3]


def _step_span(lines: list[str], *, keep_leading_comments: bool) -> tuple[int, int] | None:
    """First and last line index of the design in `lines`, or None if it has no steps."""
    steps = [index for index, line in enumerate(lines) if is_step_line(line)]
    if not steps:
        return None
    # Step numbers restart only where a new design starts (a design has one step 1), so
    # steps quoted while reasoning, before the final design, are left out.
    restarts = [index for index in steps if _step_number(lines[index]) == 1]
    start = restarts[-1] if restarts else steps[0]
    end = steps[-1]
    # Climb over the header block directly above the first step (comments and blank
    # lines may sit between); a "reason:" further up in the prose is not the header.
    # In plain prose a "# Design" line above is a markdown heading, so it stays behind.
    index = start - 1
    while index >= 0:
        line = lines[index]
        if _HEADER.match(line) or (keep_leading_comments and _COMMENT.match(line)):
            start = index
        elif line.strip() and not _COMMENT.match(line):
            break
        index -= 1
    # A last step with a plain one-word rule ("9. finish body3") still belongs if it
    # continues the numbering.
    number = _step_number(lines[end])
    index = end + 1
    while index < len(lines):
        line = lines[index]
        if _step_number(line) == number + 1:
            number, end = number + 1, index
        elif line.strip() and not _COMMENT.match(line):
            break
        index += 1
    return start, end


def _step_number(line: str) -> int | None:
    match = _STEP.match(line)
    return None if match is None else int(match["num"])


def _tidy(lines: list[str]) -> str:
    """Dedent, drop surrounding blank lines, end with one newline."""
    body = textwrap.dedent("\n".join(line.rstrip() for line in lines)).strip("\n")
    return body + "\n"


def _clean_reasoning(lines: list[str]) -> str:
    """The prose outside the design, without bare "Reasoning:" / "## Design" labels."""
    kept: list[str] = []
    for line in lines:
        label = _LABEL.match(line)
        if label is not None and (label["colon"] or label["hash"] or not label["rest"]):
            if not label["rest"]:
                continue
            line = label["rest"]
        kept.append(line.rstrip())
    return re.sub(r"\n{3,}", "\n\n", "\n".join(kept).strip())


def _excerpt(text: str) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= _EXCERPT else flat[: _EXCERPT - 3] + "..."
