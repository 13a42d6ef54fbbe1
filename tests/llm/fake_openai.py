"""A scriptable fake OpenAI chat-completions server on 127.0.0.1, for tests.

Real HTTP over a real socket (`http.server.ThreadingHTTPServer` on an ephemeral port),
so clients are tested with their true timeouts, retries and connection handling. Queue
what the next requests get with `FakeOpenAI.script(...)`; when the queue is empty every
request gets `FakeOpenAI.default`. Every request is recorded (path, headers, JSON body),
and the server tracks how many requests it was handling at once.

    with FakeOpenAI() as server:
        server.script(Status(429, headers={"Retry-After": "1"}), Reply("1. make_robot ..."))
        ... ChatClient(LLMConfig(base_url=server.base_url)) ...
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

# Client settings for tests against this server.
# Retries and back-off small enough that the whole module runs in seconds. The per-attempt
# timeout is generous, so a reply from the loopback server is never taken for a timeout on
# a loaded 2-core box (0.5 s was, once, in a full-suite run); the tests of the timeout
# itself set `timeout_s=ATTEMPT_S`.
ATTEMPT_S = 0.5
FAST = {
    "timeout_s": 5.0,
    "max_retries": 2,
    "backoff_base_s": 0.01,
    "backoff_cap_s": 0.05,
}

GOOD_DESIGN = """title: Wide quadruped
reason: Two leg pairs spread far apart for stability.
1. make_robot robot => head, body1, tail -- start from the robot symbol
2. append_body tail => body2
3. end_head head
4. make_body_with_legs body1 => mount1, link1, limb1 -- front legs
5. make_swing_limb_joint mount1->link1
"""

CHAT_PATH = "/v1/chat/completions"

# A recognisable fake key for tests that check it is never leaked.
SECRET_KEY = "sk-test-SECRET-123"

_PROXY_VARIABLES = (
    "HTTP_PROXY",
    "HTTPS_PROXY",
    "ALL_PROXY",
    "http_proxy",
    "https_proxy",
    "all_proxy",
)


def use_fake_key(monkeypatch) -> str:
    """Set the fake API key and clear what would send a client elsewhere: a base-URL
    override, or a proxy that would route 127.0.0.1 traffic away from the fake."""
    monkeypatch.setenv("OPENAI_API_KEY", SECRET_KEY)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    for name in _PROXY_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    return SECRET_KEY


@dataclass(frozen=True)
class Reply:
    """A 200 chat completion whose message content is `content` (None: no content)."""

    content: str | None = GOOD_DESIGN
    finish_reason: str = "stop"
    prompt_tokens: int = 100
    completion_tokens: int = 50
    delay_s: float = 0.0  # sleep before answering (a slow model)


@dataclass(frozen=True)
class Echo:
    """A 200 chat completion repeating the last message's content (to check ordering)."""

    delay_s: float = 0.0


@dataclass(frozen=True)
class Status:
    """An error status with an OpenAI-style error body (or `body` verbatim)."""

    code: int
    message: str = "scripted error"
    headers: dict[str, str] = field(default_factory=dict)
    body: str | None = None


@dataclass(frozen=True)
class RawBody:
    """A response with exactly this body (e.g. garbage that is not JSON)."""

    body: bytes
    status: int = 200
    content_type: str = "application/json"


@dataclass(frozen=True)
class Drip:
    """A 200 whose body trickles out a byte every `interval_s`: no single read times out."""

    interval_s: float = 0.1
    body: bytes = b'{"choices": [{"message": {"content": "slow"}}]}'


@dataclass(frozen=True)
class Drop:
    """Read the request, then close the socket without any response."""


Action = Reply | Echo | Status | RawBody | Drip | Drop


@dataclass(frozen=True)
class Recorded:
    """One request the server received."""

    path: str
    headers: dict[str, str]  # lower-cased names
    body: Any
    received_at: float  # time.monotonic()


