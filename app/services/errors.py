"""Errors of the use cases, each carrying what the client must fix; the API maps them to HTTP codes."""

from __future__ import annotations


class ServiceError(Exception):
    """Base: ``detail`` tells what to fix; ``field`` names the offending input, ``line`` a file line."""

    status = 400
    title = "Bad request"
    slug = "bad-request"

    def __init__(self, detail: str, *, field: str | None = None, line: int | None = None):
        super().__init__(detail)
        self.detail = detail
        self.field = field
        self.line = line


class NotFoundError(ServiceError):
    status = 404
    title = "Not found"
    slug = "not-found"

    def __init__(self, resource: str, ident, *, field: str | None = None):
        super().__init__(f"{resource} {ident} does not exist", field=field)
        self.resource = resource
        self.ident = ident


class ConflictError(ServiceError):
    """The resource is in a state that does not allow the operation (409)."""

    status = 409
    title = "Conflict"
    slug = "conflict"


class InvalidInputError(ServiceError):
    """Well-formed request whose content is wrong (bad file row, bad params): 422."""

    status = 422
    title = "Unprocessable content"
    slug = "invalid-input"


class PayloadTooLargeError(ServiceError):
    status = 413
    title = "Content too large"
    slug = "too-large"


class ForbiddenError(ServiceError):
    """The caller's key may not do this (its role is too low, or it is a site key): 403."""

    status = 403
    title = "Forbidden"
    slug = "forbidden"
