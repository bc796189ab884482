"""Walks: the per-step odometry that users upload (what a ZUPT-aided foot-mounted INS outputs).

:mod:`~app.engine.walk.model` holds the :class:`Walk` value and its limits, :mod:`~app.engine.walk.files`
its CSV and JSON file forms.
"""

from app.engine.walk.files import (
    check_columns,
    load_walk,
    load_walk_columns,
    parse_walk,
    walk_to_csv,
    walk_to_json_dict,
    write_walk,
    write_walk_csv,
    write_walk_json,
)
from app.engine.walk.model import (
    COLUMNS,
    FORMAT_NAME,
    FORMAT_VERSION,
    MAX_STEP_M,
    MAX_STEPS,
    MissingHeaderError,
    Walk,
    WalkFormatError,
)

__all__ = [
    "COLUMNS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MAX_STEPS",
    "MAX_STEP_M",
    "MissingHeaderError",
    "Walk",
    "WalkFormatError",
    "check_columns",
    "load_walk",
    "load_walk_columns",
    "parse_walk",
    "walk_to_csv",
    "walk_to_json_dict",
    "write_walk",
    "write_walk_csv",
    "write_walk_json",
]
