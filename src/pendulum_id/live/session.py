"""Live analysis: the link's bytes -> decoder -> one :class:`~pendulum_id.methods.base.Method`
per source address -> the angle file, the raw file, a status line and, at the end, the JSON.

    pendulum-id live --port socket://127.0.0.1:5000 --radius 0.42 --json out.json \\
        --angle-out angle.csv --raw-out raw.csv

The pieces, usable on their own:

:class:`LiveSession`
    Takes bytes (:meth:`LiveSession.feed_bytes`), keeps a decoder
    (:class:`~pendulum_id.live.protocol.Decoder` or :class:`~pendulum_id.live.protocol.TextDecoder`)
    and, per source address, a method (:func:`~pendulum_id.methods.make_method`: the same
    core ``analyze`` uses, the configuration's method), appends the angle course to the
    angle file and every accepted sample to the raw file, and builds the JSON at
    :meth:`LiveSession.finish`.
    It does no I/O on the link and needs no thread.
:func:`run_session`
    The loop: read the :class:`~pendulum_id.live.link.Link`, feed the session, reopen a dropped
    link with backoff, stop at the end of the stream, at ``duration`` or when ``stop`` is set.

A phone running phyphox (``live --phyphox``) comes through the same session:
``protocol="phyphox"`` with a :class:`~pendulum_id.live.phyphox.PhyphoxDecoder` (the bytes are
its ``/get`` answers, the blocks its three axes), the method routed by the kind its sensor
gives, the axes found by :class:`~pendulum_id.live.phyphox.AxisFinder`; a method that
identifies from the whole run gets it once more at the end with the axes of all of it.

The method is the configuration's (``--method``). With the
paper's method the rows written live are the final course, the same as ``analyze``'s. The
improved method fits the whole run when it ends: the rows (and the status) while it runs
are its provisional course, and the JSON at the end holds its final identification -- the
same as ``analyze`` on the samples of ``--raw-out``.

Hook for other front ends (e.g. a web view)
-------------------------------------------
``LiveSession.on_update`` is a list of callables; after each batch of samples has been
analysed and its rows written (and flushed, when due), each is called as::

    callback(source, rows, status)

- ``source`` (str): the source address, 4 or 16 upper-case hex digits (``"0001"``), or
  ``"text"`` for the text protocol.
- ``rows`` (numpy array, shape (k, 5), k >= 1): the new angle-course rows of that source,
  columns t (s), phi (rad), omega (rad/s), epsilon (rad/s^2), mode (-1, 0, 1, 2, 3) -- the
  rows of the angle file, before the conversion to degrees. Do not keep a reference and
  modify it.
- ``status`` (dict): :meth:`LiveSession.status` of that source: ``source``, ``t``,
  ``samples``, ``samples_per_s``, ``frames``, ``lost_frames``, ``bad_checksum``,
  ``amplitude_deg``, ``amplitude_t``, ``period_s``, ``omega1_rad_s``, ``delta_per_s``,
  ``mode``, ``state`` (waiting, swinging, stopped), ``released_t``, ``stop_t``,
  ``turning_points``, ``rows``, ``ended``.

``LiveSession.on_settled`` likewise: ``callback(source, rows)`` with the rows of the course
that settled (a method whose running rows are provisional, the improved method's, gives each
row again once it is a period old: :meth:`Method.settled_rows
<pendulum_id.methods.base.Method.settled_rows>`), as they are appended to the settled file
(``stem.settled.csv`` beside the angle file).

Callbacks run in the thread that feeds the session (the thread of :func:`run_session`), so
they must be quick; a web server should hand the data to its own loop (e.g.
``loop.call_soon_threadsafe``). An exception in a callback does not stop the acquisition:
it is counted (``callback_errors`` in the JSON's ``live`` part) and the first one is kept in
``LiveSession.callback_error``. To run the loop in a thread and stop it from another, pass a
``threading.Event`` as ``stop`` to :func:`run_session`, then call
:meth:`LiveSession.finish`.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import InputError, NoSwingError, ParameterError
from pendulum_id.core.validation import check_int, check_nonnegative
from pendulum_id.io.readers import default_calibration
from pendulum_id.io.sinks import ANGLE_HEADER, format_angle_rows, write_angle_csv
from pendulum_id.live.link import Link, LinkDropped, LinkLost
from pendulum_id.live.phyphox import AxisFinder, PhyphoxDecoder
from pendulum_id.live.protocol import Block, Decoder, TextDecoder
from pendulum_id.methods import Method, make_method

#: Default nominal sample rate (Hz): places a source's samples only until its frames give
#: the measured interval, and is the method's nominal rate when it is not measured.
NOMINAL_RATE = 500.0
#: ``batch="auto"``: this much sensor time (s) per source followed, at most AUTO_BATCH_MAX.
#: One sensor is analysed frame by frame; a thousand are analysed once a second, which is
#: what lets one core follow them (the method's cost per call, not per sample, dominates
#: small batches).
AUTO_BATCH_PER_SOURCE = 0.001
AUTO_BATCH_MAX = 1.0
#: The run loop waits at most this long (s) for bytes before it looks at the clock again.
POLL = 0.05
#: The status line is redrawn at most this often (s).
STATUS_EVERY = 0.2
#: Window (s) of the samples/s figure.
RATE_WINDOW = 2.0
#: The keys of the JSON's ``link`` named by the issue; the others follow them.
LINK_KEYS = ("frames", "samples", "bad_checksum", "lost_frames", "resyncs", "reconnects")


def _derived_path(path: str, index: int, source: str) -> str:
    """The file of the ``index``-th source: the path itself for the first, else
    ``stem.SOURCE.suffix``."""
    if index == 0:
        return path
    p = Path(path)
    return str(p.with_name(f"{p.stem}.{source}{p.suffix}"))


#: Sources (sensor addresses) a live session follows at most by default; each opens its files.
MAX_SOURCES = 64


def final_angle_path(path: str) -> str:
    """Where the final course of a whole-run method goes beside the running angle file
    ``path``: ``stem.final.suffix``."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}.final{p.suffix or '.csv'}"))


