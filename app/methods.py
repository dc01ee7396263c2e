"""HTTP methods as the routes define them: ``OPTIONS`` answers with ``Allow``, a method a
path does not have answers 405 with ``Allow`` (``MethodsMiddleware``).

Starlette answers 405 only when every route matching a path refuses the method; a literal
path that a parameter route also matches (``/api/runs/external`` and ``/api/runs/{run_id}``)
then reaches the parameter route and its 422 for the id. A literal route's path is its own:
its methods are the path's.

The table comes from the app's routes (those in the OpenAPI document, the public API), not
from the document itself: building that took 1.2 s of CPU on a server's first request.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable
from typing import Any

from fastapi.routing import APIRoute
from starlette.types import ASGIApp, Receive, Scope, Send

_PARAM = re.compile(r"\{[^}]+\}")


def public_methods(routes: Iterable[Any]) -> dict[str, set[str]]:
    """Path (as the OpenAPI document writes it) -> its methods, over the routes in the schema."""
    try:  # FastAPI >= 0.16x keeps an included router whole: each route seen as included
        from fastapi.routing import iter_route_contexts
    except ImportError:  # older: the app's routes are the included ones already
        included: Iterable[Any] = [r for r in routes if isinstance(r, APIRoute)]
    else:
        included = [
            r for r in iter_route_contexts(list(routes)) if isinstance(r.original_route, APIRoute)
        ]
    table: dict[str, set[str]] = {}
    for route in included:
        if route.include_in_schema:
            methods = {m.upper() for m in route.methods or ()}
            table.setdefault(str(route.path_format), set()).update(methods)
    return table


class MethodsMiddleware:
    """``routes``: the app's routes, read when the first request comes (they are complete)."""

    def __init__(self, app: ASGIApp, routes: Callable[[], Iterable[Any]]) -> None:
        self.app = app
        self.routes = routes
        self._table: tuple[dict[str, set[str]], list[tuple[re.Pattern[str], set[str]]]] | None
        self._table = None

    def table(self) -> tuple[dict[str, set[str]], list[tuple[re.Pattern[str], set[str]]]]:
        """(literal path -> methods, [(parameter path's pattern, methods)])."""
        if self._table is None:  # the routes are complete once the first request comes
            literal: dict[str, set[str]] = {}
            patterns: list[tuple[re.Pattern[str], set[str]]] = []
            for path, methods in public_methods(self.routes()).items():
                if "{" in path:
                    parts = _PARAM.split(path)
                    regex = "[^/]+".join(re.escape(part) for part in parts)
                    patterns.append((re.compile(f"^{regex}$"), methods))
                else:
                    literal[path] = methods
            self._table = (literal, patterns)
        return self._table

    def allowed(self, path: str) -> set[str]:
        """The methods of the routes at ``path`` (empty: no route has it)."""
        literal, patterns = self.table()
        if path in literal:  # a literal route's path is its own
            return set(literal[path])
        methods: set[str] = set()
        for pattern, of in patterns:
            if pattern.match(path):
                methods |= of
        return methods

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not scope["path"].startswith("/api/"):
            await self.app(scope, receive, send)
            return
        method, path = scope["method"], scope["path"]
        allowed = self.allowed(path)
        if allowed and (method == "OPTIONS" or method not in allowed):
            allow = ", ".join(sorted(allowed | {"OPTIONS"}))
            if method == "OPTIONS":
                await _answer(send, 204, allow, None)
            else:
                await _answer(send, 405, allow, f"{method} is not allowed here ({allow})")
            return
        await self.app(scope, receive, send)


async def _answer(send: Send, status: int, allow: str, detail: str | None) -> None:
    body = b"" if detail is None else json.dumps({"detail": detail}).encode()
    headers = [(b"allow", allow.encode()), (b"content-length", str(len(body)).encode())]
    if body:
        headers.append((b"content-type", b"application/json"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
