"""`ChatClient`: a bounded, budgeted, retrying client for OpenAI-compatible chat completions.

IMPURE: this module does the network I/O, sleeping, threading and logging; the decisions
(request body, reply parsing, retry policy, prices) are the pure functions of
`robomorph.shared.llm.protocol`, `robomorph.shared.llm.retry` and `robomorph.shared.llm.config`.

Why an event loop in a thread: callers are synchronous (CLI, evolution loop, Celery
workers), but a hard per-attempt wall-clock limit needs `asyncio.timeout` (httpx's own
timeouts bound each socket operation, not the whole request, so a server dripping bytes
could stall a sync call indefinitely). Each client owns one loop on a daemon thread;
`complete` and `complete_many` submit to it and block, so they work from any thread,
including one that is itself running an event loop.

Guarantees: one call sends at most `max_retries + 1` requests, each cut off after
`timeout_s`, so it returns within `retry.max_call_seconds(config)` of its first request.
At most `max_concurrency` requests are in flight per client. The budget is exact under
concurrency: a call reserves the most its request can cost (`call_cost_bound`: every
byte of the messages a token, a reply of `max_tokens`) before it is sent, and is refused
(`llm_budget_exceeded`, unsent) when that does not fit `budget_usd` less what is spent
and what calls in flight have reserved; when it ends, its reservation becomes its cost
(the reservation itself where a reply reports no usage). So the spend never passes
the budget, for a server that honours `max_tokens`. The API key is never logged, never put in a result or message,
and only ever sent to its endpoint's origin (`EndpointAuth`); redirects are not followed
(a 3xx is the failure `llm_redirect`), so a key cannot be led to another host.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import os
import random
import threading
import time
import weakref
from collections.abc import Coroutine, Sequence
from dataclasses import replace
from typing import Any, TypeVar

import httpx

from robomorph.shared.errors import GenerationError
from robomorph.shared.llm.config import (
    LLMConfig,
    call_cost_bound,
    cost_usd,
    price_of,
    resolve_base_url,
)
from robomorph.shared.llm.endpoints import EndpointAuth, LLMEndpoint
from robomorph.shared.llm.protocol import (
    CHAT_PATH,
    Attempt,
    Message,
    check_messages,
    read_reply,
    request_body,
)
from robomorph.shared.llm.result import (
    LLM_BAD_REPLY,
    LLM_BAD_REQUEST,
    LLM_BUDGET_EXCEEDED,
    LLM_CONNECTION,
    LLM_TIMEOUT,
    ChatResult,
    Usage,
)
from robomorph.shared.llm.retry import backoff_delay, is_retryable
from robomorph.shared.llm.secret import API_KEY_ENV, ApiKey

logger = logging.getLogger(__name__)

T = TypeVar("T")

_SHUTDOWN_WAIT_S = 5.0


class _Tally:
    """Running totals of one client, and its budget's reservations; locked because
    `usage()` reads from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._usage = Usage()
        self._charged = 0.0  # what ended calls count against the budget
        self._reserved = 0.0  # the most that calls in flight may still cost

    def reserve(self, amount: float, budget: float) -> tuple[bool, float, float]:
        """Hold `amount` if it fits `budget` beside what is charged and held; returns
        (held, charged, held before)."""
        with self._lock:
            charged, held = self._charged, self._reserved
            if charged + held + amount > budget:
                return False, charged, held
            self._reserved += amount
            return True, charged, held

    def record(self, result: ChatResult, reserved: float = 0.0) -> None:
        """A call ended: its usage added, its reservation turned into its cost."""
        with self._lock:
            self._reserved -= reserved
            self._charged += result.cost_usd if result.cost_usd is not None else reserved
            u = self._usage
            self._usage = Usage(
                calls=u.calls + 1,
                failed_calls=u.failed_calls + (0 if result.ok else 1),
                requests=u.requests + result.attempts,
                prompt_tokens=u.prompt_tokens + result.prompt_tokens,
                completion_tokens=u.completion_tokens + result.completion_tokens,
                cost_usd=u.cost_usd + (result.cost_usd or 0.0),
                unpriced_calls=u.unpriced_calls + (1 if result.cost_usd is None else 0),
            )

    def snapshot(self) -> Usage:
        with self._lock:
            return self._usage


