"""Uniform validation helpers: messages name the parameter, what is allowed and what was given."""

from __future__ import annotations

import math
from collections.abc import Iterable

from pendulum_id.core.errors import ParameterError


def shorten(text: object, limit: int = 60) -> str:
    """``repr(text)`` of a quoted input, cut to ``limit`` characters (an error message quotes
    what it must, never a whole line of a file)."""
    r = repr(text) if not isinstance(text, str) or len(text) <= limit else repr(text[:limit])
    return r if len(r) <= limit + 2 else r[:limit] + "..."


def check_positive(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite and > 0, else raise ParameterError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    return v


#: The sample rates an analysis accepts (Hz).
MIN_RATE, MAX_RATE = 0.1, 1e6


def check_rate(name: str, value: float) -> float:
    """``value`` as float if it is a sample rate in [MIN_RATE, MAX_RATE] Hz, else raise."""
    v = check_positive(name, value)
    if not MIN_RATE <= v <= MAX_RATE:
        raise ParameterError(f"{name} must be between {MIN_RATE:g} and {MAX_RATE:g} Hz, "
                             f"got {value!r}")
    return v


def check_nonnegative(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite and >= 0, else raise ParameterError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number >= 0, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise ParameterError(f"{name} must be a number >= 0, got {value!r}")
    return v


def check_between(name: str, value: float, low: float, high: float) -> float:
    """Return ``value`` as float if it is a number in [low, high], else raise ParameterError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not low <= v <= high:
        raise ParameterError(f"{name} must be a number between {low:g} and {high:g}, "
                             f"got {value!r}")
    return v


def check_int(name: str, value: int, minimum: int = 1) -> int:
    """Return ``value`` if it is an integer >= ``minimum``, else raise ParameterError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def check_option(name: str, value: object, allowed: Iterable[object]) -> object:
    """Return ``value`` if it is one of ``allowed``, else raise ParameterError."""
    allowed = tuple(allowed)
    if value not in allowed:
        choices = ", ".join(repr(a) for a in allowed)
        raise ParameterError(f"{name} must be one of {choices}, got {value!r}")
    return value


def parse_host_port(text: str, option: str, default_host: str = "127.0.0.1",
                    port_alone: bool = True) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT``, ``:PORT``, or ``PORT`` alone if ``port_alone``) for the
    option ``option``; an empty host is ``default_host``; port 0 picks a free one."""
    text = text.strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        if not port_alone:
            raise ParameterError(f"{option} needs HOST:PORT, got {text!r}")
        host, port = "", text
    host = host.strip("[]") or default_host
    try:
        number = int(port)
    except ValueError:
        raise ParameterError(f"{option}: expected HOST:PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise ParameterError(f"{option}: port must be in 0..65535, got {number}")
    return host, number
