"""Request guards: trusted hosts, the studio token on mutating requests, cross-site refusal,
path confinement.

- Every request must name a trusted host in its ``Host`` header (loopback names by default,
  ``ILPO_STUDIO_ALLOWED_HOSTS`` otherwise), else 400: a DNS-rebinding page (``Host:
  evil.example``) reads and writes nothing.
- Every mutating request (any method but GET/HEAD/OPTIONS) that carries an ``Origin`` must
  come from a trusted host on this server's port, else 403; ``Origin: null`` (sandboxed
  frames, some redirects) is refused. Scripts send no Origin and are not affected.
- Deny by default: every mutating request needs ``ILPO_STUDIO_TOKEN`` when it is set,
  whatever the route (a route added later is covered without doing anything). The ingest
  endpoint is the one exception: it has its own per-job token.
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


def split_host(value: str, scheme: str = "http") -> tuple[str, int | None]:
    """``host[:port]`` (IPv6 in brackets) -> (lower-case host, port or the scheme's default)."""
    try:
        parts = urlsplit(f"//{value}")
        host, port = (parts.hostname or ""), parts.port
    except ValueError:  # a port that is not a number
        return "", None
    if port is None:
        port = {"http": 80, "ws": 80, "https": 443, "wss": 443}.get(scheme)
    return host.lower().rstrip("."), port


class GuardMiddleware:
    def __init__(
        self, app: ASGIApp, token: str | None, trusted_hosts: frozenset[str] | None = None
    ) -> None:
        self.app = app
        self.token = token
        self.trusted = trusted_hosts or frozenset({"*"})

    def _trusted(self, host: str) -> bool:
        return "*" in self.trusted or host in self.trusted

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":  # lifespan (the studio has no websockets)
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host, port = split_host(headers.get("host", ""), scope.get("scheme", "http"))
        if not self._trusted(host):
            await _reject(send, 400, f"this studio does not answer to the host {host!r}")
            return
        if scope["method"] in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        origin = headers.get("origin")
        if origin is not None and not self._same_site(origin, host, port):
            await _reject(send, 403, f"cross-origin request refused (Origin: {origin[:100]})")
            return
        if self.token and not scope["path"].startswith(INGEST_PREFIX):
            # Either header may carry it (a client can send a job's ingest token as Bearer
            # and the studio token as X-ILPO-Token at once).
            given = [t for t in (bearer(headers), headers.get(TOKEN_HEADER)) if t]
            if not any(hmac.compare_digest(t.encode(), self.token.encode()) for t in given):
                await _reject(send, 401, "this studio requires its token (ILPO_STUDIO_TOKEN)")
                return
        await self.app(scope, receive, send)

    def _same_site(self, origin: str, host: str, port: int | None) -> bool:
        """An Origin of a trusted host on this server's port ("null" never is)."""
        try:
            parts = urlsplit(origin.strip())
        except ValueError:  # e.g. an unclosed IPv6 bracket
            return False
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False
        o_host, o_port = split_host(parts.netloc, parts.scheme)
        if not o_host or o_port != port:
            return False
        if "*" in self.trusted:  # any host: then only the request's own
            return o_host == host
        return o_host in self.trusted


async def _reject(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


MAX_NAME = 255
"""Longest file name component (the file systems' NAME_MAX)."""
MAX_PATH = 4096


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
    if len(str(user_path)) > MAX_PATH or any(len(p) > MAX_NAME for p in raw.parts):
        raise OutsideDataDir(
            f"path too long (at most {MAX_NAME} characters a component, {MAX_PATH} in all)"
        )
    try:
        candidate = (raw if raw.is_absolute() else root / raw).resolve()
    except OSError as exc:  # e.g. a symlink loop
        raise OutsideDataDir(f"{str(user_path)[:200]} cannot be resolved: {exc.strerror}") from None
    if not candidate.is_relative_to(root):
        raise OutsideDataDir(f"{user_path!s} is outside the data directory")
    return candidate
