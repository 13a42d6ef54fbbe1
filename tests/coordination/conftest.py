"""A scheduler test bench: a migrated database (SQLite and Postgres, or Postgres alone for
races that need two writers at once) and a clock."""

from datetime import UTC, datetime, timedelta

import pytest

from robomorph.shared.db.engine import make_engine, make_session_factory, migrate
from tests.db.conftest import postgres_db_url, sqlite_db_url  # noqa: F401  (fixtures)


class Clock:
    def __init__(self) -> None:
        self.t = datetime(2026, 1, 1, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += timedelta(seconds=seconds)


@pytest.fixture(params=["sqlite", "postgres"])
def sessions(request):
    url = request.getfixturevalue(f"{request.param}_db_url")
    migrate(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def pg_sessions(postgres_db_url):  # noqa: F811  (the fixture imported above)
    """Postgres only: SQLite has one writer at a time, and the race needs two at once."""
    migrate(postgres_db_url)
    engine = make_engine(postgres_db_url)
    yield make_session_factory(engine)
    engine.dispose()
