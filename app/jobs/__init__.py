"""The registry of job kinds: ``kind -> JobKind`` (request schema, prepare, handler).

A new kind is one module here defining ``KIND`` and one line in ``_MODULES``.
"""

from __future__ import annotations

import importlib

from app.jobs.base import JobKind

_MODULES = ["footslam", "transform_map"]


def _load() -> dict[str, JobKind]:
    kinds = {}
    for name in _MODULES:
        kind = importlib.import_module(f"app.jobs.{name}").KIND
        kinds[kind.name] = kind
    return kinds


REGISTRY: dict[str, JobKind] = _load()


def get_kind(name: str) -> JobKind | None:
    return REGISTRY.get(name)
