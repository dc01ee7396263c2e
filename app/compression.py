"""Smaller responses: gzip for the dashboard's files and the JSON API, precompressed replies.

``GZipMiddleware`` compresses every response of at least ``MIN_SIZE`` bytes for clients that
accept gzip; Starlette excludes ``text/event-stream`` from it, so SSE frames are never buffered
(the test checks it). What is served many times as it is is compressed once (``Encoded``) and
served with its ETag (``serve``: 304 on ``If-None-Match``): plotly.min.js (4.8 MB, once per
process, a day of caching) and the cached metric replies (``app.queries.metric_reads``, once
per reply, revalidated on every use).
"""

from __future__ import annotations

import gzip
import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Protocol

from fastapi import FastAPI, Request
from fastapi.responses import Response
from starlette.middleware.gzip import GZipMiddleware

from app.models import SeriesData

MIN_SIZE = 1024
CACHE_CONTROL = "public, max-age=86400"


def install(app: FastAPI) -> None:
    """gzip for static files and JSON (SSE stays uncompressed and unbuffered)."""
    app.add_middleware(GZipMiddleware, minimum_size=MIN_SIZE, compresslevel=6)


def accepts_gzip(request: Request) -> bool:
    """The client takes gzip (``Accept-Encoding``, as the gzip middleware reads it)."""
    return "gzip" in request.headers.get("accept-encoding", "").lower()


@dataclass(frozen=True)
class Encoded:
    """A body as it is served many times: itself, gzipped once (None below ``MIN_SIZE``,
    which is sent as it is) and its ETag, weak: one validator for both encodings (a 304
    answers ``If-None-Match`` whichever the client took; ``Vary`` keeps caches apart)."""

    raw: bytes
    gz: bytes | None
    etag: str

    @classmethod
    def of(cls, raw: bytes, level: int = 6) -> Encoded:
        gz = gzip.compress(raw, compresslevel=level, mtime=0) if len(raw) >= MIN_SIZE else None
        return cls(raw, gz, f'W/"{hashlib.blake2b(raw, digest_size=16).hexdigest()}"')

    @property
    def size(self) -> int:
        return len(self.raw) + len(self.gz or b"")


def not_modified(request: Request, etag: str) -> bool:
    """``If-None-Match`` names ``etag`` (weak comparison, as RFC 9110 asks for it) or is *."""
    given = request.headers.get("if-none-match")
    if not given:
        return False
    tags = {tag.strip().removeprefix("W/") for tag in given.split(",")}
    return "*" in tags or etag.removeprefix("W/") in tags


class Servable(Protocol):
    """What ``serve`` sends: ``Encoded``, a dashboard file (``app.assets.Asset``)."""

    @property
    def raw(self) -> bytes: ...
    @property
    def gz(self) -> bytes | None: ...
    @property
    def etag(self) -> str: ...


def serve(request: Request, body: Servable, media_type: str, cache_control: str) -> Response:
    """``body`` gzipped when the client takes it, or 304 when the client holds it already."""
    headers = {"Cache-Control": cache_control, "ETag": body.etag, "Vary": "Accept-Encoding"}
    if not_modified(request, body.etag):
        return Response(status_code=304, headers=headers)
    if body.gz is not None and accepts_gzip(request):
        # Content-Encoding set: the gzip middleware passes it through as it is
        headers["Content-Encoding"] = "gzip"
        return Response(body.gz, media_type=media_type, headers=headers)
    return Response(body.raw, media_type=media_type, headers=headers)


@lru_cache(maxsize=4)
def precompressed(path: Path, mtime_ns: int) -> Encoded:
    """``path`` read and gzipped once (the cache key includes its mtime)."""
    return Encoded.of(path.read_bytes(), level=9)


def static_file(request: Request, path: Path, media_type: str) -> Response:
    """A large, rarely changing file: gzip when accepted, 304 on a matching ETag."""
    return serve(request, precompressed(path, path.stat().st_mtime_ns), media_type, CACHE_CONTROL)


def _round(values: list[float | None] | None, digits: int) -> list[float | None] | None:
    if values is None:
        return None
    return [None if v is None else float(f"{v:.{digits}g}") for v in values]


def round_series(data: SeriesData, digits: int) -> SeriesData:
    """A series' values with ``digits`` significant digits (what a chart can show)."""
    return data.model_copy(
        update={
            "values": _round(data.values, digits),
            "min": _round(data.min, digits),
            "max": _round(data.max, digits),
        }
    )
