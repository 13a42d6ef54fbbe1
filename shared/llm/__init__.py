"""LLM access: an OpenAI-compatible chat client, and design extraction from replies.

`ChatClient(LLMConfig(...))` sends chats with timeouts, retries, a concurrency cap and a
budget; the key comes only from the environment variable its endpoint names
(`OPENAI_API_KEY` by default) and goes only to that endpoint (`robomorph.shared.llm.endpoints`).
`extract_design(text)` cuts the design text out of a reply for the design parser.
"""

from robomorph.shared.llm.client import ChatClient
from robomorph.shared.llm.config import (
    DEFAULT_BASE_URL,
    DEFAULT_PRICES,
    LLMConfig,
    cost_usd,
    price_of,
)
from robomorph.shared.llm.endpoints import (
    LLM_ENDPOINT_NOT_ALLOWED,
    EndpointNotAllowed,
    LLMEndpoint,
    default_endpoints,
    resolve_endpoint,
)
from robomorph.shared.llm.protocol import Message
from robomorph.shared.llm.reply import (
    UNREADABLE_REPLY,
    ExtractedDesign,
    extract_design,
    is_step_line,
)
from robomorph.shared.llm.result import (
    LLM_AUTH,
    LLM_BAD_REPLY,
    LLM_BAD_REQUEST,
    LLM_BUDGET_EXCEEDED,
    LLM_CONNECTION,
    LLM_RATE_LIMITED,
    LLM_REDIRECT,
    LLM_SERVER_ERROR,
    LLM_TIMEOUT,
    ChatResult,
    Usage,
)
from robomorph.shared.llm.retry import max_call_seconds

__all__ = [
    "DEFAULT_BASE_URL",
    "DEFAULT_PRICES",
    "LLM_AUTH",
    "LLM_BAD_REPLY",
    "LLM_BAD_REQUEST",
    "LLM_BUDGET_EXCEEDED",
    "LLM_CONNECTION",
    "LLM_ENDPOINT_NOT_ALLOWED",
    "LLM_RATE_LIMITED",
    "LLM_REDIRECT",
    "LLM_SERVER_ERROR",
    "LLM_TIMEOUT",
    "UNREADABLE_REPLY",
    "ChatClient",
    "ChatResult",
    "EndpointNotAllowed",
    "ExtractedDesign",
    "LLMConfig",
    "LLMEndpoint",
    "Message",
    "Usage",
    "cost_usd",
    "default_endpoints",
    "extract_design",
    "is_step_line",
    "max_call_seconds",
    "price_of",
    "resolve_endpoint",
]
