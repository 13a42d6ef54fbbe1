"""What a chat call returns (`ChatResult`), a client's running tally (`Usage`), error codes.

A failed call is a value, not an exception: a batch of a hundred prompts returns a
hundred results, and the evolution loop decides what a failure means. `raise_for_error`
turns one into a `GenerationError` for callers that want to stop.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from robomorph.shared.errors import GenerationError

# Stable error codes of a failed `ChatResult`.
LLM_AUTH = "llm_auth"  # 401/403: wrong or missing key, no access to the model
LLM_BAD_REQUEST = "llm_bad_request"  # other 4xx: the request itself is wrong
LLM_RATE_LIMITED = "llm_rate_limited"  # 429, after retries
LLM_SERVER_ERROR = "llm_server_error"  # 5xx, after retries
LLM_TIMEOUT = "llm_timeout"  # an attempt ran past `timeout_s` (or 408), after retries
LLM_CONNECTION = "llm_connection"  # could not connect, or the connection dropped
LLM_BUDGET_EXCEEDED = "llm_budget_exceeded"  # the client's budget is spent; not sent
LLM_BAD_REPLY = "llm_bad_reply"  # a 2xx whose body is not a usable completion
LLM_REDIRECT = "llm_redirect"  # a 3xx: not followed, so the key cannot go to another host

RETRYABLE_CODES = frozenset({LLM_RATE_LIMITED, LLM_SERVER_ERROR, LLM_TIMEOUT, LLM_CONNECTION})


class ChatResult(BaseModel):
    """The outcome of one chat call, including all of its retries.

    `attempts` counts HTTP requests sent (0 when the budget stopped the call). Token
    counts are what the provider reported (0 when there was no reply). `cost_usd` is None
    when a reply came but cannot be priced (model not in the price table, or no usage in
    the reply). `latency_s` runs from the first request to the outcome, backoff included,
    excluding any wait for a free concurrency slot before the first request. `status` is
    the HTTP status of the last attempt, None if no response arrived.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    model: str
    text: str | None = None
    finish_reason: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = 0.0
    latency_s: float = 0.0
    attempts: int = 0
    status: int | None = None
    response_id: str | None = None
    error_code: str | None = None
    error_message: str | None = None

    @property
    def ok(self) -> bool:
        return self.error_code is None

    def raise_for_error(self) -> ChatResult:
        """Return self if the call succeeded, else raise its error as a GenerationError."""
        if self.error_code is not None:
            raise GenerationError(self.error_message or self.error_code, code=self.error_code)
        return self


class Usage(BaseModel):
    """A snapshot of what one client has sent and spent so far."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    calls: int = 0
    failed_calls: int = 0
    requests: int = 0  # HTTP requests, retries included
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0  # of priced calls only
    unpriced_calls: int = 0  # replies whose cost is unknown, not in `cost_usd`
