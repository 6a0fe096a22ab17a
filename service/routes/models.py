"""Model routes (``/v1/models…``): list, train (from the synthesiser or uploaded motion files), state, delete."""

from __future__ import annotations

import asyncio
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import ValidationError

from ..errors import ApiError, first_validation_error
from ..registry import ModelRegistry
from ..schemas import ErrorResponse, ModelInfo, ModelList, SynthModelRequest
from ..settings import Settings
from ..store import ModelRow, new_id
from ..uploads import save_upload
from .common import AUTH_ERRORS, ERRORS, NOT_FOUND, form_int, model_info, row_or_404
from .deps import RegistryDep, SettingsDep, StoreDep

router = APIRouter(tags=["models"])


@router.get("/v1/models", response_model=ModelList, responses=AUTH_ERRORS)
async def list_models(store: StoreDep) -> ModelList:
    """Every model: the built-in ones first, then by creation time."""
    return ModelList(models=[model_info(r) for r in await asyncio.to_thread(store.models)])


@router.post(
    "/v1/models", response_model=ModelInfo, status_code=202,
    responses={**ERRORS, 413: {"model": ErrorResponse, "description": "upload over the size limit"},
               415: {"model": ErrorResponse, "description": "neither JSON nor a multipart upload of .npz / .bvh files"}},
    openapi_extra={"requestBody": {"required": True, "content": {
        "application/json": {"schema": SynthModelRequest.model_json_schema()},
        "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
            "file": {"type": "array", "items": {"type": "string", "format": "binary"}, "minItems": 1, "maxItems": 2,
                     "description": "one native .npz interaction file (vfriend data synth), or a BVH pair (A's then B's)"},
            "action": {"type": "string", "description": "the action to train, where the data holds several"},
            "name": {"type": "string", "maxLength": 200},
            "seed": {"type": "integer", "minimum": 0},
            "n_states": {"type": "integer", "minimum": 2, "maximum": 60,
                         "description": "HMM states (default: chosen by BIC among 20, 25, ..., 40)"}}}},
    }}},
)
async def create_model(request: Request, registry: RegistryDep, settings: SettingsDep) -> ModelInfo:
    """Train a model in the background — from the synthesiser (JSON body) or from uploaded motion
    files (multipart) — answered 202 at once; poll ``status_url`` until ``ready`` or ``failed``."""
    content_type = request.headers.get("content-type", "").lower()
    if content_type.startswith("application/json"):
        try:
            body = SynthModelRequest.model_validate_json(await request.body())
        except ValidationError as exc:
            field, message = first_validation_error(exc.errors())
            raise ApiError(422, "invalid_request", message, field) from None
        return model_info(registry.create_from_synth(body.synth, body.takes, body.seed, body.n_states))
    if content_type.startswith("multipart/form-data"):
        return model_info(await _model_from_upload(request, registry, settings))
    raise ApiError(415, "unsupported_media_type",
                   "send JSON {\"synth\": ACTION, ...} or a multipart upload with 'file'", "content-type")


async def _model_from_upload(request: Request, registry: ModelRegistry, settings: Settings) -> ModelRow:
    try:
        form = await request.form(max_files=2, max_fields=10)
    except Exception as exc:  # noqa: BLE001 - a malformed multipart body is the client's error
        raise ApiError(422, "invalid_request", f"the multipart body cannot be parsed: {exc}", "file") from None
    uploads = [f for f in form.getlist("file") if hasattr(f, "read")]
    if not uploads:
        raise ApiError(422, "invalid_request", "file: upload one .npz file or two .bvh files", "file")
    suffixes = [Path(f.filename or "").suffix.lower() for f in uploads]
    if not (suffixes == [".npz"] or suffixes == [".bvh", ".bvh"]):
        raise ApiError(415, "unsupported_media_type", f"file: expected one .npz or two .bvh files, got {suffixes}", "file")
    seed = form_int(form.get("seed"), "seed", 0, 0, 2**31 - 1)
    n_states = form_int(form.get("n_states"), "n_states", None, 2, 60)
    action = str(form.get("action") or "").strip() or None
    client_names = [Path(f.filename or "upload").name[:200] for f in uploads]
    saved = []
    for upload, suffix in zip(uploads, suffixes):
        target = settings.uploads_dir / f"{new_id()}{suffix}"  # never the client's file name
        await save_upload(upload, target)
        saved.append(target)
    name = str(form.get("name") or ", ".join(client_names))[:200]
    return registry.create_from_files(saved, client_names, name=name, action=action, seed=seed, n_states=n_states)


@router.get("/v1/models/{model_id}", response_model=ModelInfo, responses={**ERRORS, **NOT_FOUND})
async def get_model(model_id: str, store: StoreDep) -> ModelInfo:
    return model_info(await row_or_404(store.model, model_id, "model", "model_id"))


@router.delete("/v1/models/{model_id}", status_code=204,
               responses={**ERRORS, **NOT_FOUND, 409: {"model": ErrorResponse, "description": "a built-in model"}})
async def delete_model(model_id: str, store: StoreDep, registry: RegistryDep) -> Response:
    """Remove a model and its file (built-in models cannot be removed)."""
    row = await row_or_404(store.model, model_id, "model", "model_id")
    if row.builtin:
        raise ApiError(409, "builtin_model", f"'{model_id}' is a built-in model and cannot be deleted", "model_id")
    await registry.delete(model_id)
    return Response(status_code=204)
