"""Command-line options made from an engine parameter class: one ``--field-name`` per field (its
type, choices, default, bounds and unit from the class), so the CLI, the API and the forms share one
name and one default per parameter. Nested parameter classes (Turbo's ``footslam``) are flattened:
their fields get options of their own names."""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from dataclasses import dataclass

from annotated_types import Ge, Gt, Le, Lt, MaxLen

from app.cli import UsageError
from app.engine import params as pt


@dataclass(frozen=True)
class Option:
    """One generated option: its flag, the argparse ``dest`` and the field's path in the parameters."""

    flag: str
    dest: str
    path: tuple[str, ...]


def flag_of(name: str) -> str:
    return "--" + name.replace("_", "-")


def options_of(
    cls: type, exclude: frozenset[str] = frozenset(), prefix: tuple[str, ...] = ()
) -> list[Option]:
    """The options of ``cls``'s fields (nested classes flattened), leaving out ``exclude`` (names)."""
    out: list[Option] = []
    for name, info in pt.field_infos(cls).items():
        if name in exclude:
            continue
        if dataclasses.is_dataclass(info.annotation):
            out += options_of(info.annotation, exclude, (*prefix, name))
            continue
        out.append(Option(flag_of(name), "param__" + "__".join((*prefix, name)), (*prefix, name)))
    flags = [o.flag for o in out]
    assert len(flags) == len(set(flags)), f"two fields of {cls.__name__} give one option"
    return out


def _bounds(metadata) -> str:
    parts = []
    for m in metadata:
        if isinstance(m, Ge):
            parts.append(f">= {m.ge:g}")
        elif isinstance(m, Gt):
            parts.append(f"> {m.gt:g}")
        elif isinstance(m, Le):
            parts.append(f"<= {m.le:g}")
        elif isinstance(m, Lt):
            parts.append(f"< {m.lt:g}")
        elif isinstance(m, MaxLen):
            parts.append(f"at most {m.max_length} values")
    return ", ".join(parts)


def _show(value) -> str:
    if isinstance(value, tuple):
        return " ".join(_show(v) for v in value) or "none"
    if isinstance(value, float):
        return f"{value:.6g}"
    return "none" if value is None else str(value)


def add_options(
    parser, cls: type, exclude=frozenset(), aliases: dict[str, str] | None = None
) -> list[Option]:
    """Add an option for every field of ``cls`` to ``parser`` (the value is left out of the namespace
    when not given, so the class's default applies). ``aliases`` maps a field name to an old flag kept
    working, hidden from the help."""
    options = options_of(cls, frozenset(exclude))
    aliases = aliases or {}
    infos = {o.path: _info(cls, o.path) for o in options}
    for opt in options:
        info = infos[opt.path]
        kwargs = _argparse_kwargs(info.annotation)
        bounds = _bounds(info.metadata)
        desc = (info.description or "").replace("%", "%%")
        help_ = f"{desc} (default {_show(info.default)}" + (f"; {bounds})" if bounds else ")")
        parser.add_argument(opt.flag, dest=opt.dest, default=argparse.SUPPRESS, help=help_, **kwargs)
        old = aliases.get(opt.path[-1])
        if old:
            parser.add_argument(
                old, dest=opt.dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kwargs
            )
    return options


def _info(cls: type, path: tuple[str, ...]):
    owner = cls
    for part in path[:-1]:
        owner = pt.field_infos(owner)[part].annotation
    return pt.field_infos(owner)[path[-1]]


def _argparse_kwargs(annotation) -> dict:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):  # X | None: the option gives X
        annotation = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        annotation = args[0]
        origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is typing.Literal:
        return {"choices": list(args), "type": type(args[0])}
    if origin is tuple:
        item = _scalar(args[0])
        if len(args) == 2 and args[1] is Ellipsis:
            return {"nargs": "*", "type": item, "metavar": "N"}
        return {"nargs": len(args), "type": item, "metavar": tuple("XYZ"[: len(args)])}  # coordinates
    scalar = _scalar(annotation)
    return {"type": scalar, "metavar": {int: "N", float: "X"}.get(scalar, "TEXT")}


def _scalar(annotation):
    if typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    if annotation not in (int, float, str):
        raise TypeError(f"no command-line form for {annotation!r}")
    return annotation


def given(args: argparse.Namespace, options: list[Option]) -> dict:
    """The parameters given on the command line, nested as the class nests them."""
    out: dict = {}
    for opt in options:
        if hasattr(args, opt.dest):
            value = getattr(args, opt.dest)
            node = out
            for part in opt.path[:-1]:
                node = node.setdefault(part, {})
            node[opt.path[-1]] = tuple(value) if isinstance(value, list) else value
    return out


def build(cls: type, args: argparse.Namespace, options: list[Option], base: dict | None = None):
    """``cls`` from ``base`` (e.g. a parameter file) updated by the options given; a bad value is a
    UsageError naming the option (or the file's key)."""
    data = _merge(base or {}, given(args, options))
    try:
        return pt.from_dict(cls, data)
    except pt.ParamsError as exc:
        path = tuple(exc.field.split(".")) if exc.field else ()
        flag = next((o.flag for o in options if path[: len(o.path)] == o.path), None)
        raise UsageError(f"{flag or exc.field or 'parameters'}: {exc.message}") from None


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
