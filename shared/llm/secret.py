"""The API key: read from the environment, hidden from repr, scrubbed from text.

The key lives only inside an `ApiKey` held privately by a client, read from the variable
its endpoint names (`OPENAI_API_KEY` unless `ROBOMORPH_LLM_ENDPOINTS` says otherwise). Everything the client
says outward (results, error messages, log lines) passes through `ApiKey.redact`, because
providers do echo keys back in error bodies ("Incorrect API key provided: sk-...").
"""

from __future__ import annotations

from collections.abc import Mapping

from robomorph.shared.errors import GenerationError

API_KEY_ENV = "OPENAI_API_KEY"
REDACTED = "[REDACTED]"


class ApiKey:
    """A credential that never shows itself in repr, str, or pickles."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        if not value:
            raise GenerationError("the API key is empty", code="llm_no_api_key")
        self._value = value

    @classmethod
    def from_env(cls, environ: Mapping[str, str], name: str = API_KEY_ENV) -> ApiKey:
        """Read the key from the variable `name`; a missing or blank variable is an error."""
        value = environ.get(name, "").strip()
        if not value:
            raise GenerationError(
                f"no API key: set the {name} environment variable", code="llm_no_api_key"
            )
        return cls(value)

    def authorization(self) -> str:
        """The `Authorization` header value; the only way the key leaves this object."""
        return f"Bearer {self._value}"

    def redact(self, text: str) -> str:
        """`text` with every occurrence of the key replaced by a marker."""
        return text.replace(self._value, REDACTED)

    def __repr__(self) -> str:
        return f"ApiKey({REDACTED})"

    __str__ = __repr__

    def __reduce__(self) -> object:
        # A pickled client config must not smuggle the key to another process.
        raise TypeError("an ApiKey cannot be pickled")