def settled_angle_path(path: str) -> str:
    """Where the settled course (each row again once it is a period old) goes beside the
    running angle file ``path``: ``stem.settled.suffix``."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}.settled{p.suffix or '.csv'}"))


def _open_out(path: str, header: str) -> IO[str]:
    try:
        fh = open(path, "w", encoding="utf-8", newline="\n")
    except OSError as exc:
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    fh.write(header + "\n")
    fh.flush()
    return fh


class _Track:
    """One source: its analyzer, its files and what it has produced."""

    def __init__(self, source: str, index: int) -> None:
        self.source = source
        self.index = index
        self.analyzer: Method | None = None
        self.angle_path: str | None = None
        self.final_path: str | None = None      # the final course (a whole-run method)
        self.settled_path: str | None = None    # the settled course (Method.settled_rows)
        self.settled_fh: IO[str] | None = None
        self.settled_error: str | None = None
        self.rows_settled = 0
        self.settled_t = -math.inf              # the time of the last settled row
        self.raw_path: str | None = None
        self.angle_fh: IO[str] | None = None
        self.raw_fh: IO[str] | None = None
        self.rows_written = 0
        self.samples = 0
        self.pending: list[Block] = []
        self.pending_since: float | None = None
        self.last_mode: int | None = None
        self.last_t: float | None = None
        self.rate_window: deque[tuple[float, int]] = deque()
        self.result = None
        self.error: str | None = None
        self.failure: str | None = None     # traceback of an analysis that raised
        self.axes: AxisFinder | None = None  # a phone's three axes -> a_t, a_n
        self.axes_used: dict | None = None   # the axes of the whole run (_whole_run)


class LiveSession:
    """Decoder + one method per source + the live outputs; see the module docstring.

    Parameters
    ----------
    make_config : callable
        ``make_config(sample_rate) -> AnalysisConfig`` for a new source (its ``method`` is
        passed through to make_method).
    protocol : {"api", "text", "phyphox"}
        XBee API frames, text lines ``t a_t a_n``, or a phone's ``/get`` answers (give the
        ``decoder``, :class:`~pendulum_id.live.phyphox.PhyphoxDecoder`).
    escaped : bool
        API mode 2.
    rate : float, optional
        Nominal sample rate (Hz). Default: the rate measured from the frames' timestamps
        (:data:`NOMINAL_RATE` until it is known).
    calibration : dict, optional
        Counts calibration as from :func:`pendulum_id.io.readers.load_calibration`
        (default: the ADIS16006 data sheet).
    angle_out, raw_out : str, optional
        The angle file and the raw file; the first source writes to them, each further
        source to ``stem.SOURCE.suffix``. Created at once (a bad path fails before the link
        is opened).
    batch : float or "auto"
        Sensor time (s) a source's samples are collected before they are analysed together;
        0 analyses whatever each read delivered (lowest latency). "auto":
        :data:`AUTO_BATCH_PER_SOURCE` per source followed, at most :data:`AUTO_BATCH_MAX`
        (the latency grows with the number of sensors, so one core keeps up with them).
    flush_interval : float
        Files are flushed when this much time (s) has passed since the last flush (0: after
        every batch). At most 1 s.
    clock : callable
        Wall clock (s), ``time.monotonic`` by default.
    decoder : PhyphoxDecoder, optional
        The decoder of ``protocol="phyphox"``; its ``kind`` routes the method.
    axes : str, optional
        A phone's tangential (or rotation) and radial axes, ``"x"`` or ``"-x,y"`` (default:
        found from the data, :class:`~pendulum_id.live.phyphox.AxisFinder`).
    """

    def __init__(self, make_config: Callable[[float], AnalysisConfig], *,
                 protocol: str = "api", escaped: bool = False, rate: float | None = None,
                 calibration: dict | None = None, angle_out: str | None = None,
                 raw_out: str | None = None, batch: float | str = 0.0,
                 flush_interval: float = 0.0, max_sources: int = MAX_SOURCES,
                 clock: Callable[[], float] = time.monotonic,
                 decoder: PhyphoxDecoder | None = None, axes: str | None = None) -> None:
        if protocol not in ("api", "text", "phyphox"):
            raise ParameterError(f"protocol must be 'api', 'text' or 'phyphox', got {protocol!r}")
        if (protocol == "phyphox") != (decoder is not None):
            raise ParameterError("the phyphox protocol takes its decoder (and only it)")
        if not 0.0 <= flush_interval <= 1.0:
            raise ParameterError(f"flush interval must be in [0, 1] s, got {flush_interval!r}")
        if batch != "auto":
            try:
                batch = check_nonnegative("batch", batch)
            except ParameterError:
                raise ParameterError(f"batch must be a number >= 0 or 'auto', "
                                     f"got {batch!r}") from None
        self.max_sources = check_int("max_sources", max_sources)
        self.refused: dict[str, int] = {}       # source -> blocks refused (the first 100)
        self.refused_blocks = 0
        self.refused_why: str | None = None
        self.make_config = make_config
        self.protocol = protocol
        self.rate = rate
        self.decoder = (decoder if decoder is not None
                        else Decoder(escaped=escaped, nominal_rate=rate or NOMINAL_RATE)
                        if protocol == "api" else TextDecoder())
        self.kind = decoder.kind if decoder is not None else "specific_force"
        self.axes = axes
        if decoder is not None:
            AxisFinder(self.kind, axes)     # a bad --axes fails before any file is opened
        self.cal = calibration or default_calibration()
        self.angle_out, self.raw_out = angle_out, raw_out
        self.batch = batch
        self.flush_interval = flush_interval
        self.clock = clock
        self.on_update: list[Callable[[str, np.ndarray, dict], Any]] = []
        self.on_settled: list[Callable[[str, np.ndarray], Any]] = []
        self.callback_errors = 0
        self.callback_error: str | None = None
        self.tracks: dict[str, _Track] = {}
        self._waiting: dict[str, _Track] = {}    # tracks with samples not yet analysed
        self._dirty: dict[str, _Track] = {}      # tracks with unflushed output
        self.reconnects = 0
        self.drops = 0
        self.started = clock()
        self.finished = False
        self.lost_message: str | None = None
        self._last_flush = self.started
        _warm_up(make_config(rate or NOMINAL_RATE), self.kind)
        self._first_files: dict[str, IO[str]] = {}
        if angle_out:
            self._first_files["angle"] = _open_out(angle_out, ANGLE_HEADER)
        if raw_out:
            try:
                self._first_files["raw"] = _open_out(raw_out, self._raw_header)
            except InputError:
                self._close_first_files()
                raise

    # -- bytes in ----------------------------------------------------------------------------
    def feed_bytes(self, data: bytes, now: float | None = None) -> int:
        """Decode ``data``, analyse the samples that are due, write and notify.

        Returns the number of angle rows produced.
        """
        now = self.clock() if now is None else now
        blocks = self.decoder.feed(data) if data else []
        return self._take(blocks, now)

    def tick(self, now: float | None = None) -> int:
        """Housekeeping without new bytes: analyse batches that waited long enough, flush
        files that are due. The run loop calls it after every read."""
        now = self.clock() if now is None else now
        return self._take([], now)

    def _take(self, blocks: list[Block], now: float) -> int:
        waiting = self._waiting
        for b in blocks:
            tr = self.tracks.get(b.source) or self._track(b.source)
            if tr is None:                  # refused: beyond the cap, or no file for it
                continue
            if not tr.pending:
                tr.pending_since = now
                waiting[b.source] = tr
            tr.pending.append(b)
        produced: list[tuple[_Track, np.ndarray]] = []
        for tr in list(waiting.values()):
            if self._due(tr, now):
                rows = self._analyse(tr, now)
                if len(rows):
                    produced.append((tr, rows))
        if self.flush_interval == 0.0 or now - self._last_flush >= self.flush_interval:
            self.flush(now)
        for tr, rows in produced:
            self._notify(tr, rows)
        return sum(len(r) for _, r in produced)

    def _due(self, tr: _Track, now: float) -> bool:
        batch = self.batch_s
        if batch <= 0.0 or self.decoder.ended(tr.source):
            return True
        span = tr.pending[-1].t[-1] - tr.pending[0].t[0]
        return span >= batch or now - tr.pending_since >= batch

    @property
    def batch_s(self) -> float:
        """The batch in use (s): the fixed one, or the automatic one for the sources seen."""
        if self.batch == "auto":
            return min(AUTO_BATCH_MAX, AUTO_BATCH_PER_SOURCE * max(len(self.tracks), 1))
        return float(self.batch)

    def _track(self, source: str) -> _Track | None:
        """The track of ``source``, opened on its first block; None when it is refused
        (more sources than ``max_sources``, or its files cannot be opened): the session goes
        on with the others and counts what it refused."""
        tr = self.tracks.get(source)
        if tr is not None:
            return tr
        if len(self.tracks) >= self.max_sources:
            return self._refuse(source, f"more than {self.max_sources} sources (--max-sources)")
        tr = _Track(source, len(self.tracks))
        try:
            if self.angle_out:
                tr.angle_path = _derived_path(self.angle_out, tr.index, source)
                tr.angle_fh = (self._first_files.pop("angle") if tr.index == 0
                               else _open_out(tr.angle_path, ANGLE_HEADER))
            if self.raw_out:
                tr.raw_path = _derived_path(self.raw_out, tr.index, source)
                tr.raw_fh = (self._first_files.pop("raw") if tr.index == 0
                             else _open_out(tr.raw_path, self._raw_header))
        except (InputError, OSError) as exc:
            for fh, path in ((tr.angle_fh, tr.angle_path), (tr.raw_fh, tr.raw_path)):
                if fh is not None:
                    fh.close()
                    with contextlib.suppress(OSError):
                        os.unlink(path)
            return self._refuse(source, f"cannot open its files ({exc})")
        self.tracks[source] = tr
        return tr

    def _refuse(self, source: str, why: str) -> None:
        self.refused_blocks += 1
        if source in self.refused or len(self.refused) < 100:
            self.refused[source] = self.refused.get(source, 0) + 1
        self.refused_why = self.refused_why or why
        return None

    @property
    def _raw_header(self) -> str:
        if self.protocol == "phyphox":          # a phyphox export's header: analyze reads it
            name, unit = _PHONE_COLUMNS[self.kind]
            return ",".join(['"Time (s)"'] + [f'"{name} {c} ({unit})"' for c in "xyz"])
        return "t,x,y" if self.protocol == "api" else "t,a_t,a_n"

    def _analyse(self, tr: _Track, now: float) -> np.ndarray:
        blocks, tr.pending, tr.pending_since = tr.pending, [], None
        self._waiting.pop(tr.source, None)
        if self.protocol == "phyphox":
            return self._analyse_phone(tr, blocks, now)
        if len(blocks) == 1:
            b = blocks[0]
            t, x, y = b.t, b.x, b.y
        else:
            t = np.concatenate([b.t for b in blocks])
            x = np.concatenate([b.x for b in blocks])
            y = np.concatenate([b.y for b in blocks])
        if tr.analyzer is None:
            rate = self.rate or self.decoder.sample_rate(tr.source) or NOMINAL_RATE
            tr.analyzer = make_method(self.make_config(rate), source=f"live:{tr.source}")
        if self.protocol == "api":
            c = self.cal
            a_t = physics.counts_to_acceleration(x, c["t"]["offset"], c["t"]["counts_per_g"],
                                                 c["g"])
            a_n = physics.counts_to_acceleration(y, c["n"]["offset"], c["n"]["counts_per_g"],
                                                 c["g"])
        else:
            a_t, a_n = x, y
        if tr.raw_fh is not None:
            if self.protocol == "api":
                tr.raw_fh.write("".join(f"{ti!r},{xi},{yi}\n" for ti, xi, yi in
                                        zip(t.tolist(), x.tolist(), y.tolist())))
            else:
                tr.raw_fh.write("".join(f"{ti!r},{ai!r},{ni!r}\n" for ti, ai, ni in
                                        zip(t.tolist(), a_t.tolist(), a_n.tolist())))
            self._dirty[tr.source] = tr
        return self._feed_method(tr, t, a_t, a_n, now)

    def _feed_method(self, tr: _Track, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                     now: float) -> np.ndarray:
        tr.samples += len(t)
        tr.last_t = float(t[-1])
        tr.rate_window.append((now, len(t)))
        an = tr.analyzer
        rows = an.feed(t, a_t, a_n).rows
        self._write_rows(tr, rows)
        self._settle(tr)
        if an.whole_run:            # provisional rows, written: let them go (the result's
            an.course.release(len(an.course))   # course is the fit's)
        return rows

    def _analyse_phone(self, tr: _Track, blocks: list[Block], now: float,
                       release: bool = False) -> np.ndarray:
        """A phone's three axes: to the raw file as they come, projected on the tangential
        and radial axes (:class:`~pendulum_id.live.phyphox.AxisFinder`), then analysed."""
        if tr.axes is None:
            tr.axes = AxisFinder(self.kind, self.axes)
        for b in blocks:
            xyz = np.column_stack([b.x, b.y, b.z])
            if tr.raw_fh is not None:
                tr.raw_fh.write("".join(f"{ti!r},{a!r},{c!r},{d!r}\n" for ti, (a, c, d) in
                                        zip(b.t.tolist(), xyz.tolist())))
                self._dirty[tr.source] = tr
            tr.axes.push(b.t, xyz)
        t, a_t, a_n = tr.axes.release() if (release or tr.axes.ready) else (np.empty(0),) * 3
        if not len(t):
            return np.empty((0, 5))
        if tr.analyzer is None:
            rate = self.rate or self.decoder.sample_rate(tr.source) or NOMINAL_RATE
            tr.analyzer = make_method(self.make_config(rate), kind=self.kind,
                                      source=f"live:{tr.source}")
        return self._feed_method(tr, t, a_t, a_n, now)

    def _whole_run(self, tr: _Track) -> None:
        """A method that identifies from the whole run at its end (``Method.whole_run``: the
        free-swing analysis, the improved method's fit) or has shown no row yet is given the
        whole run once more, its axes found from all of it and the sample rate from all its
        steps: its result is that of ``analyze`` of the raw file. The rows already written
        (provisional) stay."""
        if tr.axes is None or tr.analyzer is None:
            return
        if tr.rows_written and not tr.analyzer.whole_run:
            return
        rec = tr.axes.recording(self.decoder.pauses)
        if len(rec) < 3:
            return
        config = self.make_config(self.rate or rec.sample_rate)
        tr.analyzer = make_method(config, kind=self.kind, source=f"live:{tr.source}",
                                  meta=rec.meta)
        tr.analyzer.feed(rec.t, rec.a_t, rec.a_n)
        tr.axes_used = {k: v for k, v in rec.meta.get("axes", {}).items()
                        if k != "explained_variance"}

    def _write_rows(self, tr: _Track, rows: np.ndarray) -> None:
        if not len(rows):
            return
        tr.rows_written += len(rows)
        tr.last_mode = int(rows[-1, 4])
        if tr.angle_fh is not None:
            tr.angle_fh.write(format_angle_rows(rows))
            self._dirty[tr.source] = tr

    def _settle(self, tr: _Track) -> None:
        """The rows of ``tr``'s course that settled (:meth:`Method.settled_rows`), after the
        last ones (a method made again for the whole run gives its rows from the start): to
        the settled file, opened at the first (a file that cannot be written is given up with
        a note in the JSON, the session goes on), and to :attr:`on_settled`."""
        an = tr.analyzer
        course = an.settled_rows() if an is not None else None
        if course is None or not len(course):
            return
        rows = course.rows
        rows = rows[rows[:, 0] > tr.settled_t]
        if not len(rows):
            return
        tr.settled_t = float(rows[-1, 0])
        tr.rows_settled += len(rows)
        if tr.angle_path and tr.settled_fh is None and tr.settled_error is None:
            tr.settled_path = settled_angle_path(tr.angle_path)
            try:
                tr.settled_fh = _open_out(tr.settled_path, ANGLE_HEADER)
            except InputError as exc:
                tr.settled_error, tr.settled_path = str(exc), None
        if tr.settled_fh is not None:
            try:
                tr.settled_fh.write(format_angle_rows(rows))
                self._dirty[tr.source] = tr
            except OSError as exc:
                tr.settled_error = f"{tr.settled_path}: cannot write: {exc.strerror or exc}"
                tr.settled_fh.close()
                tr.settled_fh = None
        for cb in list(self.on_settled):
            try:
                cb(tr.source, rows)
            except Exception:               # noqa: BLE001 - a viewer must not stop the link
                self.callback_errors += 1
                if self.callback_error is None:
                    self.callback_error = traceback.format_exc(limit=5)

    def flush(self, now: float | None = None) -> None:
        """Flush every file with unflushed rows or samples."""
        self._last_flush = self.clock() if now is None else now
        dirty, self._dirty = self._dirty, {}
        for tr in dirty.values():
            for fh in (tr.angle_fh, tr.raw_fh, tr.settled_fh):
                if fh is not None and not fh.closed:
                    fh.flush()

    def _notify(self, tr: _Track, rows: np.ndarray) -> None:
        if not self.on_update:
            return
        status = self.status(tr.source)
        for cb in list(self.on_update):
            try:
                cb(tr.source, rows, status)
            except Exception:               # noqa: BLE001 - a viewer must not stop the link
                self.callback_errors += 1
                if self.callback_error is None:
                    self.callback_error = traceback.format_exc(limit=5)

    # -- the link ------------------------------------------------------------------------------
    def link_dropped(self) -> None:
        """The link failed: the partial frame in the decoder is dropped; analysers stay."""
        self.drops += 1
        self.decoder.reset_link()

    def link_reopened(self) -> None:
        """The link was reopened: tell the decoder (a partial frame is dropped)."""
        self.reconnects += 1

    @property
    def ended(self) -> bool:
        """Every source seen has sent its end of stream."""
        return self.decoder.all_ended and not self._waiting

    # -- status ---------------------------------------------------------------------------------
    def link_stats(self) -> dict:
        """The JSON's ``link``: frames, samples, bad_checksum, lost_frames, resyncs,
        reconnects, then the decoder's other counters."""
        d = self.decoder.stats().to_dict()
        d["reconnects"] = self.reconnects
        d["drops"] = self.drops
        return {**{k: d.pop(k) for k in LINK_KEYS}, **d}

    def status(self, source: str | None = None) -> dict:
        """The state of ``source`` (default: the first source), see the module docstring."""
        if source is None:
            if not self.tracks:
                return {"source": None, "samples": 0, "frames": 0, "lost_frames": 0,
                        "bad_checksum": self.decoder.bad_checksum, "ended": False}
            source = next(iter(self.tracks))
        tr = self.tracks[source]
        ss = self.decoder.source_stat(source)
        now = self.clock()
        while tr.rate_window and tr.rate_window[0][0] < now - RATE_WINDOW:
            tr.rate_window.popleft()
        span = min(RATE_WINDOW, max(now - self.started, 1e-9))
        d: dict[str, Any] = {
            "source": source, "t": tr.last_t, "samples": tr.samples,
            "samples_per_s": sum(n for _, n in tr.rate_window) / span,
            "frames": ss.frames if ss else 0, "lost_frames": ss.lost_frames if ss else 0,
            "bad_checksum": self.decoder.bad_checksum, "rows": tr.rows_written,
            "mode": tr.last_mode, "ended": self.decoder.ended(source),
            "amplitude_deg": None, "amplitude_t": None, "period_s": None,
            "omega1_rad_s": None, "delta_per_s": None, "state": None, "released_t": None,
            "stop_t": None, "turning_points": 0,
        }
        an = tr.analyzer
        if an is not None:
            d.update(an.status().to_dict())
        return d

    def status_line(self) -> str:
        """One line: amplitude, T, delta, mode, samples/s, lost and bad frames."""
        if not self.tracks:
            st = self.decoder.stats()
            return (f"live: waiting for samples ({st.bytes} bytes, {st.frames} frames, "
                    f"{st.bad_checksum} bad)")
        s = self.status()
        f = format_value
        line = (f"live {s['source']}  t {f(s['t'], '.2f')} s  amp {f(s['amplitude_deg'], '+.2f')} deg"
                f"  T {f(s['period_s'], '.4f')} s  delta {f(s['delta_per_s'], '+.5f')} 1/s"
                f"  mode {f(s['mode'], 'd')}  {s['samples_per_s']:.0f} S/s"
                f"  lost {s['lost_frames']}  bad {s['bad_checksum']}")
        if self.reconnects:
            line += f"  reconnects {self.reconnects}"
        if len(self.tracks) > 1:
            line += f"  (+{len(self.tracks) - 1} sources)"
        return line

    # -- the end ----------------------------------------------------------------------------------
    def finish(self, reason: str = "end of stream") -> dict:
        """Analyse what is still held back, finish every method, write the rest of the
        rows, close the files; returns the JSON document.

        The top level is the first source's result (docs/design.md §5) with ``link`` (all sources),
        ``live`` (how the run ended) and ``sources`` (per source: address, its link counters,
        its files and, for the others, their results). A source without a swing gets
        ``error`` instead of its result.
        """
        if self.finished:
            raise RuntimeError("finish() called twice")
        self.finished = True
        now = self.clock()
        self._take(self.decoder.flush(), now)
        for tr in self.tracks.values():
            if self.protocol == "phyphox":
                blocks, tr.pending = tr.pending, []
                rows = self._analyse_phone(tr, blocks, now, release=True)
                if len(rows):
                    self._notify(tr, rows)
                self._whole_run(tr)
            elif tr.pending:
                self._analyse(tr, now)
        for tr in self.tracks.values():
            an = tr.analyzer
            if an is None:
                tr.error = "no samples"
                continue
            try:
                tr.result = an.finish()
            except NoSwingError as exc:
                tr.error = str(exc)
            except Exception as exc:        # noqa: BLE001 - a method's bug must not lose
                tr.error = f"analysis failed: {type(exc).__name__}: {exc}"   # the run's JSON
                tr.failure = traceback.format_exc()
            rest = an.course.since(tr.rows_written)
            self._write_rows(tr, rest)
            if len(rest):
                self._notify(tr, rest)
            self._settle(tr)
        self.flush(now)
        self.close()
        for tr in self.tracks.values():
            # a method that identifies from the whole run: its final course beside the rows
            # as they were written (written whole, atomically: the running file is kept)
            if tr.result is not None and tr.angle_path and tr.analyzer is not None \
                    and tr.analyzer.whole_run:
                tr.final_path = final_angle_path(tr.angle_path)
                try:
                    write_angle_csv(tr.result.course, tr.final_path)
                except OSError as exc:
                    tr.error = f"{tr.final_path}: cannot write: {exc.strerror or exc}"
                    tr.final_path = None
        per_source = self.decoder.source_stats()
        sources = []
        for tr in self.tracks.values():
            ss = per_source.get(tr.source)
            entry: dict[str, Any] = {"address": tr.source,
                                     "link": ss.to_dict() if ss is not None else None,
                                     "angle_out": tr.angle_path,
                                     "angle_final_out": tr.final_path,
                                     "angle_settled_out": tr.settled_path,
                                     "raw_out": tr.raw_path, "rows": tr.rows_written,
                                     "rows_settled": tr.rows_settled}
            if tr.index > 0:
                entry["result"] = tr.result.to_dict() if tr.result is not None else None
            if tr.error:
                entry["error"] = tr.error
            if tr.settled_error:
                entry["settled_error"] = tr.settled_error
            if tr.axes is not None:
                entry["axes"] = tr.axes_used or tr.axes.info
            sources.append(entry)
        first = next(iter(self.tracks.values()), None)
        doc: dict[str, Any] = {}
        if first is not None and first.result is not None:
            doc.update(first.result.to_dict())
        elif first is not None:
            doc["error"] = first.error
        else:
            doc["error"] = "no samples received"
        doc["source_address"] = first.source if first is not None else None
        doc["link"] = self.link_stats()
        doc["live"] = {"ended": reason, "wall_s": now - self.started,
                       "protocol": self.protocol, "batch": self.batch, "batch_s": self.batch_s,
                       "callback_errors": self.callback_errors}
        doc["sources"] = sources
        if self.refused_blocks:
            doc["refused_sources"] = {"count": len(self.refused), "blocks": self.refused_blocks,
                                      "why": self.refused_why,
                                      "addresses": sorted(self.refused)[:20]}
            doc.setdefault("warnings", [])
            doc["warnings"] = list(doc["warnings"]) + [
                f"{len(self.refused)} source(s) refused ({self.refused_blocks} blocks): "
                f"{self.refused_why}"]
        return doc

    @property
    def error(self) -> str | None:
        """Why the first source has no result (None if it has one)."""
        first = next(iter(self.tracks.values()), None)
        if first is None:
            return "no samples received"
        return first.error

    @property
    def result(self):
        """The first source's Result after :meth:`finish` (None without a swing)."""
        first = next(iter(self.tracks.values()), None)
        return None if first is None else first.result

    def _close_first_files(self) -> None:
        for fh in self._first_files.values():
            fh.close()
        self._first_files.clear()

    def discard(self) -> None:
        """Close and delete the output files (the link never opened)."""
        paths = [p for p in (self.angle_out, self.raw_out) if p]
        paths += [p for tr in self.tracks.values()
                  for p in (tr.angle_path, tr.raw_path, tr.settled_path) if p]
        self.close()
        for p in dict.fromkeys(paths):
            try:
                os.unlink(p)
            except OSError:
                pass

    def close(self) -> None:
        """Close every file (also those of sources that never came)."""
        self._close_first_files()
        for tr in self.tracks.values():
            for fh in (tr.angle_fh, tr.raw_fh, tr.settled_fh):
                if fh is not None and not fh.closed:
                    fh.close()


_WARM: set[tuple[str, str]] = set()


def _warm_up(config: AnalysisConfig, kind: str = "specific_force") -> None:
    """Run a throwaway method over a few samples once per process, method and kind: the
    first call pays for lazy imports (the improved method's modules), which must not land on
    the first frames."""
    if (config.method, kind) in _WARM:
        return
    n = 4 * max(config.decimation, 1)
    t = np.arange(n) / config.sample_rate
    make_method(config, kind=kind).feed(t, np.zeros(n), np.full(n, config.g))
    _WARM.add((config.method, kind))


#: A phone's raw file: the column names of a phyphox export per kind, and their unit.
_PHONE_COLUMNS = {"linear_acceleration": ("Linear Acceleration", "m/s^2"),
                  "specific_force": ("Acceleration", "m/s^2"),
                  "angular_rate": ("Gyroscope", "rad/s")}


def format_value(x: float | int | None, spec: str) -> str:
    """``x`` formatted with ``spec``; "-" for None, NaN and inf."""
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


# ----------------------------------------------------------------------------- the loop

def run_session(session: LiveSession, link: Link, *, duration: float | None = None,
                stop: threading.Event | None = None, on_tick: Callable[[], Any] | None = None,
                poll: float = POLL, clock: Callable[[], float] = time.monotonic) -> str:
    """Read ``link`` into ``session`` until the stream ends; returns why it stopped.

    The link must be open. A dropped link is reopened with backoff until its
    ``reconnect_timeout`` (or the end of ``duration``); the session's analysers carry on.

    Returns
    -------
    str
        ``"end of stream"``, ``"duration"``, ``"stopped"`` (``stop`` was set) or
        ``"link lost"`` (then ``session.lost_message`` says why).
    """
    end = None if duration is None else clock() + duration
    session.lost_message = None
    while True:
        if stop is not None and stop.is_set():
            return "stopped"
        now = clock()
        if end is not None and now >= end:
            return "duration"
        timeout = poll if end is None else max(0.0, min(poll, end - now))
        try:
            data = link.read(timeout)
        except LinkDropped:
            session.link_dropped()
            deadline = now + link.reconnect_timeout
            if end is not None:
                deadline = min(deadline, end)
            try:
                link.reconnect(deadline)
            except LinkLost as exc:
                if stop is not None and stop.is_set():
                    return "stopped"
                if end is not None and clock() >= end:
                    return "duration"
                session.lost_message = str(exc)
                return "link lost"
            session.link_reopened()
            continue
        if data:
            session.feed_bytes(data)
        else:
            session.tick()
        if on_tick is not None:
            on_tick()
        if session.ended:
            return "end of stream"
