"""HTTP methods as the routes define them: ``OPTIONS`` answers with ``Allow``, a method a
path does not have answers 405 with ``Allow`` (``MethodsMiddleware``).

Starlette answers 405 only when every route matching a path refuses the method; a literal
path that a parameter route also matches (``/api/runs/external`` and ``/api/runs/{run_id}``)
then reaches the parameter route and its 422 for the id. A literal route's path is its own:
its methods are the path's.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

from starlette.types import ASGIApp, Receive, Scope, Send

_PARAM = re.compile(r"\{[^}]+\}")


class MethodsMiddleware:
    """``openapi``: the app's OpenAPI document (its paths are the routes, public API)."""

    def __init__(self, app: ASGIApp, openapi: Callable[[], dict[str, Any]]) -> None:
        self.app = app
        self.openapi = openapi
        self._table: tuple[dict[str, set[str]], list[tuple[re.Pattern[str], set[str]]]] | None
        self._table = None

    def table(self) -> tuple[dict[str, set[str]], list[tuple[re.Pattern[str], set[str]]]]:
        """(literal path -> methods, [(parameter path's pattern, methods)])."""
        if self._table is None:  # the routes are complete once the first request comes
            literal: dict[str, set[str]] = {}
            patterns: list[tuple[re.Pattern[str], set[str]]] = []
            for path, operations in self.openapi().get("paths", {}).items():
                methods = {m.upper() for m in operations if m != "parameters"}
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
