"""Cooperative cancellation of the engine's long loops.

A long computation takes an optional ``cancelled: Callable[[], bool]`` and calls it between units of
work a small fraction of a second each (a rotation of the alignment search, a filter step, a FootSLAM
run of a Turbo round); when it answers True the computation raises :class:`Cancelled` and returns
nothing. The callable must be cheap: it is called thousands of times a second in some loops.
"""

from __future__ import annotations

from collections.abc import Callable

#: ``cancelled()`` is True once the caller wants the computation stopped; None: never.
CancelCheck = Callable[[], bool] | None


class Cancelled(Exception):
    """The caller's ``cancelled()`` answered True: the computation stopped and gave no result."""


def check(cancelled: CancelCheck) -> None:
    """Raise :class:`Cancelled` if ``cancelled()`` is true (nothing when it is None)."""
    if cancelled is not None and cancelled():
        raise Cancelled()
