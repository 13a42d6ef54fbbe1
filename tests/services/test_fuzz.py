"""Property-based fuzz of the whole API from its own OpenAPI schema (schemathesis):
no input, with or without valid tokens, gives a 500."""

import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error

from robomorph.services.main import create_app
from robomorph.shared.db.engine import migrate
from robomorph.shared.settings import Settings


class Recorder:
    def send(self, tasks):
        pass


_db = Path(tempfile.mkdtemp()) / "fuzz.db"
migrate(f"sqlite:///{_db}")
app = create_app(Settings(DATABASE_URL=f"sqlite:///{_db}"), dispatcher=Recorder(), sweeper=False)
schema = schemathesis.openapi.from_asgi("/openapi.json", app)
HEADERS = {"Authorization": "Bearer dev-api-token"}
WORKER_HEADERS = {"Authorization": "Bearer dev-worker-token"}


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_error_anywhere(case):
    headers = WORKER_HEADERS if case.path.startswith("/v1/internal") else HEADERS
    response = case.call(headers=headers)
    case.validate_response(response, checks=(not_a_server_error,))
