"""RFC 9457 problem details for every 4xx/5xx, and the request-body size limit (413, nothing stored).

Bodies are ``application/problem+json`` with ``type``, ``title``, ``status``, ``detail`` (what to fix),
``instance`` (the request path) and, where known, ``errors`` (each with ``field``, ``message`` and the
``line`` of an uploaded file).
"""

from __future__ import annotations

import json
import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.engine import jsondoc
from app.services.errors import PayloadTooLargeError, ServiceError

log = logging.getLogger("feetslam.api")

PROBLEM_MEDIA_TYPE = "application/problem+json"
_TYPE_BASE = "urn:feetslam:problem:"
_TITLES = {
    400: "Bad request",
    401: "Unauthorized",
    403: "Forbidden",
    404: "Not found",
    405: "Method not allowed",
    408: "Request timeout",
    409: "Conflict",
    413: "Content too large",
    415: "Unsupported media type",
    422: "Unprocessable content",
    500: "Internal server error",
}


class ProblemError(BaseModel):
    """One problem with one input: the field (dotted path), the message, an uploaded file's line."""

    field: str | None = None
    message: str
    line: int | None = None


class Problem(BaseModel):
    """RFC 9457 problem details."""

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[ProblemError] | None = None


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_MEDIA_TYPE


def problem(
    status: int,
    detail: str,
    *,
    slug: str | None = None,
    instance: str | None = None,
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
) -> ProblemResponse:
    body: dict[str, Any] = {
        "type": _TYPE_BASE + (slug or _TITLES.get(status, "error").lower().replace(" ", "-")),
        "title": _TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
    }
    if instance:
        body["instance"] = instance
    if errors:
        body["errors"] = errors
    return ProblemResponse(body, status_code=status, headers=headers)


class RequestTooLarge(StarletteHTTPException):
    """Raised while reading a body past the limit (an HTTPException, so FastAPI lets it through)."""

    def __init__(self, limit: int):
        super().__init__(
            413, f"the request body is larger than the limit of {limit} bytes; send a smaller file"
        )


def _field_of(loc) -> str:
    parts = [str(p) for p in loc]
    return ".".join(parts)


def install(app: FastAPI) -> None:
    """Register the problem+json exception handlers on ``app``."""

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError):
        errors = None
        if exc.field or exc.line:
            errors = [{"field": exc.field, "message": exc.detail, "line": exc.line}]
            errors = [{k: v for k, v in e.items() if v is not None} for e in errors]
        return problem(exc.status, exc.detail, slug=exc.slug, instance=request.url.path, errors=errors)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        errors = []
        for err in exc.errors():
            loc = tuple(err.get("loc", ()))
            if err.get("type") in ("union_tag_invalid", "union_tag_not_found"):  # name the discriminator
                loc += (str((err.get("ctx") or {}).get("discriminator", "kind")).strip("'"),)
            errors.append({"field": _field_of(loc), "message": err.get("msg", "invalid")})
        first = errors[0] if errors else {"field": "", "message": "invalid request"}
        detail = f"{first['field']}: {first['message']}" if first["field"] else first["message"]
        if len(errors) > 1:
            detail += f" (and {len(errors) - 1} more problem(s), see errors)"
        return problem(422, detail, slug="validation", instance=request.url.path, errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no resource at {request.url.path}; see /docs for the API"
        if exc.status_code == 405:
            detail = f"{request.method} is not allowed on {request.url.path}"
        slug = PayloadTooLargeError.slug if exc.status_code == 413 else None  # one type for every 413
        return problem(
            exc.status_code,
            detail,
            slug=slug,
            instance=request.url.path,
            headers=getattr(exc, "headers", None),
        )

    @app.exception_handler(Exception)
    async def _server_error(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem(500, "internal error; the request was not applied", instance=request.url.path)


class BodySizeLimit:
    """ASGI middleware: 413 for a declared Content-Length over the limit before reading anything, and
    an error as soon as a streamed body passes it, so an oversized upload is never stored."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    await self._reject(scope, receive, send)
                    return
        seen = 0
        started = False

        async def limited_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise RequestTooLarge(self.max_bytes)
            return message

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except RequestTooLarge:
            if not started:
                await self._reject(scope, receive, send)

    async def _reject(self, scope, receive, send):
        response = problem(
            413,
            f"the request body is larger than the limit of {self.max_bytes} bytes; send a smaller file",
            slug=PayloadTooLargeError.slug,
            instance=scope.get("path"),
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)


class JsonDepthLimit:
    """ASGI middleware: a JSON request body nested deeper than :data:`jsondoc.MAX_JSON_DEPTH` gets a 422
    before any handler parses it (``json.loads`` would hit Python's recursion limit: a 500). The depth
    is measured chunk by chunk as the body arrives (microseconds per chunk, on the event loop); the
    chunks are kept (the size limit, outside this middleware, bounds them) and replayed to the app."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or not _is_json(scope):
            await self.app(scope, receive, send)
            return
        messages, meter, more = [], jsondoc.DepthMeter(), True
        while more:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            depth = meter.feed(message.get("body", b""))
            more = message.get("more_body", False)
            if depth > jsondoc.MAX_JSON_DEPTH:
                detail = (
                    f"the JSON body is nested more than {jsondoc.MAX_JSON_DEPTH} levels deep; "
                    f"at most {jsondoc.MAX_JSON_DEPTH} levels are accepted"
                )
                response = problem(422, detail, slug="validation", instance=scope.get("path"))
                await response(scope, receive, send)
                return
        await self.app(scope, _replay(messages, receive), send)


def _is_json(scope) -> bool:
    for name, value in scope.get("headers", ()):
        if name == b"content-type":
            ctype = value.split(b";", 1)[0].strip().lower()
            return ctype == b"application/json" or ctype.endswith(b"+json")
    return False


def _replay(messages, receive):
    async def replayed():
        return messages.pop(0) if messages else await receive()

    return replayed
