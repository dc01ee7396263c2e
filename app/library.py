"""The service's window on the ``ilpo`` library's catalog, without importing torch.

The server imports ``ilpo.config``, ``ilpo.environments.registry`` and ``ilpo.data.datasets``
(gymnasium and numpy,
never torch). Anything that needs torch runs in a worker.
"""

from __future__ import annotations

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


def validate_dataset_file(
    path: Path, env_id: str | None, max_unpacked: int, name: str | None = None
) -> Any:
    """The ``DatasetMetadata`` of a dataset file, validated by the library's inspector: the
    .npy headers first (nothing is unpickled, a member that is not .npy or declares more than
    it holds is refused), then the values in chunks, so the server's memory does not grow with
    the dataset. Archives that would inflate past ``max_unpacked`` bytes are refused first.
    ``name`` is what messages call the file (never a temporary name)."""
    from ilpo.data.datasets import DatasetError, inspect_dataset

    name = name or path.name
    try:
        with zipfile.ZipFile(path) as zf:
            unpacked = sum(info.file_size for info in zf.infolist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise UploadRejected(f"{name} is not a .npz (zip) archive: {exc}") from exc
    if unpacked > max_unpacked:
        raise UploadRejected(
            f"the archive unpacks to {unpacked} bytes, more than the {max_unpacked} allowed"
        )
    try:
        return inspect_dataset(path, env_id=env_id, name=name)
    except DatasetError as exc:
        raise UploadRejected(str(exc)) from exc
    except ValueError as exc:  # unknown env id from env_info
        raise UploadRejected(str(exc)) from exc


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
