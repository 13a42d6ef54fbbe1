"""Request body limits: a 413 for a body over the limit of its endpoint.

A small ASGI middleware, because neither Starlette nor uvicorn bounds a request body. It
refuses at once when `Content-Length` is over the limit, and otherwise counts the bytes as
they arrive (a chunked body has no length, and none is trusted): the body is read into
memory up to the limit, then handed to the application. The limit is chosen by path:
worker uploads under `/v1/internal/` (results, pictures, videos) may be larger than
anything the public API takes.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

INTERNAL_PREFIX = "/v1/internal/"


class BodyLimit:
    """`max_body_bytes` for every request, `max_upload_bytes` under `/v1/internal/`."""

    def __init__(self, app: ASGIApp, *, max_body_bytes: int, max_upload_bytes: int) -> None:
        self.app = app
        self.limits = (
            (INTERNAL_PREFIX, max_upload_bytes, "ROBOMORPH_MAX_UPLOAD_BYTES"),
            ("", max_body_bytes, "ROBOMORPH_MAX_BODY_BYTES"),
        )

    def _limit(self, path: str) -> tuple[int, str]:
        for prefix, limit, setting in self.limits:
            if path.startswith(prefix):
                return limit, setting
        raise AssertionError("the last prefix matches every path")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit, setting = self._limit(scope.get("path", ""))
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _too_large(send, limit, setting)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                await self.app(scope, _replay([message], receive), send)
                return
            body = message.get("body", b"")
            size += len(body)
            if size > limit:
                await _too_large(send, limit, setting)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        whole = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        await self.app(scope, _replay([whole], receive), send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None  # the server rejects a malformed length itself
    return None


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """`receive` that first gives back what was already read."""
    pending = list(messages)

    async def again() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return again


async def _too_large(send: Send, limit: int, setting: str) -> None:
    body = json.dumps({
        "detail": {
            "code": "body_too_large",
            "message": f"the request body is over this endpoint's limit of {limit} bytes ({setting})",
            "limit_bytes": limit,
        }
    }).encode()  # fmt: skip
    await send({
        "type": "http.response.start", "status": 413,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close")],
    })  # fmt: skip
    await send({"type": "http.response.body", "body": body})
