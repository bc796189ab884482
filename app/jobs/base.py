"""What a job kind is: its request schema, the check done when it is posted, and the worker's handler.

A handler ``handler(session_factory, job, report_progress, is_cancelled)`` reads its inputs with its own
short sessions, runs the engine (calling ``report_progress(fraction, message)`` as it goes and checking
``is_cancelled()`` between steps, raising :class:`JobInterrupted` when it is true) and returns a
*writer*: ``write(session) -> result dict`` that stages its outputs (maps, artifacts) in the session
the worker uses to mark the job succeeded, so results and status commit together.

A writer may instead stage child jobs and return :class:`Wait`: the job then waits, holding no worker,
until every child has finished, and is claimed again to run its next step (Turbo FeetSLAM rounds).
Kinds without a ``request_model`` are internal: workers run them, the API does not accept them.
:class:`Prepared` (what ``prepare`` returns) is the input of app.services.jobs.create_job.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, Field, ValidationError
from sqlalchemy.orm import Session, sessionmaker

from app.services.errors import InvalidInputError
from app.services.jobs import Prepared
from app.services.queue import Wait

ReportProgress = Callable[[float, str], None]
IsCancelled = Callable[[], bool]
Writer = Callable[[Session], "dict | Wait"]


class JobInterrupted(Exception):
    """Raised by a handler that saw ``is_cancelled()``: cancelled, lease lost or worker stopping."""


class JobFailed(Exception):
    """A failure that retrying cannot fix (bad input found by the engine): fails the job at once."""


@dataclass(frozen=True)
class JobSnapshot:
    """The claimed job as the handler sees it (a plain value, not bound to any session)."""

    id: int
    kind: str
    site_id: int | None
    inputs: dict[str, Any]
    params: dict[str, Any]
    attempts: int
    parent_id: int | None = None


@dataclass(frozen=True)
class JobKind:
    """One kind: ``request_model`` (pydantic, ``kind: Literal[name]``), ``prepare`` and ``handler``;
    an internal kind (child jobs) has neither a request model nor a prepare step."""

    name: str
    request_model: type[BaseModel] | None
    prepare: Callable[[Session, Any], Prepared] | None
    handler: Callable[[sessionmaker, JobSnapshot, ReportProgress, IsCancelled], Writer]


def validate_params(model: type[BaseModel], params: dict) -> BaseModel:
    """Validate a kind's ``params`` with its pydantic model; a problem becomes a 422 naming the field."""
    try:
        return model.model_validate(params)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in ("params", *err["loc"]))
        raise InvalidInputError(f"{loc}: {err['msg']}", field=loc) from None


#: A database id as accepted in request bodies (fits a 32-bit INTEGER on every dialect).
DbId = Annotated[int, Field(ge=1, le=2**31 - 1)]
#: A pivot point (x_m, y_m) of a rigid transform: two finite coordinates within 1e6 m.
PivotM = tuple[
    Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
    Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)],
]
