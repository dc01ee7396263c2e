"""The dashboard's entry page and its versioned files (``app.assets``).

- ``GET /`` and ``/index.html``: the page, pointed into the current version (``no-cache``,
  revalidated by ETag: the one request a repeat visit makes before its first chart).
- ``GET /assets/{version}/{path}``: a file of that version, cached for a year (immutable).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response

from app import compression
from app.assets import IMMUTABLE, REVALIDATE, Asset, AssetStore

router = APIRouter(include_in_schema=False)


def store_of(request: Request) -> AssetStore:
    store: AssetStore = request.app.state.assets
    return store


def respond(request: Request, asset: Asset, cache_control: str) -> Response:
    """``asset`` gzipped when the client accepts it; 304 on a matching ETag."""
    return compression.serve(request, asset, asset.media_type, cache_control)


@router.get("/")
@router.get("/index.html")
def index(request: Request) -> Response:
    page = store_of(request).current().index
    if page is None:
        raise HTTPException(404, "the dashboard (static/index.html) is not installed")
    return respond(request, page, REVALIDATE)


@router.get("/assets/{version}/{path:path}")
def asset(request: Request, version: str, path: str) -> Response:
    found, own = store_of(request).lookup(version, path)
    if found is None:
        raise HTTPException(404, f"no dashboard file {path}")
    # A page of an older version gets today's file, never cached under the old URL.
    return respond(request, found, IMMUTABLE if own else REVALIDATE)
