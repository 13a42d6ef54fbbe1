"""ChatClient against a real local HTTP server: outcomes, retries, time bounds, concurrency."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from fake_openai import ATTEMPT_S, GOOD_DESIGN, Drip, Drop, Echo, FakeOpenAI, RawBody, Reply, Status

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm import (
    LLM_AUTH,
    LLM_BAD_REPLY,
    LLM_BAD_REQUEST,
    LLM_CONNECTION,
    LLM_RATE_LIMITED,
    LLM_SERVER_ERROR,
    LLM_TIMEOUT,
    ChatClient,
    LLMConfig,
    extract_design,
    max_call_seconds,
)

pytestmark = pytest.mark.timeout(15)

ASK = [{"role": "system", "content": "You design robots."}, {"role": "user", "content": "go"}]
GPT4O_COST_100_50 = (100 * 2.50 + 50 * 10.00) / 1_000_000


def test_good_reply_is_recorded_and_request_is_well_formed(make_client, fake_openai):
    client = make_client()
    result = client.complete(ASK, seed=7)

    assert result.ok and result.error_code is None and result.error_message is None
    assert result.text == GOOD_DESIGN
    assert result.finish_reason == "stop"
    assert (result.prompt_tokens, result.completion_tokens) == (100, 50)
    assert result.cost_usd == pytest.approx(GPT4O_COST_100_50)
    assert result.attempts == 1 and result.status == 200
    assert result.response_id == "chatcmpl-fake-1"
    assert 0.0 < result.latency_s < client.config.timeout_s
    assert result.model == "gpt-4o"

    (request,) = fake_openai.requests
    assert request.path == "/v1/chat/completions"
    assert request.headers["authorization"] == "Bearer sk-test-SECRET-123"
    assert request.body == {
        "model": "gpt-4o",
        "messages": ASK,
        "temperature": 1.0,
        "max_tokens": 2000,
        "seed": 7,
    }


def test_prose_around_a_fenced_design_comes_back_whole(make_client, fake_openai):
    reply = f"Reasoning: legs far apart.\n\n```design\n{GOOD_DESIGN}```\nHope this helps."
    fake_openai.script(Reply(reply))
    result = make_client().complete(ASK)
    assert result.ok and result.text == reply
    extracted = extract_design(result.text)
    assert extracted.design_text == GOOD_DESIGN
    assert extracted.reasoning == "legs far apart.\n\nHope this helps."


def test_garbage_text_is_a_successful_call_but_an_unreadable_reply(make_client, fake_openai):
    fake_openai.script(Reply("lorem ipsum, no robot here"))
    result = make_client().complete(ASK)
    assert result.ok and result.text == "lorem ipsum, no robot here"
    with pytest.raises(GenerationError) as caught:
        extract_design(result.text)
    assert caught.value.code == "unreadable_reply"


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        (b"<html>502 from some proxy</html>", "not JSON"),
        (b"[1, 2]", "not a JSON object"),
        (b'{"choices": []}', "no text content"),
    ],
)
def test_a_garbage_body_is_a_bad_reply_and_not_retried(make_client, fake_openai, body, fragment):
    fake_openai.script(RawBody(body))
    result = make_client().complete(ASK)
    assert result.error_code == LLM_BAD_REPLY and fragment in (result.error_message or "")
    assert result.attempts == 1 and result.status == 200 and result.text is None
    assert len(fake_openai.requests) == 1


def test_missing_content_keeps_the_billed_usage(make_client, fake_openai):
    fake_openai.script(Reply(content=None, finish_reason="content_filter"))
    result = make_client().complete(ASK)
    assert result.error_code == LLM_BAD_REPLY and result.finish_reason == "content_filter"
    assert result.cost_usd == pytest.approx(GPT4O_COST_100_50)


def test_429_honours_retry_after_then_succeeds(make_client, fake_openai):
    fake_openai.script(Status(429, "slow down", headers={"Retry-After": "0.3"}))
    result = make_client(backoff_cap_s=2.0).complete(ASK)
    assert result.ok and result.attempts == 2 and result.status == 200
    first, second = fake_openai.requests
    assert second.received_at - first.received_at >= 0.29
    assert result.latency_s >= 0.29


def test_retry_after_is_capped(make_client, fake_openai):
    fake_openai.script(Status(429, headers={"Retry-After": "100"}))
    started = time.monotonic()
    result = make_client(backoff_cap_s=0.05).complete(ASK)
    assert result.ok and result.attempts == 2
    assert time.monotonic() - started < 2.0


def test_rate_limit_that_never_lifts_gives_up_after_max_retries(make_client, fake_openai):
    fake_openai.default = Status(429, "rate limit reached")
    result = make_client(max_retries=3).complete(ASK)
    assert result.error_code == LLM_RATE_LIMITED and result.status == 429
    assert result.attempts == 4 and len(fake_openai.requests) == 4
    assert result.error_message == "HTTP 429: rate limit reached"
    assert result.cost_usd == 0.0 and result.text is None


def test_500_is_retried(make_client, fake_openai):
    fake_openai.script(Status(500), Status(503))
    result = make_client().complete(ASK)
    assert result.ok and result.attempts == 3 and len(fake_openai.requests) == 3


def test_persistent_500_fails_after_max_retries(make_client, fake_openai):
    fake_openai.default = Status(500, "upstream exploded")
    result = make_client(max_retries=2).complete(ASK)
    assert result.error_code == LLM_SERVER_ERROR and result.status == 500
    assert result.attempts == 3 and len(fake_openai.requests) == 3
    assert "upstream exploded" in (result.error_message or "")


def test_no_retries_when_max_retries_is_zero(make_client, fake_openai):
    fake_openai.default = Status(502)
    result = make_client(max_retries=0).complete(ASK)
    assert result.error_code == LLM_SERVER_ERROR and result.attempts == 1


@pytest.mark.parametrize(
    ("status", "code"),
    [(401, LLM_AUTH), (403, LLM_AUTH), (400, LLM_BAD_REQUEST), (404, LLM_BAD_REQUEST)],
)
def test_client_errors_are_not_retried(make_client, fake_openai, status, code):
    fake_openai.default = Status(status, "nope")
    result = make_client().complete(ASK)
    assert result.error_code == code and result.status == status
    assert result.attempts == 1 and len(fake_openai.requests) == 1
    with pytest.raises(GenerationError) as caught:
        result.raise_for_error()
    assert caught.value.code == code and "nope" in caught.value.message


# Scheduling slack on a loaded 2-core box (a full-suite run once took 1.37 s for a call
# bounded at 1.05 s). Without the bounds under test these calls would take ≥ 6 s (two 3 s
# replies) and ≈ 4.7 s (a 47-byte body dripped at 0.1 s a byte), so the slack still fails
# a client that waits for them.
SLACK_S = 1.0


def test_a_slow_reply_times_out_and_the_call_is_bounded(make_client, fake_openai):
    fake_openai.default = Reply(delay_s=3.0)
    client = make_client(max_retries=1, timeout_s=ATTEMPT_S)
    started = time.monotonic()
    result = client.complete(ASK)
    elapsed = time.monotonic() - started
    assert result.error_code == LLM_TIMEOUT and result.status is None
    assert result.attempts == 2 and len(fake_openai.requests) == 2
    assert 2 * ATTEMPT_S <= elapsed <= max_call_seconds(client.config) + SLACK_S


def test_a_trickling_reply_is_cut_off_at_the_attempt_deadline(make_client, fake_openai):
    # Each byte arrives well within any per-read timeout; only a wall-clock limit stops it.
    fake_openai.default = Drip(interval_s=0.1)
    started = time.monotonic()
    result = make_client(max_retries=0, timeout_s=ATTEMPT_S).complete(ASK)
    assert result.error_code == LLM_TIMEOUT and result.attempts == 1
    assert time.monotonic() - started < ATTEMPT_S + SLACK_S


def test_a_slow_reply_then_a_fast_one_succeeds(make_client, fake_openai):
    fake_openai.script(Reply(delay_s=1.5))
    result = make_client(timeout_s=ATTEMPT_S).complete(ASK)
    assert result.ok and result.attempts == 2
    assert result.latency_s < ATTEMPT_S + 0.05 + 0.4


def test_a_dropped_connection_is_retried(make_client, fake_openai):
    fake_openai.script(Drop())
    result = make_client().complete(ASK)
    assert result.ok and result.attempts == 2 and len(fake_openai.requests) == 2


def test_connections_that_always_drop_fail_as_connection_errors(make_client, fake_openai):
    fake_openai.default = Drop()
    result = make_client(max_retries=2).complete(ASK)
    assert result.error_code == LLM_CONNECTION and result.status is None
    assert result.attempts == 3 and len(fake_openai.requests) == 3


def test_a_refused_connection_fails_fast(api_key):
    with socket.socket() as probe:  # a port that nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    config = LLMConfig(
        base_url=f"http://127.0.0.1:{port}/v1",
        timeout_s=0.5,
        max_retries=1,
        backoff_base_s=0.01,
        backoff_cap_s=0.05,
    )
    with ChatClient(config) as client:
        result = client.complete(ASK)
    assert result.error_code == LLM_CONNECTION and result.attempts == 2
    assert result.latency_s < 1.0


def test_complete_many_keeps_order_and_respects_the_concurrency_cap(make_client, fake_openai):
    fake_openai.default = Echo(delay_s=0.15)
    client = make_client(max_concurrency=3)
    batch = [[{"role": "user", "content": f"prompt {i}"}] for i in range(9)]
    started = time.monotonic()
    results = client.complete_many(batch)
    elapsed = time.monotonic() - started
    assert [r.text for r in results] == [f"prompt {i}" for i in range(9)]
    assert all(r.ok and r.attempts == 1 for r in results)
    assert fake_openai.max_in_flight == 3
    assert 0.4 <= elapsed < 1.5  # three waves of 0.15 s, not nine, not one


def test_the_cap_also_holds_for_complete_called_from_many_threads(make_client, fake_openai):
    fake_openai.default = Reply(delay_s=0.1)
    client = make_client(max_concurrency=2)
    results = []
    threads = [
        threading.Thread(target=lambda: results.append(client.complete(ASK))) for _ in range(6)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(10)
    assert len(results) == 6 and all(r.ok for r in results)
    assert fake_openai.max_in_flight == 2


def test_complete_many_passes_seeds_and_checks_their_count(make_client, fake_openai):
    client = make_client()
    client.complete_many([ASK, ASK], seeds=[1, None])
    assert sorted(str(r.body.get("seed")) for r in fake_openai.requests) == ["1", "None"]
    with pytest.raises(GenerationError) as caught:
        client.complete_many([ASK, ASK], seeds=[1])
    assert caught.value.code == LLM_BAD_REQUEST


def test_complete_many_with_nothing_returns_nothing(make_client):
    assert make_client().complete_many([]) == []


@pytest.mark.parametrize("messages", [[], "hello", [{"content": "no role"}], ["not a dict"]])
def test_malformed_messages_raise_before_sending(make_client, fake_openai, messages):
    with pytest.raises(GenerationError) as caught:
        make_client().complete(messages)
    assert caught.value.code == LLM_BAD_REQUEST
    assert fake_openai.requests == []


def test_reasoning_models_get_max_completion_tokens(make_client, fake_openai):
    make_client(model="o1-mini", max_tokens=123).complete(ASK)
    body = fake_openai.requests[0].body
    assert body["max_completion_tokens"] == 123 and "max_tokens" not in body


def test_openai_base_url_env_applies_only_when_config_leaves_the_default(
    api_key, fake_openai, monkeypatch
):
    monkeypatch.setenv("OPENAI_BASE_URL", fake_openai.base_url + "/")
    with ChatClient(LLMConfig(timeout_s=0.5, max_retries=0)) as client:
        assert client.base_url == fake_openai.base_url
        assert client.complete(ASK).ok
    with FakeOpenAI() as other:
        config = LLMConfig(base_url=other.base_url, timeout_s=0.5, max_retries=0)
        with ChatClient(config) as client:
            assert client.complete(ASK).ok
        assert len(other.requests) == 1
    assert len(fake_openai.requests) == 1


def test_no_api_key_is_an_error_at_construction(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(GenerationError) as caught:
        ChatClient(LLMConfig())
    assert caught.value.code == "llm_no_api_key" and "OPENAI_API_KEY" in caught.value.message


def test_a_closed_client_refuses_calls(make_client):
    client = make_client()
    client.close()
    client.close()  # idempotent
    with pytest.raises(GenerationError) as caught:
        client.complete(ASK)
    assert caught.value.code == "llm_closed"


def test_closing_cancels_calls_in_flight(make_client, fake_openai):
    fake_openai.default = Reply(delay_s=0.4)
    client = make_client(timeout_s=5.0)
    errors: list[BaseException] = []

    def call() -> None:
        try:
            client.complete(ASK)
        except GenerationError as exc:
            errors.append(exc)

    thread = threading.Thread(target=call)
    thread.start()
    time.sleep(0.1)
    client.close()
    thread.join(5)
    assert not thread.is_alive()
    assert [getattr(e, "code", None) for e in errors] == ["llm_closed"]
