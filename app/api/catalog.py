"""/api/envs, /api/experts, /api/datasets, /api/schema: what can be trained and with what."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from app.deps import JobId, StudioDep
from app.errors import ERRORS
from app.library import UploadRejected, env_infos, shipped_experts, validate_dataset_file
from app.models import DatasetPublic, EnvPublic, row_id
from app.queries import datasets as dataset_queries

router = APIRouter(prefix="/api", tags=["catalog"])

_SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")


@router.get("/envs", response_model=list[EnvPublic], summary="Trainable environments")
def envs() -> list[EnvPublic]:
    return list(env_infos())


@router.get("/experts", summary="Shipped PPO experts (metadata)")
def experts() -> list[dict[str, Any]]:
    return shipped_experts()


@router.get("/schema/{model}", summary="JSON schema and defaults of a request body")
def schema(model: str, studio: StudioDep) -> dict[str, Any]:
    """``run``: RunConfig (for forms); ``analysis``: the analysis options."""
    if model == "run":
        from ilpo.config import RunConfig
        from ilpo.sweeps.runner import DEFAULT_LATENTS

        return {
            "schema": RunConfig.model_json_schema(),
            "defaults": RunConfig().model_dump(mode="json"),
            # the |Z| a method starts from, in the New-run form as in a sweep (issue 29.9)
            "latents_by_method": DEFAULT_LATENTS,
        }
    if model == "analysis":
        from app.library import analysis_config_model

        cls = analysis_config_model(studio.settings.analysis)
        if cls is None:
            raise HTTPException(404, "the analysis options model is not available")
        return {"schema": cls.model_json_schema(), "defaults": cls().model_dump(mode="json")}
    raise HTTPException(404, f"no schema {model!r}; try run or analysis")


@router.get("/datasets", response_model=list[DatasetPublic], summary="Uploaded and cached datasets")
def datasets(studio: StudioDep) -> list[DatasetPublic]:
    studio.sync_cached_datasets()
    return [DatasetPublic.model_validate(r) for r in dataset_queries.list_datasets(studio.db)]


@router.get("/datasets/{dataset_id}", response_model=DatasetPublic)
def dataset(dataset_id: JobId, studio: StudioDep) -> DatasetPublic:
    record = dataset_queries.get_dataset(studio.db, dataset_id)
    if record is None:
        raise HTTPException(404, f"dataset {dataset_id} not found")
    return DatasetPublic.model_validate(record)


UPLOAD_TYPES = ("application/octet-stream",)


def _refuse(status: int, msg: str, loc: tuple[str, ...] = ("body",)) -> HTTPException:
    """A 4xx in the documented form (422: FastAPI's array of errors)."""
    if status == 422:
        return HTTPException(422, [{"loc": list(loc), "msg": msg, "type": "value_error"}])
    return HTTPException(status, msg)


@router.post(
    "/datasets",
    status_code=201,
    response_model=DatasetPublic,
    summary="Upload a dataset file (raw .npz body)",
    responses={
        200: {"model": DatasetPublic, "description": "The same bytes were uploaded before"},
        **ERRORS(413, 415),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
        }
    },
)
async def upload_dataset(
    request: Request,
    response: Response,
    studio: StudioDep,
    name: Annotated[
        str, Query(min_length=1, max_length=200, description="File name")
    ] = "dataset.npz",
    env: Annotated[str | None, Query(max_length=100, description="Check it fits this env")] = None,
) -> DatasetPublic:
    """Send the file as the request body (``Content-Type: application/octet-stream``; any
    other type: 415). It is validated from its .npy headers, then in chunks (never unpickled,
    never loaded whole); over the size limit: 413."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype not in UPLOAD_TYPES:
        raise HTTPException(
            415, f"send the file as {UPLOAD_TYPES[0]}, not {ctype[:100] or 'no content type'}"
        )
    limit = studio.settings.upload_limit
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise HTTPException(413, f"upload over the {limit}-byte limit")
    uploads = studio.settings.data_dir / "uploads"
    uploads.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=uploads, prefix=".upload-", suffix=".npz")
    tmp = Path(tmp_name)
    digest = hashlib.sha256()
    size = 0
    try:
        with os.fdopen(fd, "wb") as fh:
            async for chunk in request.stream():
                size += len(chunk)
                if size > limit:
                    raise HTTPException(413, f"upload over the {limit}-byte limit")
                digest.update(chunk)
                fh.write(chunk)
        if size == 0:
            raise _refuse(422, "empty upload: send the .npz file as the request body")
        try:
            meta = await run_in_threadpool(validate_dataset_file, tmp, env, limit * 16, name)
        except UploadRejected as exc:
            raise _refuse(422, str(exc)) from None
        sha = digest.hexdigest()
        existing = dataset_queries.dataset_by_sha256(studio.db, sha)
        if existing is not None:  # the same bytes were uploaded before
            response.status_code = 200
            return DatasetPublic.model_validate(existing)
        stem = _SAFE_NAME.sub("_", Path(name).stem)[:80] or "dataset"
        final = uploads / f"{stem}-{sha[:12]}.npz"
        # The record first, the file after its commit: a refused record leaves no file.
        record, created = studio.register_upload(final, name, sha, size, meta)
        if not created:
            response.status_code = 200
        else:
            try:
                tmp.replace(final)
            except OSError:
                dataset_queries.delete_dataset(studio.db, row_id(record))
                raise
        return DatasetPublic.model_validate(record)
    finally:
        tmp.unlink(missing_ok=True)


@router.delete("/datasets/{dataset_id}", status_code=204, responses=ERRORS(409))
def delete_dataset(dataset_id: JobId, studio: StudioDep) -> Response:
    record = dataset_queries.get_dataset(studio.db, dataset_id)
    if record is None:
        raise HTTPException(404, f"dataset {dataset_id} not found")
    file = studio.settings.data_dir / record.path
    path = studio.resolve_dataset(record.path) if file.is_file() else None
    if path is not None and dataset_queries.active_jobs_using(studio.db, str(path)):
        raise HTTPException(409, "a queued or running job uses this dataset")
    dataset_queries.delete_dataset(studio.db, dataset_id)
    if path is not None:
        path.unlink(missing_ok=True)
    return Response(status_code=204)
