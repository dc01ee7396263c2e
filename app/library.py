"""The service's window on the ``ilpo`` library's catalog, without importing torch.

The server imports ``ilpo.config``, ``ilpo.environments.registry`` and ``ilpo.data.datasets``
(gymnasium and numpy,
never torch). Anything that needs torch runs in a worker.
"""

from __future__ import annotations

import os
import struct
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Any

from app.models import EnvPublic


def shipped_experts() -> list[dict[str, Any]]:
    from ilpo.experts import shipped_experts as library_experts

    return library_experts()


@lru_cache(maxsize=1)
def env_infos() -> tuple[EnvPublic, ...]:
    from ilpo.environments.registry import paper_env_infos

    shipped = {m.get("env_id") for m in shipped_experts() if m.get("weights_present")}
    return tuple(
        EnvPublic(
            env_id=e.env_id,
            n_actions=e.n_actions,
            obs_shape=list(e.obs_shape),
            pixels=e.pixels,
            expert=e.expert,
            expert_shipped=e.expert in shipped,
            description=e.description,
        )
        for e in paper_env_infos()
    )


class UploadRejected(ValueError):
    pass


MAX_MEMBERS = 256
"""Most members of an uploaded archive (a dataset has a handful of arrays)."""
MAX_DIRECTORY_BYTES = 1024 * 1024
"""Largest central directory of an uploaded archive (MAX_MEMBERS entries with long names)."""
_EOCD = struct.Struct("<4s4H2LH")
_ZIP64_LOCATOR = struct.Struct("<4sLQL")
_ZIP64_EOCD = struct.Struct("<4sQ2H2L4Q")
_ENTRY = struct.Struct("<4s6H3L5H2L")
_METHODS = frozenset({0, 8, 12, 14})
"""Compression methods zipfile reads: stored, deflate, bzip2, lzma."""


def scan_zip(path: Path, max_unpacked: int, name: str) -> int:
    """Checks an archive's central directory in bounded memory and returns the bytes it
    unpacks to. The end record is read first: an archive declaring more than
    ``MAX_MEMBERS`` entries or a directory over ``MAX_DIRECTORY_BYTES`` is refused before
    any entry is parsed (``zipfile`` would build an object per entry, millions of them for
    a crafted file). Then the directory is walked once, without building objects: an
    encrypted or unreadably compressed member, or more than ``max_unpacked`` bytes in all,
    is refused."""
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        tail_len = min(size, _EOCD.size + 65_535)
        fh.seek(size - tail_len)
        tail = fh.read(tail_len)
        at = tail.rfind(b"PK\x05\x06")
        if at < 0 or len(tail) - at < _EOCD.size:
            raise UploadRejected(f"{name} is not a .npz (zip) archive: no end of directory")
        _, _, _, _, entries, cd_size, cd_offset, _ = _EOCD.unpack_from(tail, at)
        end = size - tail_len + at  # where the end record starts
        if entries == 0xFFFF or cd_size == 0xFFFFFFFF or cd_offset == 0xFFFFFFFF:
            loc = at - _ZIP64_LOCATOR.size
            if loc < 0 or tail[loc : loc + 4] != b"PK\x06\x07":
                raise UploadRejected(f"{name}: a zip64 archive without its locator")
            fh.seek(end - _ZIP64_LOCATOR.size - _ZIP64_EOCD.size)
            record = fh.read(_ZIP64_EOCD.size)
            if len(record) != _ZIP64_EOCD.size or record[:4] != b"PK\x06\x06":
                raise UploadRejected(f"{name}: a zip64 archive without its end record")
            *_, entries, cd_size, cd_offset = _ZIP64_EOCD.unpack(record)
            end -= _ZIP64_LOCATOR.size + _ZIP64_EOCD.size
        if entries > MAX_MEMBERS:
            raise UploadRejected(
                f"{name} declares {entries} archive members, more than the {MAX_MEMBERS} "
                "a dataset may have"
            )
        if cd_size > MAX_DIRECTORY_BYTES or cd_size > end:
            raise UploadRejected(
                f"{name}: an archive directory of {cd_size} bytes (at most {MAX_DIRECTORY_BYTES})"
            )
        fh.seek(end - cd_size)  # like zipfile: the directory ends where the end record starts
        directory = fh.read(cd_size)
    unpacked, pos, count = 0, 0, 0
    while pos < len(directory):
        if len(directory) - pos < _ENTRY.size or directory[pos : pos + 4] != b"PK\x01\x02":
            raise UploadRejected(f"{name}: a damaged archive directory")
        fields = _ENTRY.unpack_from(directory, pos)
        flags, method, file_size = fields[3], fields[4], fields[9]
        name_len, extra_len, comment_len = fields[10], fields[11], fields[12]
        count += 1
        if count > MAX_MEMBERS:
            raise UploadRejected(f"{name} has more than {MAX_MEMBERS} archive members")
        if flags & 0x1:
            raise UploadRejected(f"{name}: an encrypted archive member (refused)")
        if method not in _METHODS:
            raise UploadRejected(f"{name}: an archive member compressed with method {method}")
        if file_size == 0xFFFFFFFF:  # the real size is in the zip64 extra field
            extra = directory[pos + _ENTRY.size + name_len :][:extra_len]
            file_size = _zip64_size(extra)
            if file_size is None:
                raise UploadRejected(f"{name}: a zip64 member without its size")
        unpacked += file_size
        if unpacked > max_unpacked:
            raise UploadRejected(
                f"the archive unpacks to more than the {max_unpacked} bytes allowed"
            )
        pos += _ENTRY.size + name_len + extra_len + comment_len
    return unpacked


