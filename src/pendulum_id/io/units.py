"""Units named in a column header, to SI: ``t [ms]``, ``a_t (g)``, ``Gyroscope x (deg/s)``.

Each function takes the unit text found between brackets (or "" when there is none) and gives
the factor to SI, or raises :class:`~pendulum_id.core.errors.InputError` naming the column and
the units it knows.
"""

from __future__ import annotations

import math
import re

from pendulum_id.core.errors import InputError
from pendulum_id.core.physics import STANDARD_GRAVITY

__all__ = ["header_unit", "time_scale", "acceleration_scale", "rate_scale"]

_UNIT = re.compile(r"[(\[]([^)\]]*)[)\]]\s*$")

TIME = {"": 1.0, "s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "ms": 1e-3,
        "msec": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "usec": 1e-6, "ns": 1e-9}
ACCELERATION = {"": 1.0, "m/s^2": 1.0, "m/s²": 1.0, "m/s2": 1.0, "m*s^-2": 1.0,
                "ms^-2": 1.0, "m/s/s": 1.0, "mps2": 1.0, "g": STANDARD_GRAVITY,
                "gs": STANDARD_GRAVITY, "mg": 1e-3 * STANDARD_GRAVITY, "ft/s^2": 0.3048,
                "ft/s²": 0.3048, "ft/s2": 0.3048, "cm/s^2": 0.01, "cm/s²": 0.01,
                "gal": 0.01}
RATE = {"": 1.0, "rad/s": 1.0, "rad s^-1": 1.0, "deg/s": math.pi / 180.0,
        "°/s": math.pi / 180.0, "dps": math.pi / 180.0, "degree/s": math.pi / 180.0,
        "degrees/s": math.pi / 180.0}


def header_unit(name: str) -> str:
    """The unit written at the end of a column name (lower case), "" when none."""
    m = _UNIT.search(name.strip().strip("\"'"))
    return m.group(1).strip().lower().replace(" ", "") if m else ""


def _scale(table: dict[str, float], what: str, name: str, source: str) -> float:
    unit = header_unit(name)
    key = unit if unit in table else unit.replace("sec", "s")
    if key not in table:
        known = ", ".join(k for k in table if k)
        raise InputError(f"{source}: column {name.strip()[:40]!r}: unit {unit[:20]!r} not "
                         f"understood for {what} (known: {known})")
    return table[key]


def time_scale(name: str, source: str) -> float:
    """Seconds per unit of a time column named ``name``."""
    return _scale(TIME, "a time", name, source)


def acceleration_scale(name: str, source: str) -> float:
    """m/s^2 per unit of an acceleration column named ``name``."""
    return _scale(ACCELERATION, "an acceleration", name, source)


def rate_scale(name: str, source: str) -> float:
    """rad/s per unit of an angular-rate column named ``name``."""
    return _scale(RATE, "an angular rate", name, source)
