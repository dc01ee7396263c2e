"""Request guards: the studio token on mutating requests, cross-site refusal, path confinement.

Deny by default: every method except GET/HEAD/OPTIONS needs ``ILPO_STUDIO_TOKEN`` when it is
set, whatever the route (a route added later is covered without doing anything). The ingest
endpoint is the one exception: it has its own per-job token. A mutating request whose
``Origin`` names another host is refused even without a token, so a web page the user visits
cannot drive a local studio (CSRF, DNS rebinding).
"""

from __future__ import annotations

import hmac
import json
from pathlib import Path
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
INGEST_PREFIX = "/api/ingest/"
TOKEN_HEADER = "x-ilpo-token"


def bearer(headers: dict[str, str]) -> str | None:
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip() or None
    return headers.get(TOKEN_HEADER) or None


class GuardMiddleware:
    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        origin = headers.get("origin")
        if origin and origin != "null" and urlsplit(origin).netloc != headers.get("host", ""):
            await _reject(send, 403, "cross-origin request refused")
            return
        if self.token and not scope["path"].startswith(INGEST_PREFIX):
            given = bearer(headers)
            if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
                await _reject(send, 401, "this studio requires its token (ILPO_STUDIO_TOKEN)")
                return
        await self.app(scope, receive, send)


async def _reject(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class OutsideDataDir(ValueError):
    pass


def confine(root: Path, user_path: str | Path) -> Path:
    """``user_path`` (relative to ``root`` or absolute) resolved, if it stays inside ``root``.

    Symlinks are resolved first, so a link pointing out of the data directory is refused too.
    """
    root = Path(root).resolve()
    raw = Path(user_path)
    if "\x00" in str(user_path):
        raise OutsideDataDir("path contains a NUL byte")
    candidate = (raw if raw.is_absolute() else root / raw).resolve()
    if not candidate.is_relative_to(root):
        raise OutsideDataDir(f"{user_path!s} is outside the data directory")
    return candidate
