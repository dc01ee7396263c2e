"""The app factory: ``create_app(settings)`` wires the service, routes, guard and static files.

Run with ``ilpo serve`` (see ``app.cli``) or ``uvicorn --factory app.main:create_app``.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from starlette.concurrency import run_in_threadpool

from app import __version__, compression, sse
from app.api import (
    analyses,
    assets,
    catalog,
    dashboard,
    estimate,
    ids,
    ingest,
    paper,
    runs,
    sweeps,
    system,
)
from app.assets import AssetStore
from app.errors import ErrorMessage, SafeJSONResponse, document_common_errors
from app.executors import Executor
from app.limits import BodyLimitMiddleware, route_limit
from app.methods import MethodsMiddleware
from app.models import AnalysisCreate
from app.security import GuardMiddleware
from app.service import Conflict, Invalid, Studio
from app.settings import Settings
from app.wire import IngestBatch, json_problem
from ilpo.paper.figures import COLORS_FILE

DESCRIPTION = """Train, watch and diagnose imitation learning from observations with latent
policies (ILPO, ILPO-MP, guided ILPO-MP). See docs/api.md for the SSE and ingest formats."""


def _conflict(_: Request, exc: Conflict) -> SafeJSONResponse:
    """The request does not fit the job's state."""
    return SafeJSONResponse({"detail": str(exc)}, status_code=409)


def _invalid(_: Request, exc: Invalid) -> SafeJSONResponse:
    """A field pydantic could not judge, reported in FastAPI's validation format."""
    detail = [{"loc": ["body", exc.field], "msg": str(exc), "type": "value_error"}]
    return SafeJSONResponse({"detail": detail}, status_code=422)


def _request_invalid(_: Request, exc: RequestValidationError) -> SafeJSONResponse:
    """FastAPI's 422, rendered without failing on a non-finite input it echoes back. An
    echoed input that is a container or text UTF-8 cannot hold is left out: echoing a body
    nested thousands deep (or 1 MiB of it) back would cost what refusing it saved."""
    errors = []
    for error in exc.errors()[:20]:
        echo = error.get("input")
        if isinstance(echo, dict | list) or (isinstance(echo, str) and json_problem(echo)):
            error = {k: v for k, v in error.items() if k != "input"}
        errors.append(error)
    return SafeJSONResponse({"detail": jsonable_encoder(errors)}, status_code=422)


def _not_utf8(_: Request, exc: UnicodeEncodeError) -> SafeJSONResponse:
    """Text UTF-8 cannot hold (a lone surrogate, ``"\\ud800"`` in JSON) that reached the
    database or a reply through a field no validator guards: the request's fault, not a 500.
    Nothing is stored: the database refuses the text before its transaction commits."""
    msg = f"the request holds text that is not valid UTF-8 (a lone surrogate): {exc.reason}"
    return SafeJSONResponse(
        {"detail": [{"loc": ["body"], "msg": msg, "type": "value_error"}]}, status_code=422
    )


BUSY_RETRY_AFTER_S = 1


def _database_busy(_: Request, exc: OperationalError) -> SafeJSONResponse:
    """The database stayed locked past its busy timeout (another process writes to it):
    503 with ``Retry-After``, which workers and ``StudioSink`` retry; any other
    operational error stays a 500."""
    text = str(exc.orig if exc.orig is not None else exc).lower()
    if "locked" not in text and "busy" not in text:
        raise exc
    return SafeJSONResponse(
        {"detail": "the database is busy (locked by another writer): retry shortly"},
        status_code=503,
        headers={"Retry-After": str(BUSY_RETRY_AFTER_S)},
    )


class StudioAPI(FastAPI):
    """The service's app: FastAPI's, with the OpenAPI document completed (``openapi``)."""

    def openapi(self) -> dict[str, Any]:
        if self.openapi_schema:
            return self.openapi_schema
        schema = get_openapi(
            title=self.title, version=self.version, description=self.description, routes=self.routes
        )
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        # The ingest body is parsed by pydantic's JSON path, so FastAPI does not see the model;
        # AnalysisCreate's 64-bit id bound would reach the document as a float (2**63, FastAPI's
        # OpenAPI model holds bounds as floats): both come as pydantic writes them.
        for model in (IngestBatch, AnalysisCreate):
            exact = model.model_json_schema(ref_template="#/components/schemas/{model}")
            components.update(exact.pop("$defs", {}))
            components[model.__name__] = exact
        components["ErrorMessage"] = ErrorMessage.model_json_schema()
        for name, component in sse.openapi_components().items():  # the SSE messages
            components.setdefault(name, component)
        document_common_errors(schema)
        self.openapi_schema = schema
        return schema


def create_app(settings: Settings | None = None, executor: Executor | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    studio = Studio(settings, executor)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        await run_in_threadpool(studio.startup)
        try:
            yield
        finally:
            await run_in_threadpool(studio.shutdown)

    app = StudioAPI(
        title="ILPO Studio",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        default_response_class=SafeJSONResponse,  # non-finite numbers as null, never a 500
    )
    app.state.studio = studio
    app.state.settings = settings
    # Inside the guard: a refused request is not read at all; an admitted one is counted.
    app.add_middleware(BodyLimitMiddleware, limit=route_limit(settings))
    app.add_middleware(MethodsMiddleware, routes=lambda: app.routes)  # OPTIONS, 405 + Allow
    app.add_middleware(
        GuardMiddleware, token=settings.token_value, trusted_hosts=settings.trusted_hosts
    )
    compression.install(app)  # outermost: compresses what the guard lets through
    # The service's own errors, translated once for every route.
    # (FastAPI's decorator, as add_exception_handler's type takes only handlers of Exception)
    app.exception_handler(Conflict)(_conflict)
    app.exception_handler(Invalid)(_invalid)
    app.exception_handler(RequestValidationError)(_request_invalid)
    app.exception_handler(UnicodeEncodeError)(_not_utf8)
    app.exception_handler(OperationalError)(_database_busy)
    for module in (
        dashboard, runs, sweeps, analyses, ingest, catalog, paper, system, estimate, ids,
    ):  # fmt: skip
        app.include_router(module.router)

    static = settings.static_dir
    if (static / "index.html").is_file():
        # index.html and the versioned files first; the mount keeps the plain paths working
        extra = {"js/colors.json": COLORS_FILE}
        if (plotly := system.plotly_js()) is not None:
            extra["vendor/plotly.min.js"] = plotly
        app.state.assets = AssetStore(static, extra)
        app.include_router(assets.router)
        app.mount("/", StaticFiles(directory=static, html=True), name="static")
    else:
        app.add_api_route("/", system.placeholder, include_in_schema=False)
    return app
