"""The one interface every identification method has, and the registry that picks one.

A method is a small object with explicit state, fed blocks of samples (the same update code
for a whole recording in one block and for what a live link delivers)::

    method = make_method(config, kind="specific_force")
    for t, a_t, a_n in blocks:
        rows = method.feed(t, a_t, a_n)     # the (provisional) angle course of this block
        method.status()                     # a typed snapshot for a status line or a page
    result = method.finish()

The registry maps each kind of data (``Recording.meta["kind"]``) to the methods that read it;
:func:`method_class` is the one routing by kind that the API and every command use.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numpy as np

from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import ParameterError
from pendulum_id.core.physics import STANDARD_GRAVITY, exact_period_factor
from pendulum_id.core.progress import Progress, report, span
from pendulum_id.core.result import Course, Result

__all__ = ["KINDS", "COMMON_OPTIONS", "Method", "Status", "check_options", "implausible",
           "method_class",
           "methods_for", "register"]

#: The kinds of data a recording may hold: specific force (an accelerometer with gravity
#: included), linear acceleration (gravity removed by the device), angular rate (gyroscope).
KINDS = ("specific_force", "linear_acceleration", "angular_rate")
#: Settings every method honours (or needs no more than to pass on).
COMMON_OPTIONS = frozenset({"sample_rate", "radius", "method", "g", "length"})


@dataclass(frozen=True)
class Status:
    """What a method knows so far, for a status line or a live page.

    Fields a method does not know are None (``turning_points`` 0).
    """

    state: str | None = None            # "waiting" (for the release), "swinging", "stopped"
    turning_points: int = 0
    amplitude_deg: float | None = None  # the last measured amplitude and its time
    amplitude_t: float | None = None
    period_s: float | None = None       # moving averages of T, omega1, delta
    omega1_rad_s: float | None = None
    delta_per_s: float | None = None
    released_t: float | None = None
    stop_t: float | None = None
    # the course's own latest turning point and the model it follows from there (the course
    # predicted from it): phi = A exp(delta tau) cos(omega1 tau), tau = t - t_turn. None
    # where there is no course yet (mode 0); omega1 and delta None where the method predicts
    # none. In the paper's mode 2 the turn is not the last measured amplitude: the course
    # keeps to the parameters frozen in Table 1.
    course_turn_t: float | None = None
    course_turn_deg: float | None = None
    course_omega1_rad_s: float | None = None
    course_delta_per_s: float | None = None

    def to_dict(self) -> dict:
        """The snapshot as plain data (the live status and the page's state)."""
        return asdict(self)


class Method:
    """Base class of the identification methods.

    Subclasses set :attr:`name`, :attr:`kinds` (the data kinds they read) and :attr:`options`
    (the :class:`AnalysisConfig` fields they honour beyond :data:`COMMON_OPTIONS`), and
    implement :meth:`feed`, :meth:`finish` and :meth:`status`.

    Parameters
    ----------
    config : AnalysisConfig
        The settings; ``config.sample_rate`` is the nominal rate of the samples fed.
    source : str
        A name for the data (file name, link address), copied into the result.
    meta : mapping, optional
        The recording's metadata (``Recording.meta``), for a method that needs more than the
        two channels (the free-swing analysis: the three axes, run boundaries).
    """

    name: ClassVar[str] = ""
    kinds: ClassVar[tuple[str, ...]] = ()
    options: ClassVar[frozenset[str]] = frozenset()
    #: what the method does, one line (``--help`` and error messages)
    summary: ClassVar[str] = ""
    #: the share of :meth:`run`'s work that :meth:`finish` takes (the rest is feeding), for
    #: the progress it reports
    finish_share: ClassVar[float] = 0.0
    #: samples per block that :meth:`run` feeds (the result does not depend on it)
    run_block: ClassVar[int] = 1 << 16
    #: True when :meth:`finish` identifies from every sample fed (a fit or an analysis of
    #: the whole run) and the rows :meth:`feed` returns, if any, are provisional
    whole_run: ClassVar[bool] = False

    def __init__(self, config: AnalysisConfig, source: str = "",
                 meta: Mapping[str, Any] | None = None) -> None:
        self.config = config
        self.source = source
        self.meta = dict(meta or {})
        self.course = Course()          # every row fed so far (and those finish added)

    def feed(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray) -> Course:
        """Process one block of samples; returns the angle course rows it produced."""
        raise NotImplementedError

    def finish(self, progress: Progress | None = None) -> Result:
        """End of the stream: flush and return the result (the same on a second call).

        ``progress(done, total)``, if given, follows the work done at the end of the stream.
        """
        raise NotImplementedError

    def status(self) -> Status:
        """A snapshot of what the method knows so far."""
        return Status()

    def settled_rows(self) -> Course | None:
        """The rows of the course that settled since the last call, in order, or None for a
        method whose rows are final as :meth:`feed` returns them (the paper's).

        A method whose running rows are provisional (the improved method's, before its
        identifications catch up with them) gives each row again once it is a period old,
        from the best identification then (:meth:`EomFitMethod.settled_rows
        <pendulum_id.methods.eomfit.method.EomFitMethod.settled_rows>`); after
        :meth:`finish`, the rest from the final result.
        """
        return None

    def run(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
            progress: Progress | None = None) -> Result:
        """Batch use: feed the arrays (in blocks of :attr:`run_block` samples) and finish.

        Parameters
        ----------
        t, a_t, a_n : ndarray
            The samples (s, m/s^2, m/s^2).
        progress : callable, optional
            Called as ``progress(done, total)`` as the work proceeds: the samples fed, then
            the stages of :meth:`finish` (their share is :attr:`finish_share`).

        Returns
        -------
        Result
        """
        n, block = len(t), self.run_block
        feeding = span(progress, 0.0, 1.0 - self.finish_share)
        for i in range(0, max(n, 1), block):
            self.feed(t[i:i + block], a_t[i:i + block], a_n[i:i + block])
            report(feeding, min(i + block, n), max(n, 1))
        result = self.finish(progress=span(progress, 1.0 - self.finish_share, 1.0))
        report(progress, 1.0)
        return result

    def run_blocks(self, blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]]],
                   rows: int, progress: Progress | None = None) -> Result:
        """Batch use over samples read block by block (a recording longer than memory
        holds, :class:`~pendulum_id.io.readers.BlockReader`): :meth:`run`'s result without
        the arrays.

        Parameters
        ----------
        blocks : callable
            ``blocks()`` gives the (t, a_t, a_n) blocks in order, from the start at each
            call (a method may read them more than once).
        rows : int
            How many samples they hold (for ``progress``).
        progress : callable, optional
            As in :meth:`run`.
        """
        feeding = span(progress, 0.0, 1.0 - self.finish_share)
        done, block = 0, self.run_block
        for t, a_t, a_n in blocks():
            for i in range(0, len(t), block):
                self.feed(t[i:i + block], a_t[i:i + block], a_n[i:i + block])
            done += len(t)
            report(feeding, min(done, rows), max(rows, 1))
        result = self.finish(progress=span(progress, 1.0 - self.finish_share, 1.0))
        report(progress, 1.0)
        return result


