"""Walk files: reading and writing the CSV and JSON forms of a walk (:mod:`app.engine.walk`).

File forms
----------
CSV: a header row naming the columns (any order, case-insensitive, whitespace and a UTF-8 BOM
allowed), then one row per step; blank trailing lines are ignored. CSV carries steps only: a start
pose is passed as function arguments. Line numbers in errors count the header as line 1.

Headerless CSV: a file without a header row (one value per line, or several comma-separated) is read
when its columns are named by the caller (``columns=``, the CLI's ``--columns length_m,heading_rad``);
:func:`load_walk_columns` joins several such files side by side, e.g. step lengths in one file and
headings in another. A file whose first line holds numbers and no columns are named raises
:class:`MissingHeaderError`. Line numbers then count the first row as line 1.

JSON::

    {"format": "feetslam-walk", "version": 1,
     "start": {"x_m": 0, "y_m": 0, "heading_rad": 0},          # optional, each key optional
     "steps": [{"dx_m": 1.3, "dy_m": 0.1, "t_s": 1.0}, {"length_m": 1.3, "heading_rad": 0.2}, ...]}

or a bare list of step objects. Each step uses one of the two forms (they may be mixed between
steps); ``t_s`` / ``dz_m`` must be given for every step or for none. Errors name ``steps[i]``
(0-based index).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence

import numpy as np

from app.engine import jsondoc
from app.engine.walk import (
    CARTESIAN_COLUMNS,
    COLUMNS,
    FORM_HINT,
    FORMAT_NAME,
    FORMAT_VERSION,
    MAX_STEPS,
    OPTIONAL_COLUMNS,
    POLAR_COLUMNS,
    Locator,
    MissingHeaderError,
    Walk,
    WalkFormatError,
    check_steps,
    csv_locator,
    headerless_locator,
    json_locator,
    polar_to_cartesian,
    step_error,
)

_START_KEYS = ("x_m", "y_m", "heading_rad")


# -- parsing ------------------------------------------------------------------------------------------


def parse_walk(
    data: bytes | str,
    filename: str | None = None,
    fmt: str | None = None,
    *,
    start_x_m: float | None = None,
    start_y_m: float | None = None,
    start_heading_rad: float | None = None,
    columns: Sequence[str] | None = None,
) -> Walk:
    """Parse a walk file (CSV or JSON, see the module docstring) into a :class:`Walk`.

    ``fmt`` is ``"csv"``, ``"json"`` or None to detect JSON by its first character (``{`` or ``[``).
    ``columns`` names the columns of a CSV file without a header row (every line is then a step).
    ``filename`` only prefixes error messages. Start-pose arguments that are not None override the
    JSON ``start`` (CSV has none; its default is (0, 0, 0)). Raises :class:`WalkFormatError`.
    """
    prefix = f"{filename}: " if filename else ""
    if isinstance(data, bytes | bytearray | memoryview):
        try:
            text = bytes(data).decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise WalkFormatError(
                f"{prefix}not UTF-8 text (byte {exc.start}); save the walk as UTF-8 CSV or JSON"
            ) from None
    elif isinstance(data, str):
        text = data[1:] if data.startswith("\ufeff") else data
    else:
        raise TypeError(f"walk data must be bytes or str, not {type(data).__name__}")
    if columns is not None:
        if fmt not in (None, "csv"):
            raise ValueError("columns name the columns of a headerless CSV walk, not of a JSON one")
        fmt = "csv"
    if fmt is None:
        fmt = "json" if text.lstrip()[:1] in ("{", "[") else "csv"
    if fmt == "csv":
        dx, dy, optional, start = *_parse_csv(text, prefix, columns), {}
    elif fmt == "json":
        dx, dy, optional, start = _parse_json(text, prefix)
    else:
        raise ValueError(f"unknown walk format {fmt!r}; use 'csv' or 'json'")
    for key, value in (("x_m", start_x_m), ("y_m", start_y_m), ("heading_rad", start_heading_rad)):
        if value is not None:
            start[key] = float(value)
    try:
        return Walk(
            dx,
            dy,
            start_x_m=start.get("x_m", 0.0),
            start_y_m=start.get("y_m", 0.0),
            start_heading_rad=start.get("heading_rad", 0.0),
            **optional,
        )
    except WalkFormatError as exc:  # only the start pose can still fail here
        raise WalkFormatError(f"{prefix}{exc}") from None


def load_walk(
    path: str | os.PathLike, fmt: str | None = None, columns: Sequence[str] | None = None, **start
) -> Walk:
    """Read and parse a walk file; errors are prefixed with the file name. ``columns``: see
    :func:`parse_walk`."""
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_walk(data, filename=os.path.basename(os.fspath(path)), fmt=fmt, columns=columns, **start)


def load_walk_columns(paths: Sequence[str | os.PathLike], columns: Sequence[str]) -> Walk:
    """A walk from headerless CSV files side by side: ``columns`` names their columns in order, the
    first file's first, e.g. ``["length_m", "heading_rad"]`` for a file of step lengths and a file of
    headings, one value a line (a file may hold several columns). Every file needs the same number of
    rows. Errors name the file and line (OSError for a file that cannot be read)."""
    if len(paths) == 1:
        return load_walk(paths[0], columns=columns)
    names = _parse_header(",".join(columns), "", given=True)
    tables: dict[str, np.ndarray] = {}
    offset = 0
    lengths = []
    for path in paths:
        label = os.path.basename(os.fspath(path))
        with open(path, "rb") as fh:
            text = _decode(fh.read(), f"{label}: ")
        lines = _content_lines(text, f"{label}: ", headerless=True)
        width = len(lines[0].split(","))
        own = names[offset : offset + width]
        if len(own) < width:
            raise WalkFormatError(
                f"{label}: line 1 has {width} values, but only {len(own)} of the {len(names)} columns "
                f"({','.join(names)}) are left for it; name one column per value"
            )
        table = _read_table(lines, own, f"{label}: ", headerless_locator)
        tables.update({name: table[:, j] for j, name in enumerate(own)})
        lengths.append((label, len(lines)))
        offset += width
    if offset < len(names):
        raise WalkFormatError(
            f"{', '.join(label for label, _ in lengths)}: {offset} columns in the files but "
            f"{len(names)} named ({','.join(names)}); give one column name per value a line"
        )
    if len({n for _, n in lengths}) > 1:
        rows = ", ".join(f"{label} {n:,}" for label, n in lengths)
        raise WalkFormatError(f"the files have different numbers of rows ({rows}); one row per step in each")
    prefix = ", ".join(label for label, _ in lengths) + ": "
    dx, dy, optional = _walk_columns(tables, headerless_locator, prefix)
    return Walk(dx, dy, **optional)  # type: ignore[arg-type]  # only the optional columns' names


def check_columns(columns: Sequence[str]) -> list[str]:
    """The column names of a headerless walk, normalised (lower case, stripped); a WalkFormatError
    (``columns: ...``) if a name is unknown, repeated or the two step forms are mixed or incomplete."""
    return _parse_header(",".join(columns), "", given=True)


def _decode(data: bytes, prefix: str) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise WalkFormatError(
            f"{prefix}not UTF-8 text (byte {exc.start}); save the walk as UTF-8 CSV or JSON"
        ) from None


def _is_number(text: str) -> bool:
    try:
        float(text.strip().replace("_", "!"))
    except ValueError:
        return False
    return True


def _parse_header(line: str, prefix: str, given: bool = False) -> list[str]:
    """The column names of a header row, or (``given``) of the caller's ``columns`` of a headerless
    file; checked against :data:`COLUMNS` and the two step forms."""
    names = [c.strip().strip('"').strip().lower() for c in line.split(",")]
    where = "columns" if given else "line 1"
    if not line.strip():
        raise WalkFormatError(f"{prefix}{where}: expected a header row; {FORM_HINT}", line=1)
    if not given and all(_is_number(n) for n in line.split(",")):
        n = len(names)
        raise MissingHeaderError(
            f"{prefix}line 1: no header row: the first line holds {n} number{'s' if n > 1 else ''} "
            f"({line.strip()[:60]}), not column names; start the file with a header row such as "
            "length_m,heading_rad or dx_m,dy_m",
            n,
        )
    seen = set()
    for pos, name in enumerate(names, start=1):
        if not name:
            raise WalkFormatError(
                f"{prefix}{where}: column {pos} has no name; remove the extra comma", line=1
            )
        if name not in COLUMNS:
            raise WalkFormatError(
                f"{prefix}{where}: unknown column {name!r}; allowed columns are {', '.join(COLUMNS)}",
                line=1,
            )
        if name in seen:
            raise WalkFormatError(f"{prefix}{where}: column {name!r} appears twice", line=1)
        seen.add(name)
    has_cart = any(c in seen for c in CARTESIAN_COLUMNS)
    has_polar = any(c in seen for c in POLAR_COLUMNS)
    if has_cart and has_polar:
        raise WalkFormatError(
            f"{prefix}{where}: give either dx_m,dy_m or length_m,heading_rad, not columns of both", line=1
        )
    for group in (CARTESIAN_COLUMNS, POLAR_COLUMNS):
        if has_cart and group is CARTESIAN_COLUMNS or has_polar and group is POLAR_COLUMNS:
            missing = [c for c in group if c not in seen]
            if missing:
                raise WalkFormatError(f"{prefix}{where}: missing column {missing[0]}; {FORM_HINT}", line=1)
    if not (has_cart or has_polar):
        raise WalkFormatError(f"{prefix}{where}: no step columns; {FORM_HINT}", line=1)
    return names


def _content_lines(text: str, prefix: str, headerless: bool) -> list[str]:
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise WalkFormatError(f"{prefix}line 1: the file is empty; {FORM_HINT}, one row per step", line=1)
    if len(lines) - (0 if headerless else 1) > MAX_STEPS:
        locate = headerless_locator if headerless else csv_locator
        raise step_error(locate, MAX_STEPS, f"too many steps: at most {MAX_STEPS:,} are allowed", prefix)
    return lines


def _parse_csv(
    text: str, prefix: str, columns: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """dx_m, dy_m and the optional columns present (by name) of a CSV walk; ``columns`` names the
    columns of a file without a header row."""
    lines = _content_lines(text, prefix, headerless=columns is not None)
    if columns is not None:
        names = _parse_header(",".join(columns), prefix, given=True)
        body, locate = lines, headerless_locator
    else:
        names = _parse_header(lines[0], prefix)
        body, locate = lines[1:], csv_locator
    if not body:
        raise WalkFormatError(
            f"{prefix}line 1: no step rows after the header; a walk needs at least one step", line=1
        )
    table = _read_table(body, names, prefix, locate)
    return _walk_columns({name: table[:, j] for j, name in enumerate(names)}, locate, prefix)


def _read_table(body: list[str], names: list[str], prefix: str, locate: Locator) -> np.ndarray:
    """(len(body), len(names)) floats of the step rows; the first irregular row is reported."""
    ncol = len(names)
    try:  # fast C parser; any irregularity is located by the row-by-row pass below
        table = np.loadtxt(body, delimiter=",", ndmin=2, comments=None, dtype=np.float64)
        regular = table.shape == (len(body), ncol)
    except ValueError:
        regular = False
    if not regular:
        _raise_first_row_error(body, names, prefix, locate)
    return table


def _walk_columns(
    cols: dict[str, np.ndarray], locate: Locator, prefix: str
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    if "length_m" in cols:
        with np.errstate(invalid="ignore"):
            dx, dy = polar_to_cartesian(cols["length_m"], cols["heading_rad"])
    else:
        dx, dy = cols["dx_m"], cols["dy_m"]
    check_steps(cols, dx, dy, locate, prefix)
    return dx, dy, {k: cols[k] for k in OPTIONAL_COLUMNS if k in cols}


def _raise_first_row_error(
    body: list[str], names: list[str], prefix: str, locate: Locator = csv_locator
) -> None:
    """Find and report the first CSV row that is blank, has the wrong number of values or a non-number."""
    ncol = len(names)
    for i, line in enumerate(body):
        row = line.split(",")
        if not line.strip():
            raise step_error(locate, i, "blank line between steps; remove it", prefix)
        if len(row) != ncol:
            raise step_error(
                locate, i, f"expected {ncol} values ({','.join(names)}), found {len(row)}", prefix
            )
        for name, value in zip(names, row, strict=True):
            text = value.strip()
            if not text:
                raise step_error(locate, i, f"{name} is empty; every step needs a number", prefix)
            try:
                float(text.replace("_", "!"))  # like the C parser: no digit separators
            except ValueError:
                raise step_error(locate, i, f"{name} value {text!r} is not a number", prefix) from None
    raise WalkFormatError(f"{prefix}the step rows could not be read as numbers")


def _json_number(value, where: str, key: str, prefix: str, step_index: int | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WalkFormatError(
            f"{prefix}{where}: {key} must be a number, not {json.dumps(value)}", step_index=step_index
        )
    try:
        value = float(value)
    except OverflowError:  # an integer literal too large for a float
        value = math.inf
    if not math.isfinite(value):
        raise WalkFormatError(
            f"{prefix}{where}: {key} is {value!r}; every value must be a finite number", step_index=step_index
        )
    return value


def _parse_json(text: str, prefix: str):
    try:
        doc = jsondoc.loads(text)
    except jsondoc.JsonTooDeepError as exc:
        raise WalkFormatError(f"{prefix}{exc}") from None
    except json.JSONDecodeError as exc:
        raise WalkFormatError(
            f"{prefix}invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", line=exc.lineno
        ) from None
    start: dict[str, float] = {}
    if isinstance(doc, dict):
        unknown = sorted(set(doc) - {"format", "version", "start", "steps"})
        if unknown:
            raise WalkFormatError(
                f"{prefix}unknown key {unknown[0]!r}; a walk object has format, version, start and steps"
            )
        if doc.get("format", FORMAT_NAME) != FORMAT_NAME:
            raise WalkFormatError(f"{prefix}format is {doc['format']!r}; expected {FORMAT_NAME!r}")
        if doc.get("version", FORMAT_VERSION) != FORMAT_VERSION:
            raise WalkFormatError(
                f"{prefix}version {doc['version']!r} is not supported; expected {FORMAT_VERSION}"
            )
        if "start" in doc:
            s = doc["start"]
            if not isinstance(s, dict):
                raise WalkFormatError(f"{prefix}start must be an object with x_m, y_m, heading_rad")
            bad = sorted(set(s) - set(_START_KEYS))
            if bad:
                raise WalkFormatError(
                    f"{prefix}start: unknown key {bad[0]!r}; allowed are x_m, y_m, heading_rad"
                )
            start = {k: _json_number(v, "start", k, prefix) for k, v in s.items()}
        if "steps" not in doc:
            raise WalkFormatError(f"{prefix}missing key 'steps': a list with one object per step")
        steps = doc["steps"]
    elif isinstance(doc, list):
        steps = doc
    else:
        raise WalkFormatError(f"{prefix}a JSON walk must be an object with 'steps' or a list of steps")
    if not isinstance(steps, list):
        raise WalkFormatError(f"{prefix}steps must be a list with one object per step")
    if not steps:
        raise WalkFormatError(f"{prefix}steps is empty; a walk needs at least one step")
    if len(steps) > MAX_STEPS:
        raise step_error(
            json_locator, MAX_STEPS, f"too many steps: at most {MAX_STEPS:,} are allowed", prefix
        )
    n = len(steps)
    dx, dy = np.empty(n), np.empty(n)
    first = steps[0] if isinstance(steps[0], dict) else {}
    optional = {k: (np.empty(n) if k in first else None) for k in OPTIONAL_COLUMNS}
    for i, step in enumerate(steps):
        where = f"steps[{i}]"
        if not isinstance(step, dict):
            raise WalkFormatError(
                f'{prefix}{where}: each step must be an object such as {{"dx_m": 1.2, "dy_m": 0}}',
                step_index=i,
            )
        unknown = sorted(set(step) - set(COLUMNS))
        if unknown:
            raise WalkFormatError(
                f"{prefix}{where}: unknown key {unknown[0]!r}; allowed keys are {', '.join(COLUMNS)}",
                step_index=i,
            )
        cart = [k in step for k in CARTESIAN_COLUMNS]
        polar = [k in step for k in POLAR_COLUMNS]
        if any(cart) and any(polar):
            raise WalkFormatError(
                f"{prefix}{where}: give either dx_m,dy_m or length_m,heading_rad, not both", step_index=i
            )
        if all(cart):
            dx[i] = _json_number(step["dx_m"], where, "dx_m", prefix, i)
            dy[i] = _json_number(step["dy_m"], where, "dy_m", prefix, i)
        elif all(polar):
            length = _json_number(step["length_m"], where, "length_m", prefix, i)
            heading = _json_number(step["heading_rad"], where, "heading_rad", prefix, i)
            if length < 0:
                raise WalkFormatError(
                    f"{prefix}{where}: length_m is {length!r}; stride lengths must not be negative",
                    step_index=i,
                )
            dx[i], dy[i] = length * math.cos(heading), length * math.sin(heading)
        else:
            group = CARTESIAN_COLUMNS if any(cart) else POLAR_COLUMNS
            missing = next((k for k in group if k not in step), group[0])
            raise WalkFormatError(f"{prefix}{where}: missing {missing}; {FORM_HINT}", step_index=i)
        for key, arr in optional.items():
            if (key in step) != (arr is not None):
                said = "given in steps[0] but missing here" if arr is not None else "missing in steps[0]"
                raise WalkFormatError(
                    f"{prefix}{where}: {key} is {said}; give {key} for every step or for none",
                    step_index=i,
                )
            if arr is not None:
                arr[i] = _json_number(step[key], where, key, prefix, i)
    present = {k: v for k, v in optional.items() if v is not None}
    check_steps({"dx_m": dx, "dy_m": dy, **present}, dx, dy, json_locator, prefix)
    return dx, dy, present, start


# -- writing ------------------------------------------------------------------------------------------


def walk_to_csv(walk: Walk) -> str:
    """CSV text with columns ``t_s,dx_m,dy_m,dz_m,heading_sigma_rad,pos_sigma_m,flag`` (optional ones
    only when present); exact round trip. The start pose is not part of the CSV form (pass it to
    :func:`parse_walk` again).
    """
    given = [("t_s", walk.t_s), ("dx_m", walk.dx_m), ("dy_m", walk.dy_m)]
    given += [(k, c) for k, c in walk.optional_columns().items() if k != "t_s"]
    cols = [(name, c) for name, c in given if c is not None]
    header = ",".join(name for name, _ in cols)
    # repr of a Python float is the shortest text that parses back to the same float; flags as ints
    texts = [c.astype(np.int64).tolist() if name == "flag" else c.tolist() for name, c in cols]
    rows = zip(*texts, strict=True)
    return header + "\n" + "\n".join(",".join(map(repr, row)) for row in rows) + "\n"


def walk_to_json_dict(walk: Walk) -> dict:
    """The JSON form (format, version, start, steps with dx_m, dy_m and optional t_s, dz_m)."""
    cols = [(k, getattr(walk, k)) for k in ("dx_m", "dy_m", *OPTIONAL_COLUMNS)]
    cols = [(k, c.astype(np.int64).tolist() if k == "flag" else c.tolist()) for k, c in cols if c is not None]
    keys = [k for k, _ in cols]
    steps = [dict(zip(keys, values, strict=True)) for values in zip(*(c for _, c in cols), strict=True)]
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "start": {"x_m": walk.start_x_m, "y_m": walk.start_y_m, "heading_rad": walk.start_heading_rad},
        "steps": steps,
    }


def write_walk_csv(walk: Walk, path: str | os.PathLike) -> None:
    """Write :func:`walk_to_csv` to a file."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(walk_to_csv(walk))


def write_walk_json(walk: Walk, path: str | os.PathLike) -> None:
    """Write :func:`walk_to_json_dict` to a file."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(walk_to_json_dict(walk), fh)
        fh.write("\n")


def write_walk(walk: Walk, path: str | os.PathLike) -> None:
    """Write JSON if the path ends with ``.json``, CSV otherwise."""
    if os.fspath(path).lower().endswith(".json"):
        write_walk_json(walk, path)
    else:
        write_walk_csv(walk, path)
