"""JSON parsing with a nesting limit: ``json.loads`` recurses once per level and raises RecursionError
near 1,000 levels, so every parser of uploaded JSON checks the depth first, without recursion."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numba import njit

#: deeper than any document of ours (a map file nests 4 levels, a walk 3, job parameters 3)
MAX_JSON_DEPTH = 32


class JsonTooDeepError(ValueError):
    """The document nests arrays and objects deeper than the limit."""


@njit(cache=True, nogil=True)
def _depth_kernel(a: np.ndarray, state: np.ndarray) -> None:
    """Advance ``state`` = (depth, deepest, in_string, escaped) over the bytes ``a``."""
    depth, deepest, in_string, escaped = state[0], state[1], state[2], state[3]
    for c in a:
        if in_string:
            if escaped:
                escaped = 0
            elif c == 92:  # backslash
                escaped = 1
            elif c == 34:  # quote
                in_string = 0
        elif c == 34:
            in_string = 1
        elif c == 91 or c == 123:  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif c == 93 or c == 125:  # ] }
            depth -= 1
    state[0], state[1], state[2], state[3] = depth, deepest, in_string, escaped


class DepthMeter:
    """The nesting depth of a JSON text fed in pieces (a request body as it arrives)."""

    def __init__(self) -> None:
        self._state = np.zeros(4, np.int64)

    def feed(self, data: bytes) -> int:
        """Take the next piece; returns the deepest nesting so far."""
        if data:
            _depth_kernel(np.frombuffer(data, np.uint8), self._state)
        return int(self._state[1])


def json_depth(text: str | bytes) -> int:
    """The deepest nesting of arrays and objects in a JSON text (brackets inside strings not counted);
    one pass, linear in the size.

    >>> json_depth('{"a": [1, [2, "[[[\\\\"]"]]}')
    3
    """
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    if b"[" not in data and b"{" not in data:
        return 0
    return DepthMeter().feed(data)


def loads(text: str | bytes, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` after checking the nesting depth; raises :class:`JsonTooDeepError` past ``max_depth``
    (and json.JSONDecodeError / UnicodeDecodeError as json.loads does)."""
    depth = json_depth(text)
    if depth > max_depth:
        raise JsonTooDeepError(f"JSON nested {depth} levels deep; at most {max_depth} levels are accepted")
    return json.loads(text)
