"""The project's error family: one root with a stable `code`, a few subclasses.

Codes are stable strings (`unknown_rule`, `inapplicable_step`, ...) so that the API,
the CLI and an LLM repair prompt can all act on them. Messages name the offending input
and, where there are any, the valid choices.
"""

from __future__ import annotations


class RoboMorphError(Exception):
    """Root of every error this project raises on purpose."""

    code: str = "error"

    def __init__(self, message: str, *, code: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code

    def one_line(self) -> str:
        return f"{self.code}: {self.message}"


class GrammarError(RoboMorphError):
    """A grammar data file is malformed, or a derivation breaks the grammar."""

    code = "grammar_error"


class DesignError(RoboMorphError):
    """A design text is malformed or describes no valid robot.

    `line` and `column` are 1-based and point into the design text when known.
    """

    code = "design_error"

    def __init__(
        self,
        message: str,
        *,
        code: str | None = None,
        line: int | None = None,
        column: int | None = None,
        step: int | None = None,
        excerpt: str | None = None,
    ) -> None:
        super().__init__(message, code=code)
        self.line = line
        self.column = column
        self.step = step
        self.excerpt = excerpt

    def one_line(self) -> str:
        where = ""
        if self.line is not None:
            where = f"line {self.line}"
            if self.column is not None:
                where += f", column {self.column}"
            where += ": "
        return f"{where}{self.code}: {self.message}"

    def to_dict(self) -> dict[str, object]:
        return {
            "code": self.code,
            "message": self.message,
            "line": self.line,
            "column": self.column,
            "step": self.step,
        }


class CompileError(RoboMorphError):
    """A design cannot be turned into a MuJoCo model (or MuJoCo/MJX rejects it)."""

    code = "compile_error"


class SimulationError(RoboMorphError):
    """Training or evaluation failed: NaN state, timeout, out of memory, ..."""

    code = "simulation_error"


class GenerationError(RoboMorphError):
    """A design generator (LLM or offline) could not produce a design."""

    code = "generation_error"


class NotFoundError(RoboMorphError):
    """A named thing (terrain, preset, controller, run, design) does not exist."""

    code = "not_found"


class ProtocolError(RoboMorphError):
    """A worker <-> coordinator message is of another protocol version, or malformed."""

    code = "protocol_mismatch"
