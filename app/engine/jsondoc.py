"""JSON parsing with a nesting limit: ``json.loads`` recurses once per level and raises RecursionError
near 1,000 levels, so every parser of uploaded JSON checks the depth first, without recursion."""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

#: deeper than any document of ours (a map file nests 4 levels, a walk 3, job parameters 3)
MAX_JSON_DEPTH = 32
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)


class JsonTooDeepError(ValueError):
    """The document nests arrays and objects deeper than the limit."""


def json_depth(text: str | bytes) -> int:
    """The deepest nesting of arrays and objects in a JSON text (brackets inside strings not counted).

    >>> json_depth('{"a": [1, [2, "[[["]]}')
    3
    """
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    if b"[" not in data and b"{" not in data:
        return 0
    a = np.frombuffer(_STRING.sub(b'""', data), np.uint8)
    step = (a == ord("[")).astype(np.int32) + (a == ord("{"))
    step -= (a == ord("]")).astype(np.int32) + (a == ord("}"))
    return int(np.cumsum(step).max(initial=0))


def loads(text: str | bytes, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` after checking the nesting depth; raises :class:`JsonTooDeepError` past ``max_depth``
    (and json.JSONDecodeError / UnicodeDecodeError as json.loads does)."""
    depth = json_depth(text)
    if depth > max_depth:
        raise JsonTooDeepError(f"JSON nested {depth} levels deep; at most {max_depth} levels are accepted")
    return json.loads(text)
