"""Request dependencies: the database session, the clock, and the two tokens."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Query, Request, status
from sqlalchemy.orm import Session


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


def commit_and_send(request: Request, session: Session, tasks: list) -> None:
    """The outbox rule: commit first, then enqueue."""
    session.commit()
    if tasks:
        request.app.state.dispatcher.send(tasks)


SessionDep = Annotated[Session, Depends(get_session)]


def _check(request: Request, authorization: str | None, which: str) -> None:
    expected = getattr(request.app.state.settings, which).get_secret_value()
    given = ""
    if authorization and authorization.lower().startswith("bearer "):
        given = authorization[7:].strip()
    # constant time, and no hint of the expected value in the reply
    if not hmac.compare_digest(given.encode(), expected.encode()):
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


ApiAuth = Depends(require_api_token)
WorkerAuth = Depends(require_worker_token)


# Ids and attempt numbers are bounded so no input can overflow a database integer.
MAX_ID = 2**62
RowId = Annotated[int, Path(ge=1, le=MAX_ID)]
Attempt = Annotated[int, Query(ge=1, le=1_000_000)]
RunId = Annotated[str, Path(min_length=1, max_length=64)]
WorkerName = Annotated[str, Path(min_length=1, max_length=121)]
