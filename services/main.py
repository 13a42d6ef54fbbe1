"""The FastAPI application: routes, error mapping, access, body limits, CORS, metrics, the
sweeper.

`create_app()` builds it from the validated settings and the address it will be served
on (which decides the default read access, `Settings.read_access_for`); `robomorph
serve` runs migrations first, then uvicorn with this app.
"""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse

from robomorph.services.background import Sweeper
from robomorph.services.limits import BodyLimit
from robomorph.services.metrics import AppMetrics, RequestLatency
from robomorph.services.routes import designs, health, internal, runs, workers
from robomorph.shared.coordination.runs import StateError
from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.errors import DesignError, NotFoundError, RoboMorphError
from robomorph.shared.llm.endpoints import EndpointNotAllowed
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings, get_settings

API_VERSION = "1"

# Domain errors to HTTP statuses, in one place.
STATUS = {NotFoundError: 404, StateError: 409, DesignError: 422, EndpointNotAllowed: 422}


def _status(exc: RoboMorphError) -> int:
    for cls, code in STATUS.items():
        if isinstance(exc, cls):
            return code
    return 400


def create_app(
    settings: Settings | None = None,
    *,
    dispatcher=None,
    sweeper: bool = True,
    host: str = "127.0.0.1",
) -> FastAPI:
    settings = settings or get_settings()
    engine = make_engine(settings.database_url)
    session_factory = make_session_factory(engine)
    if dispatcher is None:
        from robomorph.services.dispatch import CeleryDispatcher

        dispatcher = CeleryDispatcher(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        loop = Sweeper(session_factory, dispatcher, settings) if sweeper else None
        if loop:
            loop.start()
        yield
        if loop:
            loop.stop()
        engine.dispose()

    app = FastAPI(
        title="RoboMorph coordinator",
        version=API_VERSION,
        description="Evolution runs, designs, evaluations and GPU workers. Mutating endpoints "
        "need `Authorization: Bearer $ROBOMORPH_API_TOKEN`; with `ROBOMORPH_READ_ACCESS=token` "
        "reads need it or `$ROBOMORPH_READ_TOKEN`; `/v1/internal` is for workers.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.session_factory = session_factory
    app.state.dispatcher = dispatcher
    app.state.read_access = settings.read_access_for(host)
    app.state.metrics_access = settings.metrics_access or app.state.read_access
    app.state.metrics = AppMetrics(session_factory)
    app.add_middleware(
        BodyLimit,
        max_body_bytes=settings.max_body_bytes,
        max_upload_bytes=settings.max_upload_bytes,
    )
    if settings.cors_origin_list:  # outside the limit, so a 413 carries CORS headers
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origin_list,
            allow_methods=["GET", "POST"], allow_headers=["Authorization", "Content-Type"],
        )  # fmt: skip
    # added last, so outermost: it times the requests the body limit refuses, too
    app.add_middleware(RequestLatency, histogram=app.state.metrics.request_seconds)

    @app.exception_handler(RoboMorphError)
    async def _domain_error(request: Request, exc: RoboMorphError) -> JSONResponse:
        detail: dict = {"code": exc.code, "message": exc.message}
        if isinstance(exc, EndpointNotAllowed):  # shaped like a validation error
            detail["errors"] = [{"field": exc.field, "message": exc.message, "type": exc.code}]
            detail["allowed"] = exc.allowed
        return JSONResponse({"detail": detail}, status_code=_status(exc))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = []
        for e in exc.errors():
            loc = [str(p) for p in e.get("loc", ()) if p not in ("body", "query", "path")]
            errors.append(
                {
                    "field": ".".join(loc) or "body",
                    "message": e.get("msg", ""),
                    "type": e.get("type"),
                }
            )
        detail = {"code": "validation_error", "message": "; ".join(f"{x['field']}: {x['message']}" for x in errors),
                  "errors": errors}  # fmt: skip
        if any(x["field"] == "protocol" for x in errors):  # a worker of another version
            detail["code"] = "protocol_mismatch"
            detail["message"] = (
                f"this coordinator speaks worker protocol {PROTOCOL}; the message is of "
                f"another version or of none (upgrade the worker): {detail['message']}"
            )
            detail["protocol"] = PROTOCOL
        return JSONResponse({"detail": detail}, status_code=422)

    for module in (runs, designs, workers, internal, health):
        app.include_router(module.router)
    try:
        from robomorph.services import dashboard

        app.include_router(dashboard.router)
    except ImportError:
        pass
    return app
