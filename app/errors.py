"""Error replies and JSON rendering shared by every route.

- ``ERRORS(404, 409)``: the ``responses=`` of a route, so the OpenAPI document lists every
  status a route can answer (schemathesis holds the server to it);
- ``validation_error``: a pydantic error as FastAPI's 422 ``detail`` array;
- ``SafeJSONResponse``: the default response class; JSON has no NaN or Infinity, so a
  non-finite number that reached a reply (an old row, a computed value) is written as null
  instead of failing the request.
"""

from __future__ import annotations

import json
import math
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ValidationError


class ErrorMessage(BaseModel):
    """Every error but validation: ``{"detail": "what went wrong"}``."""

    detail: str


_WHY = {
    400: "Bad request (a Host header this studio does not answer to)",
    401: "Missing or wrong token",
    403: "Cross-origin request refused",
    404: "Not found",
    409: "The job or dataset is in a state that does not allow this",
    413: "Request body over the limit",
    415: "Unsupported request content type",
    503: "The database is locked by another writer: retry after ``Retry-After`` seconds",
}


def ERRORS(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {code: {"model": ErrorMessage, "description": _WHY[code]} for code in codes}


def validation_error(exc: ValidationError, where: str = "body", limit: int = 20) -> HTTPException:
    detail = [
        {"loc": [where, *e["loc"]], "msg": e["msg"], "type": e["type"]}
        for e in exc.errors()[:limit]
    ]
    return HTTPException(422, detail)


def finite_or_null(obj: Any) -> Any:
    """``obj`` with every NaN and +-Infinity replaced by None (recursively)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_null(v) for v in obj]
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` that writes null for non-finite numbers (never bare NaN/Infinity)."""
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError:  # rare: only then is the value walked
        return json.dumps(finite_or_null(obj), allow_nan=False, **kwargs)


class SafeJSONResponse(JSONResponse):
    def render(self, content: Any) -> bytes:
        return dumps(content, ensure_ascii=False, separators=(",", ":")).encode("utf-8")


EVENT_STREAM: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "Server-Sent Events (see docs/api.md, *SSE*)",
        # each message is one of SseMessage's (app.sse): ``event: <name>``, ``data: <JSON>``
        "content": {"text/event-stream": {"schema": {"$ref": "#/components/schemas/SseMessage"}}},
    }
}
EXPORT: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "CSV ``step,key,value`` rows, or JSON ``{run_id, series}``",
        "content": {
            "text/csv": {"schema": {"type": "string"}},
            "application/json": {"schema": {"type": "object"}},
        },
    }
}
BINARY: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The file",
        "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
    }
}
JSON_FILE: dict[int | str, dict[str, Any]] = {
    200: {"description": "The JSON file", "content": {"application/json": {}}}
}


_ERROR_REF = "#/components/schemas/ErrorMessage"


MUTATING = frozenset({"post", "put", "patch", "delete"})


def document_common_errors(schema: dict[str, Any]) -> None:
    """Statuses many routes share, documented here once (a route added later is covered too):
    400 for every operation (a ``Host`` this studio does not answer to; for a JSON body also
    a body that is not UTF-8), 404 for every operation with a path parameter (it names
    something that may not exist), 401 and 403 for every mutating one (the guard), 413 for
    every body (``app.limits``), 503 with ``Retry-After`` for every mutating one (the
    database locked past its busy timeout)."""
    error = {"application/json": {"schema": {"$ref": _ERROR_REF}}}
    retry = {"Retry-After": {"description": "Seconds to wait", "schema": {"type": "integer"}}}
    for path, operations in schema.get("paths", {}).items():
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            responses.setdefault("400", {"description": _WHY[400], "content": error})
            if "{" in path:
                responses.setdefault("404", {"description": _WHY[404], "content": error})
            if method in MUTATING:
                for code in (401, 403):
                    responses.setdefault(str(code), {"description": _WHY[code], "content": error})
                responses.setdefault(
                    "503", {"description": _WHY[503], "content": error, "headers": retry}
                )
            if "requestBody" in operation:
                responses.setdefault("413", {"description": _WHY[413], "content": error})
