"""The Python API: one call from a file, a recording, a table or arrays to a :class:`Result`.

    >>> import pendulum_id
    >>> result = pendulum_id.analyze("rec.csv", radius=0.42)        # doctest: +SKIP
    >>> result                                                        # doctest: +SKIP
    Result(method='improved', source='rec.csv')
      T = 1.25070 s, delta = -0.019240 1/s, 172 amplitudes, release 1.000 s, stop -

Every command of the CLI goes through :func:`load` (reading, and what the data hold: the
kind routing) and :func:`method_for` (the method for that kind, with the options checked).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any

import numpy as np

from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.core.progress import Progress
from pendulum_id.core.recording import Recording
from pendulum_id.core.result import Result
from pendulum_id.io.kinds import apply_kind, orient_normal
from pendulum_id.io.readers import BlockReader, open_blocks, read_recording
from pendulum_id.methods import Method, make_method

__all__ = ["analyze", "load", "method_for", "open_stream", "recording_kind", "time_window"]

#: the AnalysisConfig fields ``analyze`` takes as options
_OPTIONS = {f.name for f in fields(AnalysisConfig)} - {"sample_rate", "radius", "method"}
_DEFAULTS = AnalysisConfig(sample_rate=1.0)


def _from_table(frame: Any, rate: float | None) -> Recording:
    """A pandas DataFrame (or any mapping of columns) with columns t, a_t, a_n."""
    cols = {str(c).strip().lower(): c for c in frame.keys()}
    pick = {}
    for role, names in (("t", ("t", "time")), ("a_t", ("a_t", "at", "x")),
                        ("a_n", ("a_n", "an", "y"))):
        key = next((cols[n] for n in names if n in cols), None)
        if key is None and role != "t":
            raise InputError(f"table: no {role} column (have {', '.join(map(str, cols.values()))})")
        pick[role] = key
    a_t = np.asarray(frame[pick["a_t"]], dtype=float)
    a_n = np.asarray(frame[pick["a_n"]], dtype=float)
    if pick["t"] is None:
        if rate is None:
            raise InputError("table has no time column: give rate=HZ")
        t = np.arange(len(a_t)) / rate
    else:
        t = np.asarray(frame[pick["t"]], dtype=float)
    return _from_arrays(t, a_t, a_n, rate, "table")


def _from_arrays(t, a_t, a_n, rate: float | None, source: str) -> Recording:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise InputError(f"{source}: t must be a 1-D array of at least 2 samples")
    step = np.diff(t)
    if not np.all(np.isfinite(t)) or (step <= 0).any():
        i = int(np.flatnonzero(~(step > 0))[0]) + 1 if (step <= 0).any() else 0
        raise InputError(f"{source}: time does not increase at sample {i}")
    if rate is None:
        rate = 1.0 / float(np.median(step))
    return Recording(t, a_t, a_n, rate, {"source": source})


def load(source: str | os.PathLike | Recording | Any, *, rate: float | None = None,
         columns: str | None = None, calibration: Any = None, fmt: str | None = None,
         kind: str | None = None, gravity: str | None = None,
         axes: str | None = None, t_start: float | None = None,
         t_end: float | None = None) -> Recording:
    """A :class:`Recording` from a file, a recording, a table or arrays, its kind settled.

    Parameters
    ----------
    source : path, Recording, DataFrame or (t, a_t, a_n)
        A file (any format :func:`~pendulum_id.io.readers.read_recording` reads), a
        recording, a pandas DataFrame (or a mapping of columns) with columns ``t`` (or
        ``time``), ``a_t``, ``a_n``, or a tuple of three arrays (s, m/s^2, m/s^2).
    rate : float, optional
        Sample rate (Hz); required without a time column.
    columns, calibration, fmt
        How to read a file (see :func:`~pendulum_id.io.readers.read_recording`).
    kind : {"specific_force", "linear_acceleration", "angular_rate"}, optional
        What the data hold; default: detected (a plain two-channel file is specific force).
    gravity : {"included", "removed"}, optional
        Accelerations with gravity included (specific force) or removed.
    axes : str, optional
        Axes of a three-axis file, e.g. ``"x"`` or ``"-x,y"`` (default: principal components).
    t_start, t_end : float, optional
        Keep only the samples from ``t_start`` to ``t_end`` (s, the recording's own times).

    Returns
    -------
    Recording
        With ``meta["kind"]`` set.
    """
    if isinstance(source, Recording):
        rec = source
        if rate is not None:
            rec = Recording(rec.t, rec.a_t, rec.a_n, rate, dict(rec.meta))
    elif isinstance(source, (str, os.PathLike)):
        rec = read_recording(source, rate=rate, columns=columns, calibration=calibration,
                             fmt=fmt)
    elif isinstance(source, tuple) and len(source) == 3:
        rec = _from_arrays(*source, rate, "arrays")
    elif hasattr(source, "keys") and hasattr(source, "__getitem__"):
        rec = _from_table(source, rate)
    else:
        raise InputError("source must be a path, a Recording, a DataFrame or a tuple "
                         f"(t, a_t, a_n), got {type(source).__name__}")
    if t_start is not None or t_end is not None:
        rec = time_window(rec, t_start, t_end)
    if kind or gravity or axes:
        rec = apply_kind(rec, kind, axes, gravity)
    return orient_normal(rec)


#: Files this large and more are read block by block where they can be (:func:`open_stream`):
#: about half an hour at 500 Hz; a smaller file costs less read whole than read twice.
STREAM_MIN_BYTES = 32 << 20


def open_stream(source: str | os.PathLike, *, rate: float | None = None,
                columns: str | None = None, calibration: Any = None, fmt: str | None = None,
                kind: str | None = None, gravity: str | None = None,
                axes: str | None = None, t_start: float | None = None,
                t_end: float | None = None,
                min_bytes: int | None = None) -> BlockReader | None:
    """A reader of the file ``source`` block by block, for an analysis whose memory does not
    grow with the recording (:meth:`~pendulum_id.methods.base.Method.run_blocks`), or None
    where :func:`load` is to read it whole.

    It streams a plain delimited file of ``min_bytes`` (default :data:`STREAM_MIN_BYTES`)
    and more read as :func:`load` reads it
    with no ``kind``, ``gravity``, ``axes``, ``t_start`` or ``t_end`` (see
    :func:`~pendulum_id.io.readers.open_blocks`); the samples are the ones :func:`load`
    gives, and so is the result. The parameters are :func:`load`'s.
    """
    if kind or gravity or axes or t_start is not None or t_end is not None:
        return None
    try:
        if os.path.getsize(source) < (STREAM_MIN_BYTES if min_bytes is None else min_bytes):
            return None
    except OSError:
        return None                     # load names the file
    return open_blocks(source, rate=rate, columns=columns, calibration=calibration, fmt=fmt)


def time_window(rec: Recording, t_start: float | None, t_end: float | None) -> Recording:
    """The samples of ``rec`` from ``t_start`` to ``t_end`` (s), its three axes with them."""
    lo = -np.inf if t_start is None else float(t_start)
    hi = np.inf if t_end is None else float(t_end)
    for label, v in (("t_start", t_start), ("t_end", t_end)):
        if v is not None and not np.isfinite(v):
            raise ParameterError(f"{label} must be a finite number of seconds, got {v!r}")
    if hi <= lo:
        raise ParameterError(f"t_end ({hi:g} s) must come after t_start ({lo:g} s)")
    keep = (rec.t >= lo) & (rec.t <= hi)
    if keep.sum() < 2:
        span = f"{rec.t[0]:g} to {rec.t[-1]:g} s" if len(rec) else "no samples"
        raise InputError(f"{rec.meta.get('source', 'recording')}: fewer than 2 samples between "
                         f"{lo:g} and {hi:g} s (the recording spans {span})")
    meta = dict(rec.meta)
    if meta.get("xyz") is not None and len(meta["xyz"]) == len(rec):
        meta["xyz"] = np.asarray(meta["xyz"])[keep]
    meta["window"] = {"t_start": t_start, "t_end": t_end}
    return Recording(rec.t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate, meta)


def recording_kind(recording: Recording) -> str:
    """What the recording holds: ``meta["kind"]``, specific force when it does not say."""
    return str(recording.meta.get("kind") or "specific_force")


def method_for(recording: Recording, config: AnalysisConfig,
               given: Iterable[str] | Mapping[str, str] = (),
               source: str | None = None) -> Method:
    """The method that analyses ``recording`` with ``config`` (routed by the data's kind).

    Parameters
    ----------
    recording : Recording
    config : AnalysisConfig
        ``config.method``: a method name or ``"improved"``, the best one for the kind.
    given : names of the settings the user gave (or a mapping to how they were given, such
        as ``{"q_t": "--q-t"}``); one the method cannot honour raises ParameterError.
    source : str, optional
        A name for the data in the result (default: the recording's ``meta["source"]``).
    """
    return make_method(config, kind=recording_kind(recording),
                       source=str(recording.meta.get("source", "")) if source is None else source,
                       given=given, meta=recording.meta)


def analyze(source: str | os.PathLike | Recording | Any, *, radius: float | None = None,
            method: str = "improved", config: AnalysisConfig | None = None,
            rate: float | None = None, kind: str | None = None, gravity: str | None = None,
            axes: str | None = None, t_start: float | None = None, t_end: float | None = None,
            progress: Progress | None = None, **options: Any) -> Result:
    """Identify the oscillation in ``source``.

    Parameters
    ----------
    source : path, Recording, DataFrame or (t, a_t, a_n)
        See :func:`load`.
    radius : float, optional
        Distance of the sensor from the pivot (m). The improved method needs it.
    method : {"improved", "paper", "freeswing"}
        "improved" (default): the best method for the kind of data (the equation-of-motion
        fit for specific force, the free-swing analysis for gravity-free or gyroscope data);
        "paper": the reference method of the MMSJ 2016 paper.
    config : AnalysisConfig, optional
        All the settings at once, instead of ``radius``, ``method`` and ``options`` (its
        ``sample_rate`` is used as given). Fields that differ from their defaults count as
        given.
    rate, kind, gravity, axes, t_start, t_end
        See :func:`load`.
    progress : callable, optional
        Called as ``progress(done, total)`` while the analysis runs (the samples fed, then
        the stages of the method's final work), e.g. to draw a progress bar.
    **options
        Further :class:`~pendulum_id.core.config.AnalysisConfig` fields
        (``mode1_threshold_deg``, ``tangential_sign``, ``decimation``, ...). One the chosen
        method does not use raises :class:`~pendulum_id.core.errors.ParameterError`.

    Returns
    -------
    Result

    Raises
    ------
    InputError
        The source cannot be read.
    ParameterError
        A setting is out of range or not one the method uses.
    NoSwingError
        No swing to analyse.

    Examples
    --------
    >>> from pendulum_id.sim.simulate import paper_demo_config, simulate
    >>> rec, truth = simulate(paper_demo_config())
    >>> res = analyze(rec, radius=0.42)                              # doctest: +SKIP
    >>> res.to_dataframe("amplitudes").head()                        # doctest: +SKIP
    """
    unknown = sorted(set(options) - _OPTIONS)
    if unknown:
        raise TypeError(f"analyze() got unknown option(s) {', '.join(unknown)}; known: "
                        f"{', '.join(sorted(_OPTIONS))}")
    rec = load(source, rate=rate, kind=kind, gravity=gravity, axes=axes, t_start=t_start,
               t_end=t_end)
    if config is not None:
        if options or radius is not None or method != "improved":
            raise TypeError("analyze(): give either config or radius/method/options, not both")
        given = [f.name for f in fields(AnalysisConfig) if f.name in _OPTIONS
                 and getattr(config, f.name) != getattr(_DEFAULTS, f.name)]
    else:
        config = AnalysisConfig(sample_rate=rec.sample_rate, radius=radius, method=method,
                                **options)
        given = list(options)
    return method_for(rec, config, given=given).run(rec.t, rec.a_t, rec.a_n, progress=progress)