#: Periods scattering by more than this (relative) are flagged by :func:`implausible`.
PERIOD_SCATTER = 0.25


def implausible(result: Result, mean_a_n: float | None = None,
                g: float = STANDARD_GRAVITY) -> list[str]:
    """What a person would call absurd in ``result``: warnings to carry with it.

    - delta > 0 over the periods: the swing would grow, which no free pendulum does;
    - periods that scatter by more than :data:`PERIOD_SCATTER` (10th to 90th percentile over
      the median), each over the undamped pendulum's T/T0 at its amplitudes (the mean of its
      two, :func:`~pendulum_id.core.physics.exact_period_factor`: 1.76 at 150 deg): so much the
      period of one pendulum does not move, so such turning points are not those of one
      swing;
    - for specific force, a mean a_n (``mean_a_n``) below g/2: a swing keeps a_n between
      g cos(phi_m) and g + r phi'^2, above g/2 on average up to 90 deg, so the data most
      likely hold no gravity (a gravity-free export read as specific force).
    """
    out = []
    T = (result.table2.get("period_s") or {}).get("average")
    delta = (result.table2.get("delta_per_s") or {}).get("average")
    if delta is not None and np.isfinite(delta) and T and delta * T > 0.01:
        out.append(f"delta = {delta:+.4g} 1/s > 0: the amplitudes grow, which no free swing does "
                   "(a driven pendulum, or data of another kind: --kind, --gravity)")
    kept = [p for p in result.periods if np.isfinite(p.period)]
    periods = np.array([p.period for p in kept])
    # over T/T0 at the period's amplitude (the mean of its two; 1 where that is no number)
    amp = np.array([0.5 * (abs(p.amplitude1) + abs(p.amplitude2)) for p in kept])
    factor = exact_period_factor(np.minimum(amp, np.radians(179.0)))
    periods = periods / np.where(np.isfinite(factor), factor, 1.0)
    if len(periods) >= 4:
        p10, p50, p90 = np.percentile(periods, [10, 50, 90])
        if p50 > 0 and (p90 - p10) / p50 > PERIOD_SCATTER:
            out.append(f"the periods found scatter from {p10:.4g} to {p90:.4g} s (10th to 90th "
                       "percentile, each over T/T0 at its amplitude): the turning points are "
                       "not those of one swing (check --kind, --gravity, --axes)")
    if mean_a_n is not None and np.isfinite(mean_a_n) and mean_a_n < 0.5 * g:
        out.append(f"a_n averages {mean_a_n:.3g} m/s^2, far below g: the data hold no gravity "
                   "(give --gravity removed, or --kind)")
    return out


