"""The pure parts: config and prices, retry policy, reply parsing; plus cost and budget."""

from __future__ import annotations

import random
from email.utils import formatdate

import httpx
import pytest
from fake_openai import RawBody, Reply, Status

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm import (
    DEFAULT_BASE_URL,
    LLM_BUDGET_EXCEEDED,
    LLMConfig,
    cost_usd,
    max_call_seconds,
    price_of,
)
from robomorph.shared.llm.config import DEFAULT_PRICES, call_cost_bound, resolve_base_url
from robomorph.shared.llm.protocol import read_reply, request_body
from robomorph.shared.llm.retry import (
    backoff_delay,
    code_for_status,
    is_retryable,
    parse_retry_after,
)

pytestmark = pytest.mark.timeout(15)

ASK = [{"role": "user", "content": "go"}]


# -- config and prices ----------------------------------------------------------------


def test_config_defaults():
    config = LLMConfig()
    assert (config.model, config.base_url, config.temperature) == ("gpt-4o", DEFAULT_BASE_URL, 1.0)
    assert (config.max_tokens, config.timeout_s, config.max_retries) == (2000, 60.0, 5)
    assert config.max_concurrency == 8 and config.budget_usd is None
    assert config.prices == DEFAULT_PRICES
    with pytest.raises(ValueError):
        config.model = "gpt-4"  # frozen
    with pytest.raises(ValueError):
        LLMConfig(max_concurrency=0)


def test_prices_and_costs():
    assert price_of("gpt-4o-mini", DEFAULT_PRICES) == (0.15, 0.60)
    assert price_of("gpt-4o-2024-08-06", DEFAULT_PRICES) == (2.50, 10.00)  # dated snapshot
    assert price_of("gpt-4-turbo", DEFAULT_PRICES) is None  # not priced as gpt-4
    assert cost_usd("gpt-4", 1_000_000, 1_000_000, DEFAULT_PRICES) == pytest.approx(90.0)
    assert cost_usd("o1-mini", 2000, 1000, DEFAULT_PRICES) == pytest.approx(0.018)
    assert cost_usd("llama-3-local", 10, 10, DEFAULT_PRICES) is None


def test_base_url_resolution():
    env = {"OPENAI_BASE_URL": "http://proxy.local/v1/"}
    assert resolve_base_url(LLMConfig(), env) == "http://proxy.local/v1"
    assert resolve_base_url(LLMConfig(), {}) == DEFAULT_BASE_URL
    assert resolve_base_url(LLMConfig(base_url="http://mine/v1"), env) == "http://mine/v1"


# -- retry policy ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("status", "code", "retryable"),
    [
        (400, "llm_bad_request", False),
        (401, "llm_auth", False),
        (403, "llm_auth", False),
        (404, "llm_bad_request", False),
        (408, "llm_timeout", True),
        (422, "llm_bad_request", False),
        (429, "llm_rate_limited", True),
        (500, "llm_server_error", True),
        (503, "llm_server_error", True),
    ],
)
def test_status_codes(status, code, retryable):
    assert code_for_status(status) == code
    assert is_retryable(code) is retryable


def test_retry_after_parsing():
    headers = httpx.Headers
    assert parse_retry_after(headers({"Retry-After": "2"})) == 2.0
    assert parse_retry_after(headers({"retry-after": "0.25"})) == 0.25
    assert parse_retry_after(headers({"Retry-After": "-5"})) == 0.0
    assert parse_retry_after(headers({"retry-after-ms": "1500", "Retry-After": "9"})) == 1.5
    assert parse_retry_after(headers({"Retry-After": "soon"})) is None
    assert parse_retry_after(headers({"Retry-After": "nan"})) is None
    assert parse_retry_after(headers({})) is None
    date = formatdate(1_000_030.0, usegmt=True)
    assert parse_retry_after(headers({"Retry-After": date}), now=1_000_000.0) == pytest.approx(30.0)


def test_backoff_is_full_jitter_under_a_growing_capped_ceiling():
    config = LLMConfig(backoff_base_s=1.0, backoff_cap_s=5.0)
    rng = random.Random(0)
    for retry_index, ceiling in [(0, 1.0), (1, 2.0), (2, 4.0), (3, 5.0), (500, 5.0)]:
        draws = [backoff_delay(retry_index, config, rng) for _ in range(200)]
        assert all(0.0 <= d <= ceiling for d in draws)
        assert max(draws) > 0.8 * ceiling and min(draws) < 0.2 * ceiling
    assert backoff_delay(0, config, rng, retry_after_s=3.0) == 3.0
    assert backoff_delay(0, config, rng, retry_after_s=60.0) == 5.0


def test_max_call_seconds():
    config = LLMConfig(timeout_s=10, max_retries=2, backoff_cap_s=4)
    assert max_call_seconds(config) == 3 * 10 + 2 * 4


# -- wire format ----------------------------------------------------------------------


