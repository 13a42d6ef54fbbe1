"""Request dependencies: the database session, the clock, and the tokens.

Three tokens, three roles: the API token reads and writes the public API, the read token
(optional) only reads it, the worker token only calls `/v1/internal`. Reads need a token
when `app.state.read_access` is `token` (`Settings.read_access_for`), `/metrics` when
`app.state.metrics_access` is.
"""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Query, Request, status
from sqlalchemy.orm import Session

from robomorph.shared.coordination.outbox import Timers


def now() -> datetime:
    return datetime.now(UTC)


def get_session(request: Request) -> Iterator[Session]:
    factory = request.app.state.session_factory
    with factory() as session:
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise


def timers(request: Request) -> Timers:
    """The scheduler's leases, timeouts and limits, from this coordinator's settings."""
    return Timers.from_settings(request.app.state.settings)


def commit_and_send(request: Request, session: Session, tasks: list) -> None:
    """The outbox rule: commit first, then enqueue."""
    session.commit()
    if tasks:
        request.app.state.dispatcher.send(tasks)


SessionDep = Annotated[Session, Depends(get_session)]


def _check(request: Request, authorization: str | None, *which: str) -> None:
    """Pass if the bearer token is one of the settings' tokens `which`, else 401."""
    settings = request.app.state.settings
    given = ""
    if authorization and authorization.lower().startswith("bearer "):
        given = authorization[7:].strip()
    ok = False
    for name in which:
        secret = getattr(settings, name)
        if secret is not None:
            # constant time, every candidate compared, no hint of a value in the reply
            ok |= hmac.compare_digest(given.encode(), secret.get_secret_value().encode())
    if not ok:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail={"code": "unauthorized", "message": "a valid bearer token is required"},
            headers={"WWW-Authenticate": "Bearer"},
        )


def require_api_token(
    request: Request, authorization: Annotated[str | None, Header()] = None
) -> None:
    _check(request, authorization, "api_token")


def require_worker_token(
    request: Request, authorization: Annotated[str | None, Header()] = None
) -> None:
    _check(request, authorization, "worker_token")


def require_read_access(
    request: Request, authorization: Annotated[str | None, Header()] = None
) -> None:
    if request.app.state.read_access == "token":
        _check(request, authorization, "api_token", "read_token")


def require_metrics_access(
    request: Request, authorization: Annotated[str | None, Header()] = None
) -> None:
    if request.app.state.metrics_access == "token":
        _check(request, authorization, "api_token", "read_token")


ApiAuth = Depends(require_api_token)
WorkerAuth = Depends(require_worker_token)
ReadAuth = Depends(require_read_access)
MetricsAuth = Depends(require_metrics_access)


# Ids and attempt numbers are bounded so no input can overflow a database integer.
MAX_ID = 2**62
RowId = Annotated[int, Path(ge=1, le=MAX_ID)]
Attempt = Annotated[int, Query(ge=1, le=1_000_000)]
RunId = Annotated[str, Path(min_length=1, max_length=64)]
WorkerName = Annotated[str, Path(min_length=1, max_length=121)]