#: kind -> {method name -> class}; filled by :func:`register` (see ``methods/__init__.py``)
_REGISTRY: dict[str, dict[str, type[Method]]] = {k: {} for k in KINDS}
#: kind -> the method used when the user names none (or names "improved", the best one)
_DEFAULT: dict[str, str] = {}


def register(cls: type[Method], *, default_for: Iterable[str] = ()) -> type[Method]:
    """Add ``cls`` to the registry under its name, for each of its kinds."""
    for kind in cls.kinds:
        _REGISTRY[kind][cls.name] = cls
    for kind in default_for:
        _DEFAULT[kind] = cls.name
    return cls


def methods_for(kind: str) -> dict[str, type[Method]]:
    """The methods that read data of ``kind`` (name -> class)."""
    if kind not in _REGISTRY:
        raise ParameterError(f"kind must be one of {', '.join(map(repr, KINDS))}, got {kind!r}")
    return dict(_REGISTRY[kind])


def method_class(method: str | None, kind: str = "specific_force") -> type[Method]:
    """The method class for ``method`` on data of ``kind``.

    ``None`` and ``"improved"`` mean the best method for that kind (the equation-of-motion
    fit for specific force, the free-swing analysis for gravity-free or gyroscope data).
    """
    available = methods_for(kind)
    if method is None or (method == "improved" and method not in available):
        method = _DEFAULT[kind]
    if method not in available:
        known = {name: c for k in _REGISTRY.values() for name, c in k.items()}
        if method in known:
            raise ParameterError(
                f"method {method!r} cannot analyse {kind} data (it reads "
                f"{' or '.join(known[method].kinds)}); for {kind} use one of "
                f"{', '.join(map(repr, sorted(available)))}")
        raise ParameterError(f"method must be one of {', '.join(map(repr, sorted(known)))}, "
                             f"got {method!r}")
    return available[method]


def check_options(cls: type[Method], given: Iterable[str] | Mapping[str, str]) -> None:
    """Reject a setting in ``given`` (AnalysisConfig field names) that ``cls`` cannot honour.

    ``given`` may map each field name to the name the user gave it (``"q_t"`` to ``"--q-t"``),
    which the message then shows.
    """
    valid = {f.name for f in fields(AnalysisConfig)}
    shown_as = dict(given) if isinstance(given, Mapping) else {name: name for name in given}
    for name, shown in shown_as.items():
        if name not in valid:
            raise ParameterError(f"unknown analysis option {name!r}; known: "
                                 f"{', '.join(sorted(valid))}")
        if name in COMMON_OPTIONS or name in cls.options:
            continue
        takers = sorted({c.name for k in _REGISTRY.values() for c in k.values()
                         if name in c.options})
        hint = f" (an option of the {' and '.join(takers)} method)" if takers else ""
        raise ParameterError(f"{shown}: the {cls.name} method does not use this option"
                             f"{hint}; {cls.summary}")


def make_method(config: AnalysisConfig, kind: str = "specific_force", source: str = "",
                given: Iterable[str] | Mapping[str, str] = (),
                meta: Mapping[str, Any] | None = None) -> Method:
    """The method ``config.method`` names for data of ``kind``, checked against ``given``
    (the settings the user gave, see :func:`check_options`)."""
    cls = method_class(config.method, kind)
    check_options(cls, given)
    return cls(config, source=source, meta=meta)
