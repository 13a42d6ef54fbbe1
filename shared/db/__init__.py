"""Persistence: SQLAlchemy 2 models, engines (SQLite or Postgres) and queries.

Imported by the coordinator and the embedded runner; never by GPU workers, which talk to
the coordinator over HTTP.
"""

from robomorph.shared.db.engine import make_engine, make_session_factory, migrate
from robomorph.shared.db.models import (
    Base,
    DesignRow,
    Evaluation,
    Generation,
    LLMCall,
    Recheck,
    Run,
    Worker,
)

__all__ = [
    "Base", "DesignRow", "Evaluation", "Generation", "LLMCall", "Recheck", "Run", "Worker",
    "make_engine", "make_session_factory", "migrate",
]  # fmt: skip
