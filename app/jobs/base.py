"""What a job kind is: its request schema, the check done when it is posted, and the worker's handler.

A handler ``handler(session_factory, job, report_progress, is_cancelled)`` reads its inputs with its own
short sessions, runs the engine (calling ``report_progress(fraction, message)`` as it goes and checking
``is_cancelled()`` between steps, raising :class:`JobInterrupted` when it is true; an engine call given
``cancelled=is_cancelled`` raises :class:`app.engine.cancel.Cancelled`, which the worker treats the
same) and returns a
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
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, Field, PlainValidator
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.engine import params as engine_params
from app.engine.params import JobEstimate, ParamsError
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
    """One kind: ``request_model`` (pydantic, ``kind: Literal[name]``), ``prepare`` (checks the request,
    its parameters and its estimated cost against the limits) and ``handler``; an internal kind (child
    jobs) has neither a request model nor a prepare step."""

    name: str
    request_model: type[BaseModel] | None
    prepare: Callable[[Session, Any, JobLimits], Prepared] | None
    handler: Callable[[sessionmaker, JobSnapshot, ReportProgress, IsCancelled], Writer]


P = TypeVar("P")


def _json_object(value: Any) -> dict:
    if not isinstance(value, dict):
        raise ValueError("params must be a JSON object")
    return value


def params_field(cls: type) -> Any:
    """The type of a request's ``params``: a JSON object documented (in the OpenAPI document) as the
    engine's parameter class ``cls``, with its defaults, bounds and units. It is checked against the
    class by :func:`parse_params` in the kind's ``prepare``, so that a problem names ``params.<field>``."""
    return Annotated[dict[str, Any], PlainValidator(_json_object, json_schema_input_type=cls)]


def parse_params(cls: type[P], params: dict | None) -> P:
    """The engine's parameter class from a request's ``params``; a bad or unknown field is a 422 whose
    field is ``params.<field>`` (``params.footslam.<field>`` inside Turbo's)."""
    try:
        return engine_params.from_dict(cls, params)
    except ParamsError as exc:
        field = f"params.{exc.field}" if exc.field else "params"
        raise InvalidInputError(f"{field}: {exc.message}", field=field) from None


@dataclass(frozen=True)
class JobLimits:
    """The most memory and time a job may be estimated to need (app/config.py settings)."""

    max_memory_bytes: int
    max_seconds: float

    @classmethod
    def of(cls, settings: Settings) -> JobLimits:
        return cls(settings.max_job_memory_bytes, settings.max_job_seconds)


def check_estimate(estimate: JobEstimate, limits: JobLimits, what: str) -> None:
    """Refuse (422) a job whose estimate is over a limit, saying the estimate, the limit and what to
    change; ``what`` names the job ("FootSLAM on walk 3 (1 400 steps)")."""
    if estimate.memory_bytes > limits.max_memory_bytes:
        raise InvalidInputError(
            f"{what} would need about {_mib(estimate.memory_bytes)} of memory, over the limit of "
            f"{_mib(limits.max_memory_bytes)} (FEETSLAM_MAX_JOB_MEMORY_BYTES); use "
            f"{estimate.memory_advice}",
            field="params",
        )
    if estimate.seconds > limits.max_seconds:
        raise InvalidInputError(
            f"{what} would take about {estimate.seconds:,.0f} s, over the limit of "
            f"{limits.max_seconds:,.0f} s (FEETSLAM_MAX_JOB_SECONDS); use {estimate.time_advice}",
            field="params",
        )


def _mib(n: int) -> str:
    return f"{n / 2**20:,.0f} MiB" if n < 2**30 else f"{n / 2**30:,.1f} GiB"


#: A database id as accepted in request bodies (fits a 32-bit INTEGER on every dialect).
DbId = Annotated[int, Field(ge=1, le=2**31 - 1)]