def test_request_body():
    body = request_body(LLMConfig(temperature=0.2, max_tokens=50), ASK)
    assert body == {"model": "gpt-4o", "messages": ASK, "temperature": 0.2, "max_tokens": 50}
    assert request_body(LLMConfig(), ASK, seed=3)["seed"] == 3


def test_read_reply_without_usage_and_with_errors():
    ok = read_reply(200, httpx.Headers(), b'{"choices": [{"message": {"content": "hi"}}]}')
    assert ok.text == "hi" and not ok.usage_reported and ok.error_code is None
    error = read_reply(400, httpx.Headers(), b'{"error": {"message": "bad ' + b"x" * 1000 + b'"}}')
    assert error.error_code == "llm_bad_request" and len(error.error_message or "") < 320
    assert read_reply(502, httpx.Headers(), b"").error_message == "HTTP 502: (empty body)"
    # Retry-After counts only where it means "come back later".
    assert read_reply(500, httpx.Headers({"Retry-After": "3"}), b"").retry_after_s is None
    assert read_reply(503, httpx.Headers({"Retry-After": "3"}), b"").retry_after_s == 3.0


# -- cost accounting and the budget, over HTTP ----------------------------------------


def test_usage_tally_adds_up(make_client, fake_openai):
    fake_openai.script(
        Reply(prompt_tokens=1000, completion_tokens=500),
        Status(400),
        Reply(prompt_tokens=10, completion_tokens=20),
    )
    client = make_client()
    for _ in range(3):
        client.complete(ASK)
    usage = client.usage()
    assert (usage.calls, usage.failed_calls, usage.requests) == (3, 1, 3)
    assert (usage.prompt_tokens, usage.completion_tokens) == (1010, 520)
    assert usage.cost_usd == pytest.approx((1010 * 2.5 + 520 * 10.0) / 1e6)
    assert usage.unpriced_calls == 0


def test_unknown_model_records_no_cost_and_does_not_crash(make_client, fake_openai):
    client = make_client(model="local-llama")
    result = client.complete(ASK)
    assert result.ok and result.cost_usd is None and result.prompt_tokens == 100
    usage = client.usage()
    assert usage.unpriced_calls == 1 and usage.cost_usd == 0.0 and usage.prompt_tokens == 100


# Replies that cost what the cap assumes at most for their kind: input tokens no more
# than ASK's bytes, a reply of at most max_tokens.
CAPPED = {"max_tokens": 500}
PRICED = Reply(prompt_tokens=10, completion_tokens=500)  # $0.005025


def test_the_budget_stops_calls_without_sending(make_client, fake_openai):
    fake_openai.default = PRICED
    client = make_client(budget_usd=0.012, **CAPPED)  # room for two calls' most
    first, second, third = (client.complete(ASK) for _ in range(3))
    assert first.ok and second.ok
    assert third.error_code == LLM_BUDGET_EXCEEDED and third.attempts == 0
    assert third.cost_usd == 0.0 and "0.012" in (third.error_message or "")
    assert len(fake_openai.requests) == 2
    assert client.usage().cost_usd == pytest.approx(0.01005)
    later = client.complete_many([ASK] * 4)
    assert all(r.error_code == LLM_BUDGET_EXCEEDED for r in later)
    assert len(fake_openai.requests) == 2


def test_concurrent_calls_never_spend_past_the_budget(make_client, fake_openai):
    fake_openai.default = Reply(prompt_tokens=10, completion_tokens=500, delay_s=0.3)
    probe = make_client(**CAPPED)
    most = call_cost_bound(probe.config, ASK)
    budget = 5.5 * most
    client = make_client(budget_usd=budget, max_concurrency=32, **CAPPED)
    results = client.complete_many([ASK] * 32)  # all 32 asked at once
    sent = [r for r in results if r.attempts]
    assert len(sent) == 5 == len(fake_openai.requests) == fake_openai.max_in_flight
    assert all(r.ok for r in sent)
    assert sum(r.error_code == LLM_BUDGET_EXCEEDED for r in results) == 27
    assert client.usage().cost_usd <= budget


def test_a_reply_without_usage_counts_as_the_most_it_could_cost(make_client, fake_openai):
    body = b'{"choices": [{"message": {"content": "hi"}, "finish_reason": "stop"}]}'
    fake_openai.default = RawBody(body)
    most = call_cost_bound(make_client(**CAPPED).config, ASK)
    client = make_client(budget_usd=1.5 * most, **CAPPED)
    first, second = client.complete(ASK), client.complete(ASK)
    assert first.ok and first.cost_usd is None
    assert second.error_code == LLM_BUDGET_EXCEEDED and len(fake_openai.requests) == 1


def test_a_zero_budget_sends_nothing(make_client, fake_openai):
    result = make_client(budget_usd=0.0).complete(ASK)
    assert result.error_code == LLM_BUDGET_EXCEEDED and fake_openai.requests == []


def test_a_budget_needs_a_priced_model(make_client):
    with pytest.raises(GenerationError) as caught:
        make_client(model="local-llama", budget_usd=1.0)
    assert caught.value.code == "llm_unknown_price" and "local-llama" in caught.value.message