def _zip64_size(extra: bytes) -> int | None:
    """The uncompressed size of a zip64 extra field (id 1: its first 8-byte value)."""
    pos = 0
    while pos + 4 <= len(extra):
        kind, length = struct.unpack_from("<2H", extra, pos)
        if kind == 1 and length >= 8:
            return int(struct.unpack_from("<Q", extra, pos + 4)[0])
        pos += 4 + length
    return None


def validate_dataset_file(
    path: Path, env_id: str | None, max_unpacked: int, name: str | None = None
) -> Any:
    """The ``DatasetMetadata`` of a dataset file, validated by the library's inspector: the
    .npy headers first (nothing is unpickled, a member that is not .npy or declares more than
    it holds is refused), then the values in chunks, so the server's memory does not grow with
    the dataset. The archive's directory is checked first in bounded memory (``scan_zip``):
    too many members, encrypted ones, or more than ``max_unpacked`` bytes unpacked are
    refused before ``zipfile`` reads it. ``name`` is what messages call the file (never a
    temporary name)."""
    from ilpo.data.datasets import DatasetError, inspect_dataset

    name = name or path.name
    try:
        scan_zip(path, max_unpacked, name)
    except (OSError, struct.error) as exc:
        raise UploadRejected(f"{name} is not a .npz (zip) archive: {exc}") from exc
    try:
        return inspect_dataset(path, env_id=env_id, name=name)
    except DatasetError as exc:
        raise UploadRejected(str(exc)) from exc
    except ValueError as exc:  # unknown env id from env_info
        raise UploadRejected(str(exc)) from exc
    except RecursionError:  # metadata JSON nested deeper than the parser can go
        raise UploadRejected(f"{name}: metadata nested too deep") from None
    except (RuntimeError, NotImplementedError, zipfile.BadZipFile) as exc:  # zipfile's own
        raise UploadRejected(f"{name}: an archive member cannot be read: {exc}") from exc


def cached_datasets(data_dir: Path) -> list[dict[str, Any]]:
    from ilpo.data.datasets import list_cached

    return list_cached(data_dir)


def dataset_cache_dir(data_dir: Path) -> Path:
    from ilpo.data.datasets import dataset_cache_dir as cache_dir

    return cache_dir(data_dir)


def config_model_of(fn: Any) -> Any:
    """The pydantic model annotated on a callable's ``config`` parameter (Optional unwrapped)."""
    import typing

    hint = typing.get_type_hints(fn).get("config")
    candidates = typing.get_args(hint) or (hint,)
    for candidate in candidates:
        if isinstance(candidate, type) and hasattr(candidate, "model_validate"):
            return candidate
    return None


def analysis_config_model(entry: str) -> Any:
    """The AnalysisConfig model of the analysis entry point, or None.

    The server imports the analysis module (``ilpo.diagnostics.selection``: numpy, scipy,
    no torch; a test keeps it that way) only when an analysis is submitted, to answer a bad
    option with 422 instead of a failed job.
    """
    import importlib

    module_name, _, attr = entry.partition(":")
    try:
        fn = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError):
        return None  # the worker will report it
    return config_model_of(fn)
