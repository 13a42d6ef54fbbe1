"""The API key is sent to the server and appears nowhere else: results, reprs, errors, logs."""

from __future__ import annotations

import logging
import pickle

import pytest
from fake_openai import ATTEMPT_S, SECRET_KEY, Drop, RawBody, Reply, Status

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm import LLM_BUDGET_EXCEEDED, ChatClient, LLMConfig, extract_design
from robomorph.shared.llm.secret import REDACTED, ApiKey

pytestmark = pytest.mark.timeout(15)

ASK = [{"role": "user", "content": "design a robot"}]


def test_the_key_is_used_but_never_shown(make_client, fake_openai, caplog):
    caplog.set_level(logging.DEBUG)  # root: ours, httpx's and httpcore's records
    fake_openai.script(
        Reply(),
        # Providers quote the key back: "Incorrect API key provided: sk-...".
        Status(401, f"Incorrect API key provided: {SECRET_KEY}. Check it."),
        Status(429, headers={"Retry-After": "0"}),
        Reply("Reasoning only, no design"),
        Status(500, body=f'{{"error": "boom {SECRET_KEY}"}}'),
        Reply(delay_s=1.0),
        Drop(),
        RawBody(f"garbage {SECRET_KEY}".encode()),
        Reply(prompt_tokens=1_000_000, completion_tokens=0),
    )
    client = make_client(
        max_retries=0, budget_usd=1.0, timeout_s=ATTEMPT_S
    )  # the 1 s reply times out
    results = [client.complete(ASK) for _ in range(10)]

    assert [r.error_code for r in results] == [
        None, "llm_auth", "llm_rate_limited", None, "llm_server_error",
        "llm_timeout", "llm_connection", "llm_bad_reply", None, LLM_BUDGET_EXCEEDED,
    ]  # fmt: skip
    assert REDACTED in (results[1].error_message or "")
    assert REDACTED in (results[4].error_message or "")

    shown: list[str] = [repr(client), str(client), repr(client.config), repr(client.usage())]
    shown.append(client.config.model_dump_json())
    for result in results:
        shown += [repr(result), str(result), result.model_dump_json()]
        try:
            result.raise_for_error()
        except GenerationError as exc:
            shown += [str(exc), repr(exc), exc.one_line()]
        try:
            extract_design(result.text)
        except GenerationError as exc:
            shown += [str(exc), repr(exc)]
    shown.append(caplog.text)
    for record in caplog.records:
        shown += [record.getMessage(), repr(record.args), repr(record.__dict__)]

    assert any(r.name == "robomorph.shared.llm.client" for r in caplog.records)
    assert all(SECRET_KEY not in text for text in shown)
    # ... and yet every request carried it.
    assert len(fake_openai.requests) == 9
    assert all(r.headers["authorization"] == f"Bearer {SECRET_KEY}" for r in fake_openai.requests)


def test_the_key_is_not_in_the_client_public_surface(make_client):
    client = make_client()
    public = {name: getattr(client, name) for name in dir(client) if not name.startswith("_")}
    assert all(SECRET_KEY not in repr(value) for value in public.values())
    assert SECRET_KEY not in repr(vars(client))


def test_api_key_hides_itself():
    key = ApiKey(SECRET_KEY)
    assert SECRET_KEY not in repr(key) and SECRET_KEY not in str(key) and SECRET_KEY not in f"{key}"
    assert key.authorization() == f"Bearer {SECRET_KEY}"
    assert key.redact(f"a {SECRET_KEY} b {SECRET_KEY}") == f"a {REDACTED} b {REDACTED}"
    with pytest.raises(TypeError):
        pickle.dumps(key)


def test_the_config_has_no_key_field():
    assert not any("key" in name for name in LLMConfig.model_fields)
    with pytest.raises(ValueError):
        LLMConfig(api_key=SECRET_KEY)  # type: ignore[call-arg]


def test_a_blank_key_counts_as_missing(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "   ")
    with pytest.raises(GenerationError) as caught:
        ChatClient()
    assert caught.value.code == "llm_no_api_key"
