"""The live-mode WebSocket (``WS /v1/live?model=ID[&lag=&layers=&particles=&warmup=]``): webcam
frames in, tracked and friend poses out (the protocol: :mod:`service.live`). Refused with an HTTP
error before the upgrade for bad parameters (422), too many sessions (503), an unknown (404),
unready (409) or unsuitable (422) model."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, WebSocket

from pipeline.errors import InputError
from pipeline.stream.stages import check_bundle

from ..errors import ApiError
from ..live import LiveOptions, serve_live
from ..registry import ModelNotReady, UnknownModel
from .common import form_int, refuse
from .deps import LiveStatsDep, RegistryDep, SettingsDep

router = APIRouter()

#: The integer query parameters of a live session and their ranges.
#: ``warmup`` from 2: the background model (Horprasert) is learnt from at least two frames.
LIVE_LIMITS = {"lag": (0, 120), "layers": (1, 30), "particles": (16, 4096), "warmup": (2, 300)}


@router.websocket("/v1/live")
async def live(websocket: WebSocket, settings: SettingsDep, registry: RegistryDep, stats: LiveStatsDep):
    """Live mode: send msgpack ``{"jpeg": bytes}`` frames; each processed one is answered with the tracked and the friend's pose."""
    params = websocket.query_params
    try:
        options = _live_options(params)
    except ApiError as exc:
        return await refuse(websocket, exc.status, exc.code, exc.message, exc.field)
    # The slot is taken before anything is awaited, so connections arriving together cannot all pass the check.
    if not stats.open_session(settings.max_live_sessions):
        return await refuse(websocket, 503, "busy", f"{settings.max_live_sessions} live sessions are already open")
    try:
        model_id = params.get("model", "synth-handshake")
        try:
            bundle = await asyncio.to_thread(registry.load, model_id)
            check_bundle(bundle)
        except UnknownModel as exc:
            return await refuse(websocket, 404, "not_found", str(exc), "model")
        except ModelNotReady as exc:
            return await refuse(websocket, 409, "model_not_ready", str(exc), "model")
        except InputError as exc:
            return await refuse(websocket, 422, "unsuitable_model", f"model: {exc.problem}", "model")
        await websocket.accept()
        await serve_live(websocket, bundle, settings, options, stats)
    finally:
        stats.add(sessions=-1)


def _live_options(params) -> LiveOptions:
    values = {name: form_int(params[name], name, 0, low, high) for name, (low, high) in LIVE_LIMITS.items() if name in params}
    return LiveOptions(**values)