class ChatClient:
    """Chat completions over HTTP; see the module docstring for the guarantees.

    `endpoint` is where to send and which variable holds the key (an allowed endpoint,
    `robomorph.shared.llm.endpoints`); without one, `config.base_url` (or `OPENAI_BASE_URL`) with
    `OPENAI_API_KEY`. A missing key is GenerationError `llm_no_api_key`. `transport`
    replaces the network (an `httpx.MockTransport`, say); `rng` seeds the backoff jitter.
    Close the client (or use it as a context manager) to free its thread.
    """

    def __init__(
        self,
        config: LLMConfig | None = None,
        *,
        endpoint: LLMEndpoint | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self._config = config if config is not None else LLMConfig()
        if endpoint is None:
            # the caller's own choice of URL, unchecked: a bad one fails each call
            endpoint = LLMEndpoint.model_construct(
                base_url=resolve_base_url(self._config, os.environ), key_env=API_KEY_ENV
            )
        self._key = (
            None if endpoint.key_env is None else ApiKey.from_env(os.environ, endpoint.key_env)
        )
        self._auth = EndpointAuth(endpoint, self._key)
        self._base_url = endpoint.base_url.rstrip("/")
        if (
            self._config.budget_usd is not None
            and price_of(self._config.model, self._config.prices) is None
        ):
            # A budget over calls of unknown cost would silently never trip.
            raise GenerationError(
                f"budget_usd is set but model {self._config.model!r} has no price; "
                f"add it to LLMConfig.prices (priced: {', '.join(sorted(self._config.prices))})",
                code="llm_unknown_price",
            )
        self._url = self._base_url + CHAT_PATH
        self._rng = rng if rng is not None else random.Random()
        self._tally = _Tally()
        self._state_lock = threading.Lock()
        self._closed = False

        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="robomorph.shared.llm.ChatClient", daemon=True
        )
        self._thread.start()
        self._http, self._slots = asyncio.run_coroutine_threadsafe(
            self._open(transport), self._loop
        ).result()
        self._finalizer = weakref.finalize(self, _shutdown, self._loop, self._thread, self._http)

    # -- public API ---------------------------------------------------------------------

    @property
    def config(self) -> LLMConfig:
        return self._config

    @property
    def base_url(self) -> str:
        return self._redact(self._base_url)

    def usage(self) -> Usage:
        """Tokens, cost and calls so far (a snapshot)."""
        return self._tally.snapshot()

    def complete(self, messages: Sequence[Message], *, seed: int | None = None) -> ChatResult:
        """Send one chat; failures come back as a result with `error_code` set."""
        check_messages(messages)
        return self._wait(self._call(messages, seed))

    def complete_many(
        self,
        batch: Sequence[Sequence[Message]],
        *,
        seeds: Sequence[int | None] | None = None,
    ) -> list[ChatResult]:
        """Send many chats concurrently (at most `max_concurrency` at once), in order."""
        batch = list(batch)
        for messages in batch:
            check_messages(messages)
        seed_list = [None] * len(batch) if seeds is None else list(seeds)
        if len(seed_list) != len(batch):
            raise GenerationError(
                f"{len(seed_list)} seeds for {len(batch)} message lists", code=LLM_BAD_REQUEST
            )

        async def run_all() -> list[ChatResult]:
            calls = (self._call(m, s) for m, s in zip(batch, seed_list, strict=True))
            return list(await asyncio.gather(*calls))

        return self._wait(run_all())

    def close(self) -> None:
        """Cancel calls in flight, close connections, stop the thread. Idempotent."""
        with self._state_lock:
            self._closed = True
        self._finalizer()

    def __enter__(self) -> ChatClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"ChatClient(model={self._config.model!r}, base_url={self.base_url!r}, "
            f"max_concurrency={self._config.max_concurrency})"
        )

    # -- running on the loop thread -----------------------------------------------------

    def _wait(self, coro: Coroutine[Any, Any, T]) -> T:
        with self._state_lock:
            if self._closed:
                coro.close()
                raise GenerationError("the client is closed", code="llm_closed")
            future = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return future.result()
        except concurrent.futures.CancelledError:
            raise GenerationError(
                "the client was closed during the call", code="llm_closed"
            ) from None
        except BaseException:
            # KeyboardInterrupt and the like: do not leave the request running behind us.
            future.cancel()
            raise

    async def _open(
        self, transport: httpx.AsyncBaseTransport | None
    ) -> tuple[httpx.AsyncClient, asyncio.Semaphore]:
        # Built on the loop thread: both objects belong to this loop.
        size = self._config.max_concurrency
        http = httpx.AsyncClient(
            auth=self._auth,
            timeout=httpx.Timeout(self._config.timeout_s),
            limits=httpx.Limits(max_connections=size, max_keepalive_connections=size),
            transport=transport,
            follow_redirects=False,
        )
        return http, asyncio.Semaphore(size)

    async def _call(self, messages: Sequence[Message], seed: int | None) -> ChatResult:
        config = self._config
        body = request_body(config, messages, seed)
        attempt = Attempt()
        attempts = 0
        started: float | None = None
        reserved = 0.0  # held from the first request to the call's end (retries included)
        for retry_index in range(config.max_retries + 1):
            async with self._slots:
                if attempts == 0 and config.budget_usd is not None:
                    bound = call_cost_bound(config, messages) or 0.0
                    stop = self._reserve(bound, attempt.status)
                    if stop is not None:
                        attempt = stop
                        break
                    reserved = bound
                if started is None:
                    started = time.monotonic()
                attempts += 1
                attempt = await self._send(body, attempts)
            if attempt.error_code is None or not is_retryable(attempt.error_code):
                break
            if retry_index == config.max_retries:
                break
            delay = backoff_delay(retry_index, config, self._rng, attempt.retry_after_s)
            self._log(
                logging.WARNING,
                "llm attempt %d/%d failed (%s: %s); retrying in %.2f s",
                attempts,
                config.max_retries + 1,
                attempt.error_code,
                attempt.error_message,
                delay,
            )
            await asyncio.sleep(delay)

        latency = 0.0 if started is None else time.monotonic() - started
        result = self._result(attempt, attempts, latency)
        self._tally.record(result, reserved)
        if not result.ok:
            self._log(
                logging.INFO,
                "llm call failed after %d attempt(s): %s: %s",
                attempts,
                result.error_code,
                result.error_message,
            )
        return result

    def _reserve(self, bound: float, last_status: int | None) -> Attempt | None:
        """None once `bound` is held against the budget; else the refusal."""
        budget = self._config.budget_usd
        assert budget is not None
        held, spent, in_flight = self._tally.reserve(bound, budget)
        if held:
            return None
        message = (
            f"budget of ${budget:g}: ${spent:.4f} spent and ${in_flight:.4f} held by calls in "
            f"flight leave less than this request's most (${bound:.4f}); request not sent"
        )
        self._log(logging.WARNING, "llm call stopped: %s", message)
        return Attempt(status=last_status, error_code=LLM_BUDGET_EXCEEDED, error_message=message)

    async def _send(self, body: dict[str, Any], number: int) -> Attempt:
        """One HTTP request, never longer than `timeout_s`, never raising for I/O trouble."""
        timeout_s = self._config.timeout_s
        self._log(
            logging.DEBUG, "llm request %d to %s (model %s)", number, self._url, self._config.model
        )
        started = time.monotonic()
        try:
            async with asyncio.timeout(timeout_s):
                response = await self._http.post(self._url, json=body)
        except (TimeoutError, httpx.TimeoutException):
            attempt = Attempt(
                error_code=LLM_TIMEOUT, error_message=f"no reply within {timeout_s:g} s"
            )
        except (httpx.UnsupportedProtocol, httpx.InvalidURL) as exc:
            attempt = Attempt(error_code=LLM_BAD_REQUEST, error_message=f"bad endpoint URL: {exc}")
        except httpx.DecodingError as exc:
            attempt = Attempt(error_code=LLM_BAD_REPLY, error_message=f"undecodable reply: {exc}")
        except httpx.HTTPError as exc:
            # Refused, reset, or closed without a response: all worth another try.
            attempt = Attempt(
                error_code=LLM_CONNECTION, error_message=f"{type(exc).__name__}: {exc}"
            )
        else:
            attempt = read_reply(response.status_code, response.headers, response.content)
        if attempt.error_message is not None:
            # Providers echo keys in error bodies; exception texts may quote URLs.
            attempt = replace(attempt, error_message=self._redact(attempt.error_message))
        self._log(
            logging.DEBUG,
            "llm reply %d: status %s in %.3f s, %s",
            number,
            attempt.status,
            time.monotonic() - started,
            attempt.error_code or "ok",
        )
        return attempt

    def _result(self, attempt: Attempt, attempts: int, latency_s: float) -> ChatResult:
        config = self._config
        replied = attempt.status is not None and 200 <= attempt.status < 300
        cost: float | None
        if attempt.usage_reported:
            cost = cost_usd(
                config.model, attempt.prompt_tokens, attempt.completion_tokens, config.prices
            )
        else:
            cost = None if replied else 0.0
        return ChatResult(
            model=config.model,
            text=attempt.text,
            finish_reason=attempt.finish_reason,
            prompt_tokens=attempt.prompt_tokens,
            completion_tokens=attempt.completion_tokens,
            cost_usd=cost,
            latency_s=latency_s,
            attempts=attempts,
            status=attempt.status,
            response_id=attempt.response_id,
            error_code=attempt.error_code,
            error_message=attempt.error_message,
        )

    def _redact(self, text: str) -> str:
        return text if self._key is None else self._key.redact(text)

    def _log(self, level: int, template: str, *args: object) -> None:
        if logger.isEnabledFor(level):
            logger.log(level, "%s", self._redact(template % args))


def _shutdown(
    loop: asyncio.AbstractEventLoop, thread: threading.Thread, http: httpx.AsyncClient
) -> None:
    """Stop a client's loop thread: cancel its calls, close its connections, join it.

    A module function, not a method, so that `weakref.finalize` holds no reference to the
    client and an abandoned client is still cleaned up.
    """
    if loop.is_closed():
        return

    async def drain() -> None:
        current = asyncio.current_task()
        tasks = [task for task in asyncio.all_tasks() if task is not current]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await http.aclose()

    if thread.is_alive():
        try:
            asyncio.run_coroutine_threadsafe(drain(), loop).result(_SHUTDOWN_WAIT_S)
        except (concurrent.futures.TimeoutError, RuntimeError):
            logger.warning("llm client did not shut down cleanly within %.0f s", _SHUTDOWN_WAIT_S)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(_SHUTDOWN_WAIT_S)
    if not thread.is_alive():
        loop.close()
