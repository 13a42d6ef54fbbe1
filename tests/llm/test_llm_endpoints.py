"""Allowed LLM endpoints: which one a run gets, and that a key goes to its own endpoint
only — not to another endpoint's host, not through a redirect (httpx's own redirect
handling checked as well, since the client relies on not following redirects at all)."""

from __future__ import annotations

import httpx
import pytest
from fake_openai import FAST, SECRET_KEY, FakeOpenAI, Reply, Status

from robomorph.shared.llm import LLM_REDIRECT, ChatClient, LLMConfig
from robomorph.shared.llm.endpoints import (
    EndpointAuth,
    EndpointNotAllowed,
    LLMEndpoint,
    default_endpoints,
    resolve_endpoint,
)
from robomorph.shared.llm.secret import ApiKey

pytestmark = pytest.mark.timeout(30)

ASK = [{"role": "user", "content": "design a robot"}]
TABLE = {
    "openai": LLMEndpoint(base_url="https://api.openai.com/v1"),
    "local": LLMEndpoint(base_url="http://10.0.0.5:8000/v1/", key_env="LOCAL_KEY"),
}


def test_a_run_gets_the_endpoint_it_names_or_whose_url_it_gives_or_the_first():
    assert resolve_endpoint(TABLE, name="local", base_url=None)[0] == "local"
    for url in ("http://10.0.0.5:8000/v1", "HTTP://10.0.0.5:8000/v1/", " http://10.0.0.5:8000/v1 "):
        assert resolve_endpoint(TABLE, name=None, base_url=url)[0] == "local"
    assert (
        resolve_endpoint(TABLE, name=None, base_url="https://api.openai.com:443/v1")[0] == "openai"
    )
    assert resolve_endpoint(TABLE, name=None, base_url=None)[0] == "openai"
    assert resolve_endpoint(TABLE, name="local", base_url="http://10.0.0.5:8000/v1")[0] == "local"
    assert TABLE["local"].base_url == "http://10.0.0.5:8000/v1"


@pytest.mark.parametrize(
    "name,url,field",
    [
        ("nope", None, "llm_endpoint"),
        (None, "http://evil.example/v1", "llm_base_url"),
        (None, "http://10.0.0.5:8001/v1", "llm_base_url"),  # another port is another origin
        (None, "http://10.0.0.5:8000/v2", "llm_base_url"),
        ("openai", "http://10.0.0.5:8000/v1", "llm_base_url"),  # a name and another's URL
    ],
)
def test_anything_else_is_refused_naming_the_field_and_the_allowed_names(name, url, field):
    with pytest.raises(EndpointNotAllowed) as info:
        resolve_endpoint(TABLE, name=name, base_url=url)
    assert info.value.code == "llm_endpoint_not_allowed" and info.value.field == field
    assert "allowed endpoints: openai, local" in info.value.message


@pytest.mark.parametrize(
    "settings",
    [
        {"base_url": "ftp://x/v1"},
        {"base_url": "http://user:pw@host/v1"},
        {"base_url": "http://host/v1?key=1"},
        {"base_url": "http://host/v1", "key_env": "has space"},
        {"base_url": "http://host/v1", "key_env": "ROBOMORPH_WORKER_TOKEN"},
        {"base_url": "http://host/v1", "key_env": "DATABASE_URL"},
    ],
)
def test_an_endpoint_must_be_a_plain_url_with_an_llm_key_variable(settings):
    with pytest.raises(ValueError):
        LLMEndpoint(**settings)


def test_the_default_table_is_openai_or_openai_base_url():
    assert default_endpoints() == {"openai": LLMEndpoint(base_url="https://api.openai.com/v1")}
    assert default_endpoints("http://127.0.0.1:9/v1/")["openai"].base_url == "http://127.0.0.1:9/v1"
    assert default_endpoints()["openai"].key_env == "OPENAI_API_KEY"


def test_endpoint_auth_adds_the_key_only_for_its_own_origin():
    seen: dict[str, str | None] = {}

    def handler(request: httpx.Request) -> httpx.Response:
        seen[str(request.url)] = request.headers.get("authorization")
        return httpx.Response(200)

    auth = EndpointAuth(LLMEndpoint(base_url="http://10.0.0.5:8000/v1"), ApiKey(SECRET_KEY))
    with httpx.Client(transport=httpx.MockTransport(handler), auth=auth) as client:
        for url in ("http://10.0.0.5:8000/v1/chat/completions", "http://10.0.0.5:8001/v1/x",
                    "https://10.0.0.5:8000/v1/x", "http://10.0.0.6:8000/v1/x"):  # fmt: skip
            client.post(url)
    assert seen == {
        "http://10.0.0.5:8000/v1/chat/completions": f"Bearer {SECRET_KEY}",
        "http://10.0.0.5:8001/v1/x": None,
        "https://10.0.0.5:8000/v1/x": None,
        "http://10.0.0.6:8000/v1/x": None,
    }
    assert SECRET_KEY not in repr(auth)


@pytest.fixture
def trap():
    """A server on another loopback address: another host to every client."""
    with FakeOpenAI(host="127.0.0.2") as server:
        yield server


def test_httpx_itself_drops_authorization_on_a_redirect_to_another_host(fake_openai, trap):
    """What httpx does when it does follow: the header stays with its origin. (The chat
    client does not follow at all; this pins the library's behaviour for other clients.)"""
    fake_openai.script(Status(307, headers={"Location": f"{trap.base_url}/chat/completions"}))
    with httpx.Client(
        follow_redirects=True, headers={"Authorization": f"Bearer {SECRET_KEY}"}
    ) as c:
        r = c.post(f"{fake_openai.base_url}/chat/completions", json={"model": "m", "messages": ASK})
    assert r.status_code == 200 and len(trap.requests) == 1
    assert "authorization" not in trap.requests[0].headers
    assert fake_openai.requests[0].headers["authorization"] == f"Bearer {SECRET_KEY}"


def test_the_client_does_not_follow_a_redirect_so_the_key_stays(api_key, fake_openai, trap):
    fake_openai.script(Status(307, headers={"Location": f"{trap.base_url}/chat/completions"}))
    endpoint = LLMEndpoint(base_url=fake_openai.base_url)
    with ChatClient(LLMConfig(**FAST), endpoint=endpoint) as client:
        result = client.complete(ASK)
    assert result.error_code == LLM_REDIRECT and result.attempts == 1  # not retried
    assert "127.0.0.2" in (result.error_message or "") and "not followed" in result.error_message
    assert trap.requests == []
    assert fake_openai.requests[0].headers["authorization"] == f"Bearer {SECRET_KEY}"


def test_each_endpoint_gets_the_key_its_variable_holds(monkeypatch, api_key, fake_openai, trap):
    monkeypatch.setenv("TRAP_KEY", "sk-trap-OTHER-456")
    trap.default = Reply()
    with ChatClient(
        LLMConfig(**FAST), endpoint=LLMEndpoint(base_url=trap.base_url, key_env="TRAP_KEY")
    ) as client:
        assert client.complete(ASK).ok
    with ChatClient(
        LLMConfig(**FAST), endpoint=LLMEndpoint(base_url=fake_openai.base_url, key_env=None)
    ) as client:
        assert client.complete(ASK).ok
    assert trap.requests[0].headers["authorization"] == "Bearer sk-trap-OTHER-456"
    assert "authorization" not in fake_openai.requests[0].headers  # a server without a key
