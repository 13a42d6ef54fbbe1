"""The design language: the text form of a design that people and language models read
and write (docs/design-language.md).

A design is a derivation in the grammar, written one step per line; each step names a
rule and the nonterminal it expands, by the stable names the nodes get when they are
created (`body2`, `link3`, edges as `parent->child`), so reading a design never needs
RoboGrammar's hidden node order:

    title: Long-legged walker
    reason: Two leg pairs spread far apart for stability.
    1. make_robot robot => head, body1, tail -- start from the robot symbol
    2. append_body tail => body2
    3. end_head head
    ...

`=> names` after a step lists what it creates; it is optional when parsing (it is
checked when present) and always printed. `-- text` is the step's reason. Lines that
start with `#` are comments. This module is syntax only: `robomorph.shared.design.derive` gives
steps their meaning.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from robomorph.shared.errors import DesignError

MAX_DESIGN_BYTES = 64 * 1024
FORMAT_VERSION = "1"

_STEP = re.compile(
    r"""^(?P<indent>\s*)(?P<num>\d+)\s*[.):]\s*
        (?P<rule>[A-Za-z_][A-Za-z0-9_]*)?
        (?:\s+(?P<target>[A-Za-z_][A-Za-z0-9_]*(?:\s*->\s*[A-Za-z_][A-Za-z0-9_]*)?))?
        (?:\s*=>\s*(?P<created>[^-]*?))?
        \s*(?:--\s*(?P<reason>.*))?$""",
    re.VERBOSE,
)
_HEADER = re.compile(r"^\s*(?P<key>title|reason)\s*:\s?(?P<value>.*)$", re.IGNORECASE)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Step:
    rule: str
    target: str  # a node name, or "parent->child" for an edge
    reason: str | None = None
    # where the step was read from; not part of the design's value
    line: int | None = field(default=None, compare=False, repr=False)
    created: tuple[str, ...] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", _normalise_target(self.target))
        object.__setattr__(self, "reason", _clean(self.reason))

    @property
    def targets_edge(self) -> bool:
        return "->" in self.target


@dataclass(frozen=True)
class Design:
    steps: tuple[Step, ...]
    title: str | None = None
    reason: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", tuple(self.steps))
        object.__setattr__(self, "title", _clean(self.title))
        if self.reason is not None:
            lines = [_clean(r) for r in self.reason.split("\n")]
            object.__setattr__(self, "reason", "\n".join(r for r in lines if r) or None)


def _clean(text: str | None) -> str | None:
    if text is None:
        return None
    text = " ".join(text.split())
    return text or None


def _normalise_target(target: str) -> str:
    return "->".join(part.strip() for part in target.split("->"))


def _excerpt(line: str, column: int) -> str:
    return f"{line}\n{' ' * (column - 1)}^"


def _error(code: str, message: str, lineno: int, column: int, text: str, step=None):
    return DesignError(
        message, code=code, line=lineno, column=column, step=step, excerpt=_excerpt(text, column)
    )


def decode_design_bytes(data: bytes | str, *, max_bytes: int = MAX_DESIGN_BYTES) -> str:
    """Turn raw input into text, refusing oversized and non-UTF-8 input with a typed error."""
    size = len(data.encode("utf-8", "surrogatepass")) if isinstance(data, str) else len(data)
    if size > max_bytes:
        raise DesignError(
            f"design text is {size} bytes; the limit is {max_bytes} bytes",
            code="too_large",
            line=1,
            column=1,
        )
    if isinstance(data, str):
        return data
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise DesignError(
            f"design text is not UTF-8 (byte 0x{data[exc.start]:02x} at offset {exc.start})",
            code="not_utf8",
            line=line,
            column=column,
        ) from None


def parse_design(data: str | bytes, *, max_bytes: int = MAX_DESIGN_BYTES) -> Design:
    """Parse design text. Raises `DesignError` (with line, column and a stable code) for
    anything that is not a well-formed design; never anything else."""
    text = decode_design_bytes(data, max_bytes=max_bytes)
    title: str | None = None
    reasons: list[str] = []
    steps: list[Step] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if "\x00" in line:
            raise _error(
                "bad_character",
                "NUL character in design text",
                lineno,
                line.index("\x00") + 1,
                line,
            )
        header = _HEADER.match(line)
        if header:
            if steps:
                raise _error(
                    "header_after_steps",
                    f"'{header['key']}:' must come before the first step",
                    lineno, 1, line,
                )  # fmt: skip
            if header["key"].lower() == "title":
                title = _clean(header["value"])
            elif _clean(header["value"]):
                reasons.append(_clean(header["value"]))  # type: ignore[arg-type]
            continue
        m = _STEP.match(line)
        if not m:
            column = len(line) - len(line.lstrip()) + 1
            raise _error(
                "bad_line",
                "expected a step like '3. append_body tail' or a 'title:'/'reason:' line",
                lineno, column, line, step=len(steps) + 1,
            )  # fmt: skip
        number = int(m["num"])
        expected = len(steps) + 1
        if number != expected:
            raise _error(
                "step_number", f"step numbered {number}; expected {expected}",
                lineno, m.start("num") + 1, line, step=expected,
            )  # fmt: skip
        if not m["rule"]:
            raise _error(
                "missing_rule", f"step {number} names no rule",
                lineno, m.end("num") + 2, line, step=number,
            )  # fmt: skip
        if not m["target"]:
            raise _error(
                "missing_target",
                f"step {number} ({m['rule']}) names no target: say which nonterminal it expands",
                lineno, m.end("rule") + 1, line, step=number,
            )  # fmt: skip
        created = None
        if m["created"] is not None:
            names = tuple(n.strip() for n in m["created"].split(",") if n.strip())
            for n in names:
                if not _NAME.match(n):
                    raise _error(
                        "bad_name", f"step {number}: {n!r} is not a node name",
                        lineno, m.start("created") + 1, line, step=number,
                    )  # fmt: skip
            created = names
        steps.append(
            Step(
                rule=m["rule"],
                target=_normalise_target(m["target"]),
                reason=_clean(m["reason"]),
                line=lineno,
                created=created,
            )
        )
    if not steps:
        raise DesignError(
            "the design has no steps; start with '1. make_robot robot'",
            code="empty_design",
            line=max(1, len(text.splitlines())),
            column=1,
        )
    return Design(steps=tuple(steps), title=title, reason="\n".join(reasons) or None)


def print_design(design: Design, created: list[tuple[str, ...]] | None = None) -> str:
    """The canonical text of a design. `created` (from a derivation) adds `=> names`."""
    lines: list[str] = []
    if design.title:
        lines.append(f"title: {design.title}")
    if design.reason:
        lines.extend(f"reason: {r}" for r in design.reason.split("\n"))
    for i, step in enumerate(design.steps, start=1):
        text = f"{i}. {step.rule} {step.target}"
        names = created[i - 1] if created is not None else step.created
        if names:
            text += f" => {', '.join(names)}"
        if step.reason:
            text += f" -- {step.reason}"
        lines.append(text)
    return "\n".join(lines) + "\n"
