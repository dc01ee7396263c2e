"""Smaller responses: gzip for the dashboard's files and the JSON API, a precompressed plotly.js.

``GZipMiddleware`` compresses every response of at least ``MIN_SIZE`` bytes for clients that
accept gzip; Starlette excludes ``text/event-stream`` from it, so SSE frames are never buffered
(the test checks it). plotly.min.js (4.8 MB) is compressed once per process and served with a
strong ETag and a day of caching, instead of being compressed again on every request.
"""

from __future__ import annotations

import gzip
import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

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
class Precompressed:
    raw: bytes
    gz: bytes
    etag: str


@lru_cache(maxsize=4)
def precompressed(path: Path, mtime_ns: int) -> Precompressed:
    """``path`` read and gzipped once (the cache key includes its mtime)."""
    raw = path.read_bytes()
    etag = '"' + hashlib.sha256(raw).hexdigest()[:32] + '"'
    return Precompressed(raw=raw, gz=gzip.compress(raw, compresslevel=9, mtime=0), etag=etag)


def static_file(request: Request, path: Path, media_type: str) -> Response:
    """A large, rarely changing file: gzip when accepted, 304 on a matching ETag."""
    blob = precompressed(path, path.stat().st_mtime_ns)
    headers = {"Cache-Control": CACHE_CONTROL, "ETag": blob.etag, "Vary": "Accept-Encoding"}
    if request.headers.get("if-none-match") == blob.etag:
        return Response(status_code=304, headers=headers)
    if "gzip" in request.headers.get("accept-encoding", "").lower():
        headers["Content-Encoding"] = "gzip"
        return Response(blob.gz, media_type=media_type, headers=headers)
    return Response(blob.raw, media_type=media_type, headers=headers)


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
