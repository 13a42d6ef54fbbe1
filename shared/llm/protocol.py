"""The chat-completions wire format: building a request body, reading one HTTP reply.

Pure: bytes and headers in, an `Attempt` out. Keeping HTTP parsing apart from the
retry loop lets tests cover odd provider replies without a server.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm.config import LLMConfig
from robomorph.shared.llm.result import LLM_BAD_REPLY, LLM_BAD_REQUEST, LLM_REDIRECT
from robomorph.shared.llm.retry import RETRY_AFTER_STATUSES, code_for_status, parse_retry_after

CHAT_PATH = "/chat/completions"

# A chat message as the API takes it: {"role": "user", "content": "..."}.
Message = Mapping[str, Any]

# OpenAI's reasoning models reject `max_tokens` and want `max_completion_tokens`;
# many OpenAI-compatible servers know only `max_tokens`, so pick by model family.
_REASONING_MODEL = re.compile(r"^o\d")

_DETAIL_LIMIT = 300


@dataclass(frozen=True)
class Attempt:
    """What one HTTP attempt produced: a completion, or an error code and message."""

    status: int | None = None
    text: str | None = None
    finish_reason: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    usage_reported: bool = False
    response_id: str | None = None
    error_code: str | None = None
    error_message: str | None = None
    retry_after_s: float | None = None


def check_messages(messages: Sequence[Message]) -> None:
    """Reject a message list the API would reject, before anything is sent."""
    if isinstance(messages, str | bytes) or not isinstance(messages, Sequence) or not messages:
        raise GenerationError(
            "messages must be a non-empty list of {'role': ..., 'content': ...} dicts",
            code=LLM_BAD_REQUEST,
        )
    for index, message in enumerate(messages):
        if not isinstance(message, Mapping):
            raise GenerationError(
                f"message {index} is a {type(message).__name__}, not a dict", code=LLM_BAD_REQUEST
            )
        if not isinstance(message.get("role"), str) or "content" not in message:
            raise GenerationError(
                f"message {index} needs a string 'role' and a 'content'", code=LLM_BAD_REQUEST
            )


def request_body(
    config: LLMConfig, messages: Sequence[Message], seed: int | None = None
) -> dict[str, Any]:
    """The JSON body of a chat-completions request."""
    body: dict[str, Any] = {
        "model": config.model,
        "messages": [dict(message) for message in messages],
        "temperature": config.temperature,
    }
    limit_key = "max_completion_tokens" if _REASONING_MODEL.match(config.model) else "max_tokens"
    body[limit_key] = config.max_tokens
    if seed is not None:
        body["seed"] = seed
    return body


def read_reply(status: int, headers: Mapping[str, str], body: bytes) -> Attempt:
    """Interpret one HTTP response; `headers` must be case-insensitive (httpx.Headers)."""
    if 300 <= status < 400:
        where = headers.get("location") or "(no Location)"
        return Attempt(
            status=status,
            error_code=LLM_REDIRECT,
            error_message=f"HTTP {status}: a redirect to {_shorten(where)} was not followed "
            "(a key is only sent to its own endpoint; configure the final URL)",
        )
    if not 200 <= status < 300:
        code = code_for_status(status)
        retry_after = parse_retry_after(headers) if status in RETRY_AFTER_STATUSES else None
        return Attempt(
            status=status,
            error_code=code,
            error_message=f"HTTP {status}: {_error_detail(body)}",
            retry_after_s=retry_after,
        )
    try:
        payload = json.loads(body)
    except (UnicodeDecodeError, ValueError):
        return _bad_reply(status, f"the body is not JSON: {_excerpt(body)}")
    if not isinstance(payload, dict):
        return _bad_reply(status, f"the body is not a JSON object: {_excerpt(body)}")

    prompt_tokens, completion_tokens, usage_reported = _usage(payload.get("usage"))
    response_id = payload.get("id") if isinstance(payload.get("id"), str) else None
    choices = payload.get("choices")
    choice = choices[0] if isinstance(choices, list) and choices else None
    message = choice.get("message") if isinstance(choice, dict) else None
    finish_reason = choice.get("finish_reason") if isinstance(choice, dict) else None
    finish_reason = finish_reason if isinstance(finish_reason, str) else None
    text = message.get("content") if isinstance(message, dict) else None

    common = {
        "status": status,
        "finish_reason": finish_reason,
        "prompt_tokens": prompt_tokens,
        "completion_tokens": completion_tokens,
        "usage_reported": usage_reported,
        "response_id": response_id,
    }
    if not isinstance(text, str):
        # Still a billed reply (e.g. finish_reason "content_filter"), so keep the usage.
        return Attempt(
            **common,
            error_code=LLM_BAD_REPLY,
            error_message=f"the reply has no text content (finish_reason={finish_reason!r})",
        )
    return Attempt(**common, text=text)


def _usage(usage: object) -> tuple[int, int, bool]:
    if not isinstance(usage, dict):
        return 0, 0, False
    prompt = usage.get("prompt_tokens")
    completion = usage.get("completion_tokens")
    if not isinstance(prompt, int) or not isinstance(completion, int):
        return 0, 0, False
    return max(prompt, 0), max(completion, 0), True


def _bad_reply(status: int, message: str) -> Attempt:
    return Attempt(status=status, error_code=LLM_BAD_REPLY, error_message=message)


def _error_detail(body: bytes) -> str:
    """The provider's error message (OpenAI: {"error": {"message": ...}}), else the body."""
    try:
        payload = json.loads(body)
    except (UnicodeDecodeError, ValueError):
        return _excerpt(body) or "(empty body)"
    error = payload.get("error") if isinstance(payload, dict) else None
    if isinstance(error, dict) and isinstance(error.get("message"), str):
        return _shorten(error["message"])
    if isinstance(error, str):
        return _shorten(error)
    return _excerpt(body)


def _excerpt(body: bytes) -> str:
    return _shorten(body.decode("utf-8", errors="replace"))


def _shorten(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= _DETAIL_LIMIT else text[: _DETAIL_LIMIT - 3] + "..."
