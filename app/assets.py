"""The dashboard's files under one versioned URL, cached for a year: repeat visits ask nothing.

``/assets/<version>/<path>`` serves ``static/<path>``, plotly.min.js of the installed plotly
package (``vendor/plotly.min.js``) and ilpo's chart colours (``js/colors.json``) from memory,
each gzipped once. ``version`` hashes every file's content, so a changed file gets a new URL
and an unchanged one is never asked for again (``Cache-Control: immutable``).

``index.html`` (served at ``/`` with ``no-cache``: the one request that can see a new
version) points its stylesheet, plotly.js and entry module into that version and lists every
module as a ``modulepreload``: the browser fetches the whole module graph at once instead of
one import level after another. Modules import each other by relative URL, so they stay
inside the version they were loaded from.
"""

from __future__ import annotations

import gzip
import hashlib
import mimetypes
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "/assets"
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
MIN_GZIP = 1024

MEDIA_TYPES = {
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".html": "text/html; charset=utf-8",
    ".svg": "image/svg+xml",
}

# Absolute references of index.html to the files that move into the version.
_REFERENCE = re.compile(r'(href|src)="/(css|js|vendor)/')
_ENTRY = re.compile(r'<script type="module"')


@dataclass(frozen=True)
class Asset:
    raw: bytes
    gz: bytes | None
    """The gzipped body; None where gzip would not pay (small or already compressed)."""
    media_type: str
    etag: str


def _media_type(path: str) -> str:
    suffix = Path(path).suffix
    return MEDIA_TYPES.get(suffix) or mimetypes.guess_type(path)[0] or "application/octet-stream"


def _asset(raw: bytes, path: str) -> Asset:
    media = _media_type(path)
    compressible = media.startswith(("text/", "application/json", "image/svg"))
    small = len(raw) < MIN_GZIP
    # level 6 for plotly.js (4.8 MB): a few percent larger, several times faster on a busy
    # machine, where the first visit waits for it
    level = 9 if len(raw) < 1_000_000 else 6
    gz = None if small or not compressible else gzip.compress(raw, compresslevel=level, mtime=0)
    return Asset(raw, gz, media, '"' + hashlib.sha256(raw).hexdigest()[:32] + '"')


@dataclass(frozen=True)
class Bundle:
    version: str
    files: dict[str, Asset]
    index: Asset | None
    """index.html pointed into ``version``; None without one."""

    def url(self, path: str) -> str:
        return f"{PREFIX}/{self.version}/{path}"


def _sources(static_dir: Path, extra: dict[str, Path]) -> dict[str, Path]:
    files = {
        p.relative_to(static_dir).as_posix(): p
        for p in sorted(static_dir.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }
    files.update({rel: p for rel, p in extra.items() if p.is_file()})
    return files


def _rewrite_index(html: str, bundle_url: str, modules: list[str]) -> str:
    html = _REFERENCE.sub(lambda m: f'{m.group(1)}="{bundle_url}/{m.group(2)}/', html)
    preloads = "".join(f'<link rel="modulepreload" href="{bundle_url}/{m}">\n  ' for m in modules)
    return _ENTRY.sub(lambda m: preloads + m.group(0), html, count=1)


@dataclass
class AssetStore:
    """The current bundle of ``static_dir`` (plus ``extra`` files), rebuilt when a file changes."""

    static_dir: Path
    extra: dict[str, Path] = field(default_factory=dict)
    _key: tuple[tuple[str, int, int], ...] | None = None
    _bundle: Bundle | None = None
    _old: dict[str, Bundle] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _cache: dict[tuple[str, int, int], Asset] = field(default_factory=dict)

    def current(self) -> Bundle:
        """The bundle of the files as they are now (a stat of each file; reads what changed)."""
        sources = _sources(self.static_dir, self.extra)
        stats = {rel: p.stat() for rel, p in sources.items()}
        key = tuple((rel, s.st_mtime_ns, s.st_size) for rel, s in stats.items())
        with self._lock:
            if self._bundle is not None and key == self._key:
                return self._bundle
            files: dict[str, Asset] = {}
            cache: dict[tuple[str, int, int], Asset] = {}
            for (rel, mtime, size), path in zip(key, sources.values(), strict=True):
                asset = self._cache.get((rel, mtime, size)) or _asset(path.read_bytes(), rel)
                files[rel] = cache[(rel, mtime, size)] = asset
            self._cache = cache
            digest = hashlib.sha256()
            for rel, asset in files.items():
                digest.update(f"{rel}\0{asset.etag}\0".encode())
            version = digest.hexdigest()[:16]
            index = files.pop("index.html", None)
            if index is not None:
                modules = sorted(r for r in files if r.startswith("js/") and r.endswith(".js"))
                html = _rewrite_index(index.raw.decode(), f"{PREFIX}/{version}", modules)
                index = _asset(html.encode(), "index.html")
            if self._bundle is not None:  # a page loaded just before the change still works
                self._old = {self._bundle.version: self._bundle}
            self._bundle = Bundle(version, files, index)
            self._key = key
            return self._bundle

    def lookup(self, version: str, path: str) -> tuple[Asset | None, bool]:
        """The file ``path`` of ``version``; ``(asset, True)`` when it is that version's own
        (immutable), ``(current asset, False)`` for an unknown version (not to be cached)."""
        bundle = self._bundle if self._bundle is not None else self.current()
        if bundle.version != version:
            bundle = self._old.get(version) or self.current()
        asset = bundle.files.get(path)
        return asset, bundle.version == version
