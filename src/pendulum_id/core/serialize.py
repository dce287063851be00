"""Plain data for JSON: NaN and inf (not valid JSON) become None, numpy scalars Python ones;
and the JSON text the outputs are written as (:func:`json_text`)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["json_text", "jsonable"]


def jsonable(x: Any) -> Any:
    """``x`` with NaN/inf replaced by None and numpy scalars by Python numbers, recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return jsonable(x.item())
    return x


def json_text(x: Any) -> str:
    """``x`` as JSON text (NaN and inf as null, :func:`jsonable`): objects and lists one
    member a line, indented a space a level, but an object of plain values (a row of a table)
    on one line.

    Each row and each run of plain values is written by json's C encoder; the indenting
    encoder is pure Python (an hour's result, 20 000 rows: 0.56 s of a 2 s command).
    """
    return _text(jsonable(x), 1)


def _key(k: Any) -> str:
    """An object's key as json writes it (a number or bool key as its text)."""
    return json.dumps(k) if isinstance(k, str) else json.dumps({k: 0})[1:-4]


def _rows(rows: list[dict], pad: str) -> str:
    """Objects of plain values, one a line: encoded at once and cut between them (one by one
    where a string in them holds what is cut at)."""
    parts = json.dumps(rows, allow_nan=False)[2:-2].split("}, {")
    if len(parts) != len(rows):
        return ("," + pad).join(json.dumps(r, allow_nan=False) for r in rows)
    return "{" + ("}," + pad + "{").join(parts) + "}"


def _text(x: Any, level: int) -> str:
    pad, end = "\n" + " " * level, "\n" + " " * (level - 1)
    if isinstance(x, dict):
        if not x or not {type(v) for v in x.values()} & {dict, list}:
            return json.dumps(x, allow_nan=False)
        return "{" + pad + ("," + pad).join(f"{_key(k)}: {_text(v, level + 1)}"
                                            for k, v in x.items()) + end + "}"
    if isinstance(x, list):
        if not x:
            return "[]"
        types = {type(v) for v in x}
        if not types & {dict, list}:        # one C call: its separator breaks the lines
            inner = json.dumps(x, separators=("," + pad, ": "), allow_nan=False)[1:-1]
        elif types == {dict} and not {type(v) for row in x for v in row.values()} & {dict,
                                                                                    list}:
            inner = _rows(x, pad)
        else:
            inner = ("," + pad).join(_text(v, level + 1) for v in x)
        return "[" + pad + inner + end + "]"
    return json.dumps(x, allow_nan=False)
