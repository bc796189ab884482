"""Reading walk files on the command line (`run`, `turbo`): CSV with a header row or JSON, or
headerless CSV whose columns ``--columns`` names (one value a line, or several a line)."""

from __future__ import annotations

from app.cli import UsageError

COLUMNS_HELP = (
    "the columns of headerless walk files, in order, e.g. length_m,heading_rad (a file may hold one "
    "value a line: give one file per column) or t_s,dx_m,dy_m; allowed: t_s, dx_m, dy_m, dz_m, "
    "length_m, heading_rad"
)


def add_columns_option(p) -> None:
    p.add_argument("--columns", metavar="NAME,NAME", type=_names, default=None, help=COLUMNS_HELP)


def _names(text: str) -> list[str]:
    return [c.strip() for c in text.split(",")]


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def _hint(n_columns: int) -> str:
    if n_columns == 1:
        return (
            "; for one value a line give one file per column and name them, e.g. "
            "LENGTHS.txt HEADINGS.txt --columns length_m,heading_rad"
        )
    example = {2: "length_m,heading_rad (or dx_m,dy_m)", 3: "t_s,dx_m,dy_m (or t_s,length_m,heading_rad)"}
    return f"; or name its {n_columns} columns with --columns {example.get(n_columns, 'NAME,NAME,...')}"


def load(paths: list[str], columns: list[str] | None):
    """One walk from ``paths`` (one file, or with ``columns`` several headerless files side by side);
    a bad file is a UsageError naming it (and, for a file without a header row, saying to use --columns)."""
    from app.engine.walk import MissingHeaderError, WalkFormatError
    from app.engine.walk_files import load_walk, load_walk_columns

    try:
        if columns is None:
            if len(paths) > 1:
                raise UsageError(
                    f"{len(paths)} files for one walk: only headerless files side by side make one walk; "
                    "name their columns with --columns (e.g. --columns length_m,heading_rad)"
                )
            return load_walk(paths[0])
        return load_walk_columns(paths, columns)
    except MissingHeaderError as exc:
        raise UsageError(_one_line(exc) + _hint(exc.n_columns)) from None
    except WalkFormatError as exc:
        raise UsageError(_one_line(exc)) from None
    except OSError as exc:
        name = exc.filename or paths[0]
        raise UsageError(f"{name}: cannot read the walk: {_one_line(exc.strerror or exc)}") from None
