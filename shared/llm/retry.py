"""Retry policy for chat calls: which failures to retry, how long to wait, the time bound.

Pure functions; the client (`robomorph.shared.llm.client`) does the sleeping. Backoff is
exponential with full jitter (a uniform draw in [0, min(cap, base * 2**n)]), so a burst
of clients that hit a 429 together do not come back together. A server's `Retry-After`
on 429/503 replaces the draw, still capped so a hostile or buggy header cannot stall us.
"""

from __future__ import annotations

import random
import time
from collections.abc import Mapping
from email.utils import parsedate_to_datetime

from robomorph.shared.llm.config import LLMConfig
from robomorph.shared.llm.result import (
    LLM_AUTH,
    LLM_BAD_REQUEST,
    LLM_RATE_LIMITED,
    LLM_SERVER_ERROR,
    LLM_TIMEOUT,
    RETRYABLE_CODES,
)

# Only these statuses carry a Retry-After we act on (RFC 9110 defines it for 503 and 3xx;
# OpenAI and most gateways send it with 429).
RETRY_AFTER_STATUSES = frozenset({429, 503})


def code_for_status(status: int) -> str:
    """The error code of a non-2xx HTTP status."""
    if status in (401, 403):
        return LLM_AUTH
    if status == 408:
        return LLM_TIMEOUT
    if status == 429:
        return LLM_RATE_LIMITED
    if status >= 500:
        return LLM_SERVER_ERROR
    return LLM_BAD_REQUEST


def is_retryable(error_code: str) -> bool:
    """Whether a failure with this code may succeed if sent again unchanged."""
    return error_code in RETRYABLE_CODES


def parse_retry_after(headers: Mapping[str, str], *, now: float | None = None) -> float | None:
    """Seconds the server asks us to wait, or None if it does not say (or says nonsense).

    Reads OpenAI's `retry-after-ms` first, then `Retry-After` as seconds or an HTTP date.
    `headers` must be case-insensitive (httpx.Headers) or lower-cased.
    """
    millis = headers.get("retry-after-ms")
    if millis is not None:
        try:
            return _non_negative(float(millis) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    value = value.strip()
    try:
        return _non_negative(float(value))
    except ValueError:
        pass
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        return None
    return _non_negative(when.timestamp() - (time.time() if now is None else now))


def backoff_delay(
    retry_index: int,
    config: LLMConfig,
    rng: random.Random,
    retry_after_s: float | None = None,
) -> float:
    """Seconds to wait before retry number `retry_index` (0 for the first retry)."""
    if retry_after_s is not None:
        return min(retry_after_s, config.backoff_cap_s)
    # min() before the power would overflow float for absurd retry counts.
    ceiling = min(config.backoff_cap_s, config.backoff_base_s * 2.0 ** min(retry_index, 60))
    return rng.uniform(0.0, ceiling)


def max_call_seconds(config: LLMConfig) -> float:
    """Upper bound on one call's wall time, queueing for a concurrency slot excluded."""
    return (config.max_retries + 1) * config.timeout_s + config.max_retries * config.backoff_cap_s


def _non_negative(seconds: float) -> float | None:
    if seconds != seconds:  # NaN
        return None
    return max(0.0, seconds)
