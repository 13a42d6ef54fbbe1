"""LLM client settings (`LLMConfig`), the price table and cost arithmetic.

The API key is deliberately not a setting: it is read from `OPENAI_API_KEY` when a
`ChatClient` is built (see `robomorph.shared.llm.secret`), so a config can be logged, stored with a
run or sent to a worker without carrying a credential.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_BASE_URL = "https://api.openai.com/v1"
BASE_URL_ENV = "OPENAI_BASE_URL"

# The chat format's tokens around each message and before the reply (OpenAI's: 3-4).
TOKENS_PER_MESSAGE = 16

# USD per million (input, output) tokens.
DEFAULT_PRICES: dict[str, tuple[float, float]] = {
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
    "gpt-4": (30.0, 60.0),
    "o1-mini": (3.0, 12.0),
}

# Dated snapshots ("gpt-4o-2024-08-06") cost what their alias costs. Only this exact
# suffix is stripped: a prefix match would price "gpt-4-turbo" as "gpt-4".
_SNAPSHOT_SUFFIX = re.compile(r"-\d{4}-\d{2}-\d{2}$")


class LLMConfig(BaseModel):
    """How to reach an OpenAI-compatible chat-completions endpoint, and how hard to try."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    model: str = Field(default="gpt-4o", min_length=1)
    # Left at the default, the `OPENAI_BASE_URL` environment variable may override it.
    base_url: str = Field(default=DEFAULT_BASE_URL, min_length=1)
    temperature: float = Field(default=1.0, ge=0.0, le=2.0)
    max_tokens: int = Field(default=2000, ge=1)
    # Wall-clock limit of one HTTP attempt (connect, send, wait, read), in seconds.
    timeout_s: float = Field(default=60.0, gt=0.0)
    # Retries after the first attempt, so at most `max_retries + 1` requests per call.
    max_retries: int = Field(default=5, ge=0)
    backoff_base_s: float = Field(default=1.0, ge=0.0)
    # Caps both the jittered backoff and a server's `Retry-After`.
    backoff_cap_s: float = Field(default=30.0, ge=0.0)
    # Requests in flight at once, per client.
    max_concurrency: int = Field(default=8, ge=1)
    # The most a client may spend: a request is sent only if the most it can cost
    # (`call_cost_bound`) fits what is left; None means no cap.
    budget_usd: float | None = Field(default=None, ge=0.0)
    prices: dict[str, tuple[float, float]] = Field(default_factory=lambda: dict(DEFAULT_PRICES))


def price_of(model: str, prices: Mapping[str, tuple[float, float]]) -> tuple[float, float] | None:
    """(input, output) USD per million tokens for `model`, or None if the table lacks it."""
    if model in prices:
        return prices[model]
    alias = _SNAPSHOT_SUFFIX.sub("", model)
    return prices.get(alias)


def cost_usd(
    model: str,
    prompt_tokens: int,
    completion_tokens: int,
    prices: Mapping[str, tuple[float, float]],
) -> float | None:
    """What a call cost in USD, or None when the model has no price (never an error)."""
    price = price_of(model, prices)
    if price is None:
        return None
    per_input, per_output = price
    return (prompt_tokens * per_input + completion_tokens * per_output) / 1_000_000


def prompt_token_bound(messages: Sequence[Mapping[str, Any]]) -> int:
    """The most input tokens `messages` can be: a byte-level BPE token (OpenAI's) is at
    least one byte of the text, plus `TOKENS_PER_MESSAGE` of chat format each and once."""
    text = sum(len(str(m.get("content") or "").encode()) for m in messages)
    return text + TOKENS_PER_MESSAGE * (len(messages) + 1)


def call_cost_bound(config: LLMConfig, messages: Sequence[Mapping[str, Any]]) -> float | None:
    """The most one request of `messages` can cost in USD: every byte a prompt token and
    a reply of `max_tokens`; None when the model has no price."""
    return cost_usd(config.model, prompt_token_bound(messages), config.max_tokens, config.prices)


def resolve_base_url(config: LLMConfig, environ: Mapping[str, str]) -> str:
    """The endpoint root to use: an explicit config value wins over `OPENAI_BASE_URL`."""
    url = config.base_url
    if url == DEFAULT_BASE_URL:
        url = environ.get(BASE_URL_ENV, "").strip() or url
    return url.rstrip("/")
