"""The API's error answers: :class:`ApiError` and the exception handlers that turn every failure
into ``{"error": {"code", "message", "field"?}}`` (:func:`install_error_handlers`)."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from .store import StoreUnavailable
from .uploads import error_body

try:  # FastAPI keeps an included router as one entry of app.routes; this walks the routes inside
    from fastapi.routing import iter_route_contexts
except ImportError:  # older FastAPI copies an included router's routes into app.routes
    def iter_route_contexts(routes):
        return iter(routes)

log = logging.getLogger("vfriend.app")

#: The error code of each HTTP status Starlette raises by itself (others: ``http_error``).
HTTP_ERROR_CODES = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 413: "too_large"}


class ApiError(Exception):
    """An error answered as ``{"error": {"code", "message", "field"?}}`` with HTTP ``status``."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None):
        self.status, self.code, self.message, self.field = status, code, message, field


def first_validation_error(errors: list[dict], prefixes=("body", "query", "path", "form", "header")) -> tuple[str | None, str]:
    """The field (dotted, without its location) and a message for the first of pydantic's ``errors``."""
    first = errors[0] if errors else {}
    location = [str(p) for p in first.get("loc", ()) if p not in prefixes]
    field = ".".join(location) or None
    message = first.get("msg", "invalid request")
    return field, f"{field}: {message}" if field else message


def install_error_handlers(app: FastAPI) -> None:
    """Answer :class:`ApiError`, validation errors, Starlette's HTTP errors and anything unhandled
    (500) with the error body."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return JSONResponse(error_body(exc.code, exc.message, exc.field), status_code=exc.status)

    @app.exception_handler(StoreUnavailable)
    async def _store_unavailable(request: Request, exc: StoreUnavailable):
        return JSONResponse(error_body("unavailable", str(exc)), status_code=503, headers={"Retry-After": "1"})

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        field, message = first_validation_error(list(exc.errors()))
        return JSONResponse(error_body("invalid_request", message, field), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:  # every method of the path, not only those of the first route matched
            headers["Allow"] = ", ".join(_allowed_methods(request))
        return JSONResponse(error_body(HTTP_ERROR_CODES.get(exc.status_code, "http_error"), str(exc.detail)),
                            status_code=exc.status_code, headers=headers)

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse(error_body("internal_error", f"{type(exc).__name__}: {exc}"), status_code=500)


def _allowed_methods(request: Request) -> list[str]:
    """The methods the routes of the request's path answer (for a 405's ``Allow``)."""
    methods: set[str] = set()
    for route in iter_route_contexts(request.app.router.routes):
        match, _ = route.matches(request.scope)
        if match != Match.NONE and getattr(route, "methods", None):
            methods |= set(route.methods)
    return sorted(methods)
