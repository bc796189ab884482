"""What every engine parameter class is made of: strict number types, validation of JSON-given values
into the class (pydantic over a frozen dataclass, unknown keys forbidden), the error that names the
field, and the memory and time estimate of a run.

One definition per parameter (name, default, bounds as ``annotated_types`` metadata, unit in its
description) serves the engine, the API's request schemas, the command line and the site's forms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

from pydantic import AllowInfNan, ConfigDict, Strict, TypeAdapter, ValidationError

#: An integer parameter: bools, floats and strings are refused, not converted.
Int = Annotated[int, Strict()]
#: A real parameter: finite; an int becomes a float (numba compiles one specialisation per type).
Real = Annotated[float, Strict(), AllowInfNan(False)]
#: A true/false parameter (no 0/1 or "yes").
Bool = Annotated[bool, Strict()]
#: The pydantic configuration of every parameter class.
CONFIG = ConfigDict(extra="forbid")

T = TypeVar("T")


class ParamsError(ValueError):
    """A bad parameter: ``field`` is its dotted path inside the parameters (``footslam.n_particles``),
    ``message`` says what is wrong and what is allowed."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.message = message


_ADAPTERS: dict[type, TypeAdapter] = {}


def adapter(cls: type[T]) -> TypeAdapter[T]:
    """The pydantic validator (and JSON schema) of a parameter class."""
    found = _ADAPTERS.get(cls)
    if found is None:
        found = _ADAPTERS[cls] = TypeAdapter(cls)
    return found


def from_dict(cls: type[T], data: Mapping | None) -> T:
    """``cls`` from a JSON-like dict (missing keys take their defaults); a bad or unknown key raises
    :class:`ParamsError` naming it."""
    if data is not None and not isinstance(data, Mapping):
        raise ParamsError("", f"the {label(cls)} parameters must be an object, got {type(data).__name__}")
    try:
        return adapter(cls).validate_python(dict(data or {}))
    except ValidationError as exc:
        raise first_error(exc, cls) from None


def label(cls: type) -> str:
    """What a parameter class's parameters are called in messages (its ``LABEL``, "FootSLAM")."""
    return str(getattr(cls, "LABEL", cls.__name__))


def to_dict(obj: Any) -> dict:
    """The parameters as JSON data (``dataclasses.asdict``, tuples as lists): what a job stores."""
    return _jsonable(dataclasses.asdict(obj))


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


def first_error(exc: ValidationError, cls: type) -> ParamsError:
    """The first problem of a validation as a :class:`ParamsError`: the field's dotted path and a
    message with the field's meaning and unit; an unknown key is named with the known ones."""
    err = exc.errors()[0]
    loc = [str(p) for p in err["loc"]]
    field = ".".join(loc)
    owner, info = _field_at(cls, loc)
    if err["type"] in ("extra_forbidden", "unexpected_keyword_argument"):
        known = ", ".join(f.name for f in dataclasses.fields(owner))
        return ParamsError(
            field, f"unknown {label(owner)} parameter {loc[-1]!r}; the parameters are: {known}"
        )
    described = f" ({info.description})" if info is not None and info.description else ""
    return ParamsError(field, err["msg"] + described)


def _field_at(cls: type, loc: list[str]):
    """The parameter class that ``loc`` ends in (nested parameter classes followed), and the
    ``FieldInfo`` of the last field named on the way (None if none)."""
    owner: type = cls
    info = None
    for part in loc:
        found = field_infos(owner).get(part)
        if found is None:
            break
        info = found
        nested = found.annotation
        if not (isinstance(nested, type) and dataclasses.is_dataclass(nested)):
            break
        owner = nested
    return owner, info


def field_infos(cls: type) -> dict:
    """Each field's pydantic ``FieldInfo`` (annotation, default, description, bound metadata)."""
    return dict(cls.__pydantic_fields__)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class JobEstimate:
    """What a run will take at most (a conservative estimate from the engine's structure): peak memory
    in bytes and time in seconds on one worker, with what to change to need less of either."""

    memory_bytes: int
    seconds: float
    #: what lowers the memory, e.g. "fewer particles (n_particles)"
    memory_advice: str
    #: what lowers the time
    time_advice: str

    def __add__(self, other: JobEstimate) -> JobEstimate:
        """Two parts run one after the other: the larger memory, the sum of the times."""
        return JobEstimate(
            max(self.memory_bytes, other.memory_bytes),
            self.seconds + other.seconds,
            self.memory_advice if self.memory_bytes >= other.memory_bytes else other.memory_advice,
            self.time_advice if self.seconds >= other.seconds else other.time_advice,
        )
