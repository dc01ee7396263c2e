"""A body limit per route, counted on the streamed body (``BodyLimitMiddleware``).

Every request body is counted as it arrives, whatever the route does with it: a declared
``Content-Length`` over the route's limit is answered 413 before a byte is read, and a body
that streams past it (chunked, or lying about its length) is cut off with 413 at the first
chunk over. So no JSON route holds more than its limit in memory: ``POST /api/datasets``
may send ``upload_limit`` bytes, ``/api/ingest/{id}`` ``ingest_limit``, every other route
``body_limit`` (``ILPO_STUDIO_BODY_LIMIT``, 1 MiB by default: a run or sweep config is a
few KiB).
"""

from __future__ import annotations

import json
from collections.abc import Callable

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.settings import Settings


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when the body passes its route's limit (413)."""

    def __init__(self, limit: int, what: str) -> None:
        super().__init__(413, f"request body over the {limit}-byte limit of {what}")
        self.limit = limit


def route_limit(settings: Settings) -> Callable[[str, str], tuple[int, str]]:
    """(method, path) -> (the route's body limit in bytes, how the 413 names it)."""

    def limit(method: str, path: str) -> tuple[int, str]:
        if path.startswith("/api/ingest/"):
            return settings.ingest_limit, "ingest batches (ILPO_STUDIO_INGEST_LIMIT)"
        if method == "POST" and path.rstrip("/") == "/api/datasets":
            return settings.upload_limit, "uploads (ILPO_STUDIO_UPLOAD_LIMIT)"
        return settings.body_limit, "this route (ILPO_STUDIO_BODY_LIMIT)"

    return limit


class BodyLimitMiddleware:
    def __init__(self, app: ASGIApp, limit: Callable[[str, str], tuple[int, str]]) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit, what = self.limit(scope["method"], scope["path"])
        for key, value in scope["headers"]:
            if key == b"content-length":
                declared = value.decode("latin-1").strip()
                if declared.isdigit() and int(declared) > limit:
                    await _too_large(send, BodyTooLarge(limit, what))
                    return
        seen = 0
        started = False

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit, what)
            return message

        async def tracked(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted, tracked)
        except BodyTooLarge as exc:  # read outside a route (a middleware): answered here
            if started:
                raise
            await _too_large(send, exc)


async def _too_large(send: Send, exc: BodyTooLarge) -> None:
    body = json.dumps({"detail": exc.detail}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),  # the rest of the body is not read
    ]
    await send({"type": "http.response.start", "status": 413, "headers": headers})
    await send({"type": "http.response.body", "body": body})
