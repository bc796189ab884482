"""The registry of job kinds: ``kind -> JobKind`` (request schema, prepare, handler).

A new kind is one module here defining ``KIND`` and one line in ``_MODULES``. Like the CLI's command
list, a kind whose engine module is not in the tree yet is left out (and so absent from the API schema).
"""

from __future__ import annotations

import importlib
import logging

from sqlalchemy.orm import Session

from app.jobs.base import JobKind, Prepared
from app.services.errors import InvalidInputError

_MODULES = ["footslam", "align", "turbo_feetslam", "turbo_footslam_run", "transform_map", "imu_to_walk"]


def _load() -> dict[str, JobKind]:
    kinds = {}
    for name in _MODULES:
        try:
            kind = importlib.import_module(f"app.jobs.{name}").KIND
        except ModuleNotFoundError as exc:
            if not (exc.name or "").startswith("app.engine."):
                raise
            logging.getLogger("feetslam.jobs").warning("job kind %s left out: %s is missing", name, exc.name)
            continue
        kinds[kind.name] = kind
    return kinds


REGISTRY: dict[str, JobKind] = _load()


def prepare(session: Session, request) -> Prepared:
    """Check a posted job request (a kind's ``request_model``) with its kind's ``prepare``."""
    kind = REGISTRY.get(request.kind)
    if kind is None or kind.prepare is None:  # the API's schema restricts kinds; this guards direct callers
        raise InvalidInputError(f"unknown job kind {request.kind!r}", field="kind")
    return kind.prepare(session, request)
