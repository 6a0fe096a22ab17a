"""API-key auth: the ASGI middleware (:class:`ApiKeyAuth`) and the bearer scheme in the OpenAPI
document (:func:`document_security`)."""

from __future__ import annotations

import hmac
import json
from urllib.parse import parse_qs

from fastapi import FastAPI

from .settings import Settings
from .uploads import answer_early, error_body

#: Paths open without the API key: liveness, the viewer page and its files, the API docs.
OPEN_PATHS = ("/healthz", "/", "/docs", "/redoc", "/openapi.json")
OPEN_PREFIXES = ("/static/",)


def key_matches(settings: Settings, presented: str | None) -> bool:
    """True if auth is off, or ``presented`` equals the API key (compared in constant time)."""
    if settings.api_key is None:
        return True
    return presented is not None and hmac.compare_digest(presented.encode(), settings.api_key.encode())


def _bearer(headers) -> str | None:
    header = headers.get("authorization", "")
    return header[7:].strip() if header[:7].lower() == "bearer " else None


class ApiKeyAuth:
    """ASGI middleware: with an API key configured, 401 for requests and WebSockets without it.

    HTTP requests send ``Authorization: Bearer <key>``; WebSockets may send ``?token=<key>``.
    The check runs before the app reads a request body, so an unauthorised upload is never stored.
    """

    def __init__(self, app, settings: Settings):
        self.app, self.settings = app, settings

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket") or self.settings.api_key is None:
            return await self.app(scope, receive, send)
        path = scope.get("path", "")
        if path in OPEN_PATHS or path.startswith(OPEN_PREFIXES):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers") or []}
        presented = _bearer(headers)
        if presented is None and scope["type"] == "websocket":
            presented = (parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token") or [None])[0]
        if key_matches(self.settings, presented):
            return await self.app(scope, receive, send)
        body = error_body("unauthorized", "missing or wrong API key: send 'Authorization: Bearer <key>'"
                                          + (" or ?token=<key>" if scope["type"] == "websocket" else ""))
        if scope["type"] == "http":
            return await answer_early(scope, receive, send, 401, body)
        await receive()  # the websocket.connect message
        if "websocket.http.response" in scope.get("extensions", {}):
            data = json.dumps(body).encode()
            await send({"type": "websocket.http.response.start", "status": 401,
                        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode())]})
            await send({"type": "websocket.http.response.body", "body": data})
        else:
            await send({"type": "websocket.close", "code": 4401, "reason": "missing or wrong API key"})


def document_security(app: FastAPI) -> None:
    """Add the bearer scheme to the OpenAPI document: on every operation but the open ones."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            spec = generate()
            spec.setdefault("components", {})["securitySchemes"] = {"apiKey": {
                "type": "http", "scheme": "bearer",
                "description": "the server's VFRIEND_API_KEY (only when it is set; WebSockets may send ?token=<key>)"}}
            for path, operations in spec.get("paths", {}).items():
                for operation in operations.values():
                    operation["security"] = [] if path in OPEN_PATHS else [{"apiKey": []}]
        return app.openapi_schema

    app.openapi = openapi