class FakeOpenAI:
    """The server; start with `start()` or `with`, stop with `stop()`."""

    def __init__(self, default: Action | None = None, host: str = "127.0.0.1") -> None:
        self.default: Action = default if default is not None else Reply()
        self.host = host  # another loopback address (127.0.0.2) is another host to a client
        self.requests: list[Recorded] = []
        self.max_in_flight = 0
        self._in_flight = 0
        self._queue: deque[Action] = deque()
        self._lock = threading.Lock()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- control ------------------------------------------------------------------------

    def script(self, *actions: Action) -> None:
        """Append actions: the next requests get them, one each, in order."""
        with self._lock:
            self._queue.extend(actions)

    @property
    def base_url(self) -> str:
        assert self._server is not None, "server not started"
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> FakeOpenAI:
        handler = type("Handler", (_Handler,), {"fake": self})
        server = ThreadingHTTPServer((self.host, 0), handler)
        server.daemon_threads = True
        server.block_on_close = False  # slow handlers must not hold up teardown
        self._server = server
        self._thread = threading.Thread(
            target=server.serve_forever, args=(0.02,), daemon=True, name="fake-openai"
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        if self._thread is not None:
            self._thread.join(5)

    def __enter__(self) -> FakeOpenAI:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- used by the handler ------------------------------------------------------------

    def _begin(self, recorded: Recorded) -> Action:
        with self._lock:
            self.requests.append(recorded)
            self._in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self._in_flight)
            return self._queue.popleft() if self._queue else self.default

    def _end(self) -> None:
        with self._lock:
            self._in_flight -= 1


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as real providers do
    fake: FakeOpenAI

    def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length)
        try:
            body: Any = json.loads(raw)
        except ValueError:
            body = raw
        headers = {name.lower(): value for name, value in self.headers.items()}
        action = self.fake._begin(Recorded(self.path, headers, body, time.monotonic()))
        try:
            if self.path != CHAT_PATH:
                self._send_json(404, {"error": {"message": f"no route {self.path}"}})
            else:
                self._perform(action, body)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up on us (its timeout); nothing to answer
        finally:
            self.fake._end()

    def _perform(self, action: Action, body: Any) -> None:
        if isinstance(action, Drop):
            self.close_connection = True
            return
        if isinstance(action, Drip):
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(action.body)))
            self.end_headers()
            self.wfile.flush()
            for index in range(len(action.body)):
                time.sleep(action.interval_s)
                self.wfile.write(action.body[index : index + 1])
                self.wfile.flush()
            return
        if isinstance(action, RawBody):
            self._send(action.status, action.body, action.content_type)
            return
        if isinstance(action, Status):
            payload = (
                action.body
                if action.body is not None
                else json.dumps(
                    {"error": {"message": action.message, "type": "scripted", "code": None}}
                )
            )
            self._send(action.code, payload.encode(), "application/json", action.headers)
            return
        if action.delay_s:
            time.sleep(action.delay_s)
        if isinstance(action, Echo):
            action = Reply(content=str(body["messages"][-1]["content"]))
        model = body.get("model", "?") if isinstance(body, dict) else "?"
        self._send_json(
            200,
            {
                "id": f"chatcmpl-fake-{len(self.fake.requests)}",
                "object": "chat.completion",
                "model": model,
                "choices": [
                    {
                        "index": 0,
                        "message": {"role": "assistant", "content": action.content},
                        "finish_reason": action.finish_reason,
                    }
                ],
                "usage": {
                    "prompt_tokens": action.prompt_tokens,
                    "completion_tokens": action.completion_tokens,
                    "total_tokens": action.prompt_tokens + action.completion_tokens,
                },
            },
        )

    def _send_json(self, status: int, payload: object) -> None:
        self._send(status, json.dumps(payload).encode(), "application/json")

    def _send(
        self, status: int, body: bytes, content_type: str, headers: dict[str, str] | None = None
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for name, value in (headers or {}).items():
            self.send_header(name, value)
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass  # keep test output quiet
