"""Which LLM endpoints may be called, and which key goes to each.

The operator names the allowed endpoints (`ROBOMORPH_LLM_ENDPOINTS`, `robomorph.shared.settings`):
name -> base URL and the name of the environment variable that holds its key. A run
names one (`evolution.llm_endpoint`) or gives a URL equal to one (`evolution.llm_base_url`).
`resolve_endpoint` is the one decision of which endpoint (so which key) a run gets: the
coordinator makes it when a run is submitted (a 422 otherwise), and the generate worker
makes it again just before it calls, so a run row written under other settings, or
forged in the database, cannot send a key anywhere else.

`EndpointAuth` attaches a key only to requests for its endpoint's origin (scheme, host,
port), whatever URL a request is for: a redirect or a wrong URL gets no key.
"""

from __future__ import annotations

import re
from collections.abc import Generator, Mapping

import httpx
from pydantic import BaseModel, ConfigDict, Field, field_validator

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm.config import DEFAULT_BASE_URL
from robomorph.shared.llm.secret import API_KEY_ENV, ApiKey

DEFAULT_ENDPOINT = "openai"
LLM_ENDPOINT_NOT_ALLOWED = "llm_endpoint_not_allowed"

ENDPOINT_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
_ENV_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")
# The project's own secrets: an endpoint must never be configured to send one of them.
RESERVED_ENV = frozenset({
    "ROBOMORPH_API_TOKEN", "ROBOMORPH_WORKER_TOKEN", "ROBOMORPH_READ_TOKEN", "DATABASE_URL",
    "REDIS_URL", "POSTGRES_PASSWORD", "FLOWER_PASSWORD",
})  # fmt: skip


class LLMEndpoint(BaseModel):
    """An OpenAI-compatible endpoint root and where its key is: the environment variable
    `key_env` of the process that calls (None: the server takes no key)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    base_url: str = Field(min_length=1, max_length=2000)
    key_env: str | None = API_KEY_ENV

    @field_validator("base_url")
    @classmethod
    def _url(cls, value: str) -> str:
        return normalize_url(value)

    @field_validator("key_env")
    @classmethod
    def _env(cls, value: str | None) -> str | None:
        if value is None:
            return None
        if not _ENV_NAME.match(value):
            raise ValueError(f"{value!r} is not an environment variable name")
        if value in RESERVED_ENV:
            raise ValueError(f"{value} holds one of RoboMorph's own secrets, not an LLM key")
        return value


def normalize_url(url: str) -> str:
    """An endpoint root as compared and called: http(s), lower-case scheme and host, no
    default port, no trailing slash; no credentials, query or fragment."""
    try:
        parsed = httpx.URL(url.strip())
    except (httpx.InvalidURL, TypeError) as exc:
        raise ValueError(f"not a URL: {exc}") from None
    if parsed.scheme not in ("http", "https") or not parsed.host:
        raise ValueError("must be an http:// or https:// URL with a host")
    if parsed.userinfo or parsed.query or parsed.fragment:
        raise ValueError("must not carry credentials, a query or a fragment")
    default_port = {"http": 80, "https": 443}[parsed.scheme]
    port = "" if parsed.port in (None, default_port) else f":{parsed.port}"
    host = f"[{parsed.host}]" if ":" in parsed.host else parsed.host
    return f"{parsed.scheme}://{host}{port}{parsed.path.rstrip('/')}"


def same_url(a: str, b: str) -> bool:
    try:
        return normalize_url(a) == normalize_url(b)
    except ValueError:
        return False


def default_endpoints(openai_base_url: str | None = None) -> dict[str, LLMEndpoint]:
    """The default table: the OpenAI endpoint (or `OPENAI_BASE_URL`) with `OPENAI_API_KEY`."""
    url = (openai_base_url or "").strip() or DEFAULT_BASE_URL
    return {DEFAULT_ENDPOINT: LLMEndpoint(base_url=url)}


def check_endpoint_names(endpoints: Mapping[str, LLMEndpoint]) -> None:
    """Raise ValueError for an empty table or a bad name."""
    if not endpoints:
        raise ValueError("at least one LLM endpoint must be allowed")
    for name in endpoints:
        if not re.match(ENDPOINT_NAME, name):
            raise ValueError(f"endpoint name {name!r} must match {ENDPOINT_NAME}")


class EndpointNotAllowed(GenerationError):
    """A run asks for an LLM endpoint the operator does not allow. `field` is the
    evolution setting that asked (`llm_endpoint` or `llm_base_url`)."""

    code = LLM_ENDPOINT_NOT_ALLOWED

    def __init__(self, message: str, *, field: str, allowed: list[str]) -> None:
        super().__init__(f"{message}; allowed endpoints: {', '.join(allowed)}")
        self.field = field
        self.allowed = allowed


def resolve_endpoint(
    endpoints: Mapping[str, LLMEndpoint], *, name: str | None, base_url: str | None
) -> tuple[str, LLMEndpoint]:
    """The endpoint a run may call: the one it names, else the one whose URL it gives,
    else the first of the table. Anything else raises `EndpointNotAllowed`."""
    allowed = list(endpoints)
    if not allowed:
        raise EndpointNotAllowed("no LLM endpoint is allowed", field="llm_endpoint", allowed=[])
    if name is not None:
        endpoint = endpoints.get(name)
        if endpoint is None:
            raise EndpointNotAllowed(
                f"LLM endpoint {name!r} is not allowed", field="llm_endpoint", allowed=allowed
            )
        if base_url is not None and not same_url(base_url, endpoint.base_url):
            raise EndpointNotAllowed(
                f"llm_base_url {base_url!r} is not the URL of endpoint {name!r}",
                field="llm_base_url",
                allowed=allowed,
            )
        return name, endpoint
    if base_url is not None:
        for key, endpoint in endpoints.items():
            if same_url(base_url, endpoint.base_url):
                return key, endpoint
        raise EndpointNotAllowed(
            f"llm_base_url {base_url!r} is not an allowed endpoint (name one with llm_endpoint)",
            field="llm_base_url",
            allowed=allowed,
        )
    first = allowed[0]
    return first, endpoints[first]


def _origin(url: httpx.URL) -> tuple[str, str, int | None]:
    default = {"http": 80, "https": 443}.get(url.scheme)
    return url.scheme, url.host, url.port or default


class EndpointAuth(httpx.Auth):
    """Bearer auth for one endpoint: requests for any other origin go without the key."""

    def __init__(self, endpoint: LLMEndpoint, key: ApiKey | None) -> None:
        try:
            self._origin: tuple[str, str, int | None] | None = _origin(httpx.URL(endpoint.base_url))
        except (httpx.InvalidURL, TypeError):
            self._origin = None  # an unusable URL: every request fails, none gets the key
        self._key = key

    def auth_flow(self, request: httpx.Request) -> Generator[httpx.Request, httpx.Response, None]:
        if (
            self._key is not None
            and self._origin is not None
            and _origin(request.url) == self._origin
        ):
            request.headers["Authorization"] = self._key.authorization()
        yield request

    def __repr__(self) -> str:
        return f"EndpointAuth({self._origin!r})"
