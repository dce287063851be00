"""A phone running phyphox as the live sensor: its remote access over HTTP/JSON.

    pendulum-id live --phyphox http://192.168.0.42:8080 --radius 0.26 --json out.json

phyphox serves an experiment's data buffers on the local network when "remote access" is
on. The interface is documented in the phyphox wiki, "Remote-interface communication"
(https://phyphox.org/wiki/index.php/Remote-interface_communication); what is used here:

``/config``
    The experiment: ``crc32``, ``title``, ``buffers`` [{name, size}], ``inputs``
    [{source, outputs: [{x: buffer}, {y: ...}, {z: ...}, {abs: ...}, {t: ...}]}] with a
    sensor name as ``source`` ("linear_acceleration", "accelerometer", "gyroscope", ...),
    ``export``.
``/get?accX=40.1|acc_time&...&acc_time=40.1``
    ``{"buffer": {NAME: {"size", "updateMode", "buffer": [...]}}, "status": {"session",
    "measuring", "timedRun", "countDown"}}``. ``NAME=full`` asks for the whole buffer,
    ``NAME=V|REF`` for the values at the indices where buffer REF holds more than V (phyphox
    moves V up by 1e-7 of itself, since it prints 8 significant digits, so the last value
    read is not sent again); a buffer the experiment lacks is left out of the answer, a NaN
    comes as ``null``.
``/control?cmd=start|stop|clear``
    ``{"result": true}``.
``/time``
    [{event: START|PAUSE, experimentTime, systemTime}].

:class:`PhyphoxLink` polls ``/get`` the way phyphox's own web page does: one request at a
time, the next 30 ms after an answer while the phone measures (250 ms while it does not),
each asking for the samples after the last time received. It has the interface of
:class:`~pendulum_id.live.link.Link` (``open``, ``read``, ``reconnect``, ``close``), so
:func:`~pendulum_id.live.session.run_session` drives it like the XBee link: a failed request
is a dropped link, reopened with backoff, and since the phone keeps its buffers the client
continues from its last time, nothing lost or doubled. :class:`PhyphoxDecoder` is the
session's decoder for it: an answer's bytes -> a :class:`~pendulum_id.live.protocol.Block`
of (t, x, y, z), with the counts of the JSON's ``link`` (answers, points, NaN points, bad
answers, gaps). The run ends when the phone stops measuring and the last points are read,
or when its buffers start again (its data cleared, the experiment reloaded).

The sensor decides the kind (docs/design.md §2): "linear_acceleration" (phyphox
"Acceleration (without g)") is linear acceleration, "accelerometer" ("Acceleration with g")
specific force, "gyroscope" an angular rate; the tangential and radial axes are found as
for a phone export (:func:`pendulum_id.io.kinds.apply_kind`).
"""

from __future__ import annotations

import http.client
import json
import math
import socket
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pendulum_id.core.errors import InputError
from pendulum_id.core.recording import Recording
from pendulum_id.io.kinds import apply_kind, orient_normal, parse_axes
from pendulum_id.live.link import LinkDropped, LinkError, LinkLost, open_with_backoff
from pendulum_id.live.protocol import Block, DecoderStats, SourceStats

__all__ = ["SENSOR_KINDS", "BufferChoice", "choose_buffers", "PhyphoxDecoder", "PhyphoxLink",
           "AxisFinder"]

#: phyphox sensor (``/config`` input ``source``) -> the kind of data it gives, in the order
#: one is chosen when the experiment has several.
SENSOR_KINDS = {"linear_acceleration": "linear_acceleration",
                "accelerometer": "specific_force", "gyroscope": "angular_rate"}
#: The source label of the phone's samples (one source).
SOURCE = "phyphox"
#: Wait between an answer and the next request (s) while the phone measures, and while it
#: does not (the pace of phyphox's own web interface).
POLL_MEASURING = 0.03
POLL_IDLE = 0.25
#: One HTTP request may take this long (s) before it counts as a dropped link.
REQUEST_TIMEOUT = 5.0
#: A step between samples longer than this many median steps is a gap.
GAP_FACTOR = 5.0
#: Samples (s of sensor time) held back to find the axes from the data (no ``--axes``).
AXES_SETTLE_S = 5.0
#: Answers that could not be used: the first few messages are kept for the JSON.
KEEP_MESSAGES = 5


def _cut(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[:n - 3] + "..."


@dataclass(frozen=True)
class BufferChoice:
    """The buffers read from the phone: time, x, y, z, and what they hold."""

    sensor: str
    kind: str
    time: str
    x: str
    y: str
    z: str

    @property
    def names(self) -> tuple[str, str, str, str]:
        """time, x, y, z buffer names."""
        return (self.time, self.x, self.y, self.z)


def choose_buffers(config: dict, names: str | None = None, where: str = "/config"
                   ) -> BufferChoice:
    """The buffers of a phyphox ``/config`` document to read.

    Parameters
    ----------
    config : dict
        The parsed ``/config`` answer.
    names : str, optional
        ``"TIME,X,Y,Z"`` buffer names (``--phyphox-buffers``); their sensor is the input that
        outputs them. Default: the first of :data:`SENSOR_KINDS` the experiment has.
    where : str
        Names the document in messages.

    Raises
    ------
    InputError
        No usable sensor input, or a named buffer that no sensor input outputs.
    """
    inputs = config.get("inputs") if isinstance(config, dict) else None
    if not isinstance(inputs, list):
        raise InputError(f"{where}: no 'inputs' list: not a phyphox experiment configuration")
    found: dict[str, dict[str, str]] = {}
    for entry in inputs:
        if not isinstance(entry, dict) or not isinstance(entry.get("outputs"), list):
            continue
        outs: dict[str, str] = {}
        for o in entry["outputs"]:
            if isinstance(o, dict):
                outs.update({str(k): str(v) for k, v in o.items()})
        found.setdefault(str(entry.get("source")), outs)
    if names is not None:
        want = [n.strip() for n in names.split(",")]
        if len(want) != 4 or not all(want):
            raise InputError(f"--phyphox-buffers: give four buffer names TIME,X,Y,Z, got "
                             f"{_cut(names)!r}")
        for sensor, outs in found.items():
            if sensor in SENSOR_KINDS and [outs.get(c) for c in "txyz"] == want:
                return BufferChoice(sensor, SENSOR_KINDS[sensor], *want)
        offered = "; ".join(f"{s}: {','.join(str(o.get(c)) for c in 'txyz')}"
                            for s, o in found.items() if s in SENSOR_KINDS) or "none"
        raise InputError(f"--phyphox-buffers {_cut(names)}: not the t,x,y,z outputs of an "
                         f"accelerometer or gyroscope in {where} (offered: {_cut(offered, 120)})")
    for sensor, kind in SENSOR_KINDS.items():
        outs = found.get(sensor)
        if outs and all(outs.get(c) for c in "txyz"):
            return BufferChoice(sensor, kind, outs["t"], outs["x"], outs["y"], outs["z"])
    have = ", ".join(sorted(found)) or "none"
    raise InputError(f"{where}: the experiment has no accelerometer or gyroscope input with "
                     f"t, x, y, z outputs (its inputs: {_cut(have)}); in phyphox open "
                     "'Acceleration (without g)', 'Acceleration with g' or 'Gyroscope'")


# ----------------------------------------------------------------------------- the decoder

class PhyphoxDecoder:
    """The bytes of ``/get`` answers -> :class:`~pendulum_id.live.protocol.Block` s (t, x, y,
    z in SI units), with the counts of a decoder (the session's ``decoder``).

    An answer that is not JSON, or lacks a buffer, is counted (``bad_answers``, shown as
    ``bad`` in the status line) and skipped; the session goes on. A point with a NaN
    (``null``) in any of the four buffers is dropped and counted (``nan_points``), one not
    newer than the last accepted time too (``duplicate_samples``). A step between samples
    longer than :data:`GAP_FACTOR` median steps is counted in ``gaps`` (``gap_s`` in all).
    The stream ends when the phone is seen not measuring after it has sent samples and an
    answer brings nothing new, or when its buffers start again (``ended_why``): a new
    ``status.session``, or a full answer to a request from a time (phyphox's forced update
    after its data were cleared).
    """

    def __init__(self, choice: BufferChoice, url: str = "phyphox") -> None:
        self.choice = choice
        self.kind = choice.kind
        self.url = url
        self.answers = 0
        self.bytes = 0
        self.samples = 0
        self.nan_points = 0
        self.duplicate_samples = 0
        self.bad_answers = 0
        self.messages: list[str] = []
        self.gaps = 0
        self.gap_s = 0.0
        self.session_id: str | None = None
        self.session_changes = 0
        self.measuring: bool | None = None
        self.eos = False
        self.ended_why: str | None = None
        self.pauses: list[float] | None = None      # from /time at the end (None: unknown)
        self.first_t: float | None = None
        self.last_t: float | None = None
        self._steps: list[float] = []

    @property
    def threshold(self) -> float | None:
        """The time the next ``/get`` asks beyond (None: the whole buffers)."""
        return self.last_t

    def _bad(self, why: str) -> list[Block]:
        self.bad_answers += 1
        if len(self.messages) < KEEP_MESSAGES:
            self.messages.append(f"{self.url}/get: {why}")
        return []

    def feed(self, chunk: bytes) -> list[Block]:
        """One ``/get`` answer's body; returns the block of its new samples (or none)."""
        if not chunk:
            return []
        self.answers += 1
        self.bytes += len(chunk)
        try:
            doc = json.loads(chunk)
        except (ValueError, UnicodeDecodeError) as exc:
            return self._bad(f"answer is not JSON ({_cut(str(exc))})")
        if not isinstance(doc, dict) or not isinstance(doc.get("buffer"), dict):
            return self._bad("answer has no 'buffer' object")
        if self.eos:
            return []
        status = doc.get("status")
        if isinstance(status, dict):
            session = status.get("session")
            if self.session_id is not None and session != self.session_id:
                self.session_changes += 1   # phyphox restarted its server or experiment
                return self._restarted("the phone's session changed (the experiment was "
                                       "reloaded)")
            self.session_id = session
            if isinstance(status.get("measuring"), bool):
                self.measuring = status["measuring"]
        entry = doc["buffer"].get(self.choice.time)
        if (self.last_t is not None and isinstance(entry, dict)
                and entry.get("updateMode") == "full"):
            # asked from a time, answered in full: phyphox's forced update after its data
            # were cleared; its times start again
            return self._restarted("the phone's data were cleared")
        cols = []
        for name in self.choice.names:
            entry = doc["buffer"].get(name)
            values = entry.get("buffer") if isinstance(entry, dict) else None
            if not isinstance(values, list):
                return self._bad(f"answer lacks the buffer {name!r}")
            cols.append(values)
        n = min(len(c) for c in cols)
        try:
            v = np.array([c[:n] for c in cols], dtype=float).reshape(4, n)
        except (TypeError, ValueError):
            return self._bad("a buffer holds something other than numbers")
        if n == 0:
            if self.measuring is False and self.samples:
                self.eos = True
            return []
        ok = np.isfinite(v).all(axis=0)
        self.nan_points += int((~ok).sum())
        v = v[:, ok]
        if v.shape[1]:
            t = v[0]
            last = -math.inf if self.last_t is None else self.last_t
            # strictly increasing after the last accepted time
            keep = t > np.maximum.accumulate(np.concatenate([[last], t[:-1]]))
            self.duplicate_samples += int((~keep).sum())
            v = v[:, keep]
        if not v.shape[1]:
            return []
        t = v[0]
        self._count_gaps(t)
        if self.first_t is None:
            self.first_t = float(t[0])
        self.last_t = float(t[-1])
        self.samples += len(t)
        return [Block(SOURCE, t, v[1], v[2], z=v[3])]

    def _restarted(self, why: str) -> list[Block]:
        """The phone's buffers started again: the run ends with what it had (the new data
        are another run, with times that start again)."""
        self.eos = True
        self.ended_why = why
        return []

    def _count_gaps(self, t: np.ndarray) -> None:
        steps = np.diff(t if self.last_t is None else np.concatenate([[self.last_t], t]))
        if len(self._steps) < 200:
            self._steps.extend(steps.tolist()[:200])
        if not len(steps) or len(self._steps) < 10:
            return
        long = steps[steps > GAP_FACTOR * float(np.median(self._steps))]
        self.gaps += len(long)
        self.gap_s += float(long.sum())

    # -- the decoder interface of the live session ---------------------------------------------
    def flush(self) -> list[Block]:
        """Nothing is held back."""
        return []

    def reset_link(self) -> None:
        """A dropped request carries no partial sample."""

    def ended(self, source: str) -> bool:
        """Whether the phone's measurement ended after its last samples were read."""
        return self.eos

    @property
    def all_ended(self) -> bool:
        """See :meth:`ended`."""
        return self.eos

    @property
    def bad_checksum(self) -> int:
        """Answers that could not be used (the status line's ``bad``)."""
        return self.bad_answers

    def source_stats(self) -> dict[str, SourceStats]:
        """The counts of the phone (one source)."""
        if not self.samples and not self.eos:
            return {}
        return {SOURCE: SourceStats(frames=self.answers, samples=self.samples,
                                    duplicate_samples=self.duplicate_samples, eos=self.eos,
                                    first_t=self.first_t, last_t=self.last_t)}

    def source_stat(self, source: str) -> SourceStats | None:
        """The counts of ``source``, None if it was never seen."""
        return self.source_stats().get(source)

    def sample_rate(self, source: str) -> float | None:
        """The rate (Hz) from the median step of the first samples, None before ten."""
        if len(self._steps) < 10:
            return None
        return 1.0 / float(np.median(self._steps))

    def stats(self) -> DecoderStats:
        """The counts so far; ``frames`` are the answers, ``bad_frames`` the bad ones."""
        return DecoderStats(
            frames=self.answers, samples=self.samples, bad_checksum=0, lost_frames=0,
            resyncs=0, bad_length=0, bad_frames=self.bad_answers, other_frames=0,
            stale_frames=0, duplicate_samples=self.duplicate_samples, implausible_frames=0,
            truncated=0, skipped_bytes=0, bytes=self.bytes,
            extra={"answers": self.answers, "points": self.samples + self.nan_points
                   + self.duplicate_samples, "nan_points": self.nan_points,
                   "bad_answers": self.bad_answers, "bad_answer_messages": list(self.messages),
                   "gaps": self.gaps, "gap_s": self.gap_s,
                   "session_changes": self.session_changes, "ended_why": self.ended_why,
                   "pauses": self.pauses,
                   "sensor": self.choice.sensor, "kind": self.kind,
                   "buffers": list(self.choice.names)})


# ----------------------------------------------------------------------------- the axes

class AxisFinder:
    """The phone's three axes -> (a_t, a_n) (or the rate in a_t), as for a phone export.

    The first :data:`AXES_SETTLE_S` s of samples are held back and the axes found from them
    by :func:`~pendulum_id.io.kinds.apply_kind` (principal components, or ``axes`` such as
    ``"x"`` or ``"-x,y"``) and :func:`~pendulum_id.io.kinds.orient_normal`, then kept. Every
    sample is kept too, so :meth:`recording` gives the whole run with the axes found from
    all of it, exactly as ``analyze`` reads a phone export.
    """

    def __init__(self, kind: str, axes: str | None = None,
                 settle_s: float = AXES_SETTLE_S) -> None:
        self.kind = kind
        self.axes = axes
        self.settle_s = settle_s
        self.tangential: np.ndarray | None = None
        self.radial: np.ndarray | None = None
        self.info: dict | None = None
        self._t: list[np.ndarray] = []
        self._xyz: list[np.ndarray] = []
        self._held = 0                  # chunks at the end of _t not yet projected
        if axes is not None:
            parse_axes(axes)            # a bad spec fails here, before any sample

    def _fix(self, t: np.ndarray, xyz: np.ndarray) -> None:
        rec = self._recording(t, xyz)
        meta = rec.meta["axes"]
        self.tangential = np.asarray(meta["tangential"], float)
        self.radial = (np.asarray(meta["radial"], float) if "radial" in meta else None)
        if rec.meta.get("normal_inverted") and self.radial is not None:
            self.radial = -self.radial
        self.info = {k: v for k, v in meta.items() if k != "explained_variance"}

    def _recording(self, t: np.ndarray, xyz: np.ndarray) -> Recording:
        step = np.diff(t)
        rate = 1.0 / float(np.median(step)) if len(step) and np.median(step) > 0 else 1.0
        meta = {"source": SOURCE, "format": "phyphox", "kind": self.kind,
                "kind_source": "phyphox /config", "xyz": xyz, "axis_names": ["x", "y", "z"],
                "pauses": []}
        rec = apply_kind(Recording(t, xyz[:, 0], xyz[:, 1], rate, meta), axes=self.axes)
        return orient_normal(rec)

    def push(self, t: np.ndarray, xyz: np.ndarray) -> None:
        """Take samples (:meth:`release` projects them once the axes are known)."""
        self._t.append(t)
        self._xyz.append(xyz)
        self._held += 1
        if self.tangential is None and float(self._t[-1][-1] - self._t[0][0]) >= self.settle_s:
            self._fix(np.concatenate(self._t), np.concatenate(self._xyz))

    @property
    def ready(self) -> bool:
        """Whether the axes are known."""
        return self.tangential is not None

    def release(self) -> tuple[np.ndarray, ...]:
        """Project whatever is held back (at the end: axes from what there is)."""
        if not self._held:
            return np.empty(0), np.empty(0), np.empty(0)
        if self.tangential is None:     # the end, before AXES_SETTLE_S: what there is
            all_t = np.concatenate(self._t)
            if len(all_t) < 3:
                return np.empty(0), np.empty(0), np.empty(0)
            self._fix(all_t, np.concatenate(self._xyz))
        t = np.concatenate(self._t[-self._held:])       # the held chunks only
        xyz = np.concatenate(self._xyz[-self._held:])
        self._held = 0
        a_n = xyz @ self.radial if self.radial is not None else np.zeros(len(t))
        return t, xyz @ self.tangential, a_n

    def recording(self, pauses: list[float] | None = None) -> Recording:
        """Every sample so far, the axes found from all of them (as ``analyze`` would), with
        the run boundaries ``pauses`` (s)."""
        rec = self._recording(np.concatenate(self._t), np.concatenate(self._xyz))
        rec.meta["pauses"] = list(pauses or [])
        return rec


# ----------------------------------------------------------------------------- the link

def _query(params: dict[str, str]) -> str:
    # phyphox's own page sends the '|' unescaped; quote the rest
    return "&".join(f"{urllib.parse.quote(k)}={urllib.parse.quote(v, safe='|')}"
                    for k, v in params.items())


def get_query(choice: BufferChoice, threshold: float | None) -> str:
    """The ``/get`` query for the samples after ``threshold`` (None: the whole buffers):
    the time buffer against itself, the axes against the time buffer."""
    if threshold is None:
        return _query({n: "full" for n in choice.names})
    v = repr(float(threshold))
    return _query({choice.time: v, **{n: f"{v}|{choice.time}" for n in choice.names[1:]}})


class PhyphoxLink:
    """The phone's remote access, polled; the interface of :class:`~pendulum_id.live.link.Link`.

    Parameters
    ----------
    url : str
        ``http://HOST:PORT`` of the phone (the address phyphox shows under "Allow remote
        access").
    buffers : str, optional
        ``"TIME,X,Y,Z"`` buffer names (default: chosen from ``/config``).
    reconnect_timeout : float
        How long (s) :meth:`open` and :meth:`reconnect` keep trying.
    start : bool
        Send ``/control?cmd=start`` after opening when the phone is not measuring.
    on_wait : callable, optional
        ``on_wait(message)`` before each retry (status display).
    cancel : threading.Event, optional
        Ends the waits of :meth:`open`, :meth:`reconnect` and :meth:`read` at once.
    decoder : PhyphoxDecoder, optional
        Whose ``threshold`` and ``measuring`` the polls follow; made by :meth:`open` from
        the ``/config`` it reads unless given.

    Attributes
    ----------
    choice : BufferChoice
        After :meth:`open`.
    config : dict
        The ``/config`` answer.
    polls, failed_polls, reconnects, attempts : int
        Requests answered, requests failed, reopenings after a drop, failed openings.
    """

    def __init__(self, url: str, *, buffers: str | None = None,
                 reconnect_timeout: float = 30.0, start: bool = False,
                 on_wait: Callable[[str], None] | None = None,
                 cancel: threading.Event | None = None,
                 decoder: PhyphoxDecoder | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        parts = urllib.parse.urlsplit(url if "://" in url else "http://" + url)
        if parts.scheme != "http" or not parts.hostname:
            raise LinkError(f"--phyphox {_cut(url)}: expected http://HOST:PORT (phyphox's "
                            "remote access address)")
        try:
            parts.port
        except ValueError:
            raise LinkError(f"--phyphox {_cut(url)}: bad port") from None
        self.url = f"http://{parts.netloc}"
        self.buffers = buffers
        self.reconnect_timeout = reconnect_timeout
        self.start = start
        self.on_wait = on_wait
        self.cancel = cancel or threading.Event()
        self.decoder = decoder
        self._clock = clock
        self.choice: BufferChoice | None = None
        self.config: dict | None = None
        self.polls = 0
        self.failed_polls = 0
        self.reconnects = 0
        self.attempts = 0
        self.last_error: str | None = None
        self.is_open = False
        self._next_poll = 0.0

    # -- HTTP -----------------------------------------------------------------------------------
    def request(self, path: str, timeout: float = REQUEST_TIMEOUT) -> bytes:
        """The body of ``GET url/path``.

        Raises
        ------
        LinkDropped
            No answer (refused, reset, timed out) or an HTTP error status.
        """
        try:
            with urllib.request.urlopen(self.url + path, timeout=timeout) as resp:
                return resp.read()
        except urllib.error.HTTPError as exc:
            raise LinkDropped(f"HTTP {exc.code} {exc.reason}") from None
        except urllib.error.URLError as exc:
            reason = exc.reason
            raise LinkDropped(getattr(reason, "strerror", None) or str(reason)) from None
        except (http.client.HTTPException, OSError, socket.timeout) as exc:
            raise LinkDropped(str(exc) or type(exc).__name__) from None

    def _json(self, path: str) -> object:
        body = self.request(path)
        try:
            return json.loads(body)
        except (ValueError, UnicodeDecodeError):
            raise InputError(f"{self.url}{path}: the answer is not JSON: not phyphox's remote "
                             f"access ({_cut(body.decode('utf-8', 'replace'))!r})") from None

    # -- opening --------------------------------------------------------------------------------
    def _open_once(self) -> None:
        config = self._json("/config")
        if self.choice is None:
            self.choice = choose_buffers(config, self.buffers, f"{self.url}/config")
            self.config = config
            if self.decoder is None:
                self.decoder = PhyphoxDecoder(self.choice, self.url)
        if self.start:
            status = self._json("/get")
            st = status.get("status") if isinstance(status, dict) else None
            if isinstance(st, dict) and st.get("measuring") is False:
                self._json("/control?cmd=start")
        self.is_open = True

    def open(self, deadline: float | None = None) -> None:
        """Read ``/config`` (choosing the buffers), retrying with backoff until
        ``deadline`` (a ``clock()`` value; default now + ``reconnect_timeout``).

        Raises
        ------
        LinkError
            Still unreachable at the deadline, or cancelled.
        InputError
            The address answers, but not as phyphox does, or offers no usable sensor.
        """
        if deadline is None:
            deadline = self._clock() + self.reconnect_timeout
        open_with_backoff(self, self._open_once, (LinkDropped,), deadline,
                          lambda error: f"{self.url}: no answer from phyphox within "
                                        f"{self.reconnect_timeout:g} s: {error}",
                          self._clock, self.cancel.wait)

    def reconnect(self, deadline: float | None = None) -> None:
        """After a failed poll: wait for the phone again (the buffers stay chosen).

        Raises
        ------
        LinkLost
            Not answering in time.
        """
        self.is_open = False
        if deadline is None:
            deadline = self._clock() + self.reconnect_timeout
        try:
            self.open(deadline)
        except (LinkError, InputError) as exc:
            raise LinkLost(f"link lost and not reopened within {self.reconnect_timeout:g} s: "
                           f"{exc}") from None
        self.reconnects += 1

    # -- reading --------------------------------------------------------------------------------
    def read(self, timeout: float) -> bytes:
        """Wait until the next poll is due (at most ``timeout`` s), then poll ``/get`` for
        the samples after the decoder's last time; returns the answer's body (b"" when the
        poll was not due yet).

        Raises
        ------
        LinkDropped
            The request failed.
        """
        if not self.is_open or self.decoder is None:
            raise LinkDropped("link not open")
        wait = self._next_poll - self._clock()
        if wait > 0:
            if self.cancel.wait(min(wait, max(timeout, 0.0))) or wait > timeout:
                return b""
        try:
            body = self.request("/get?" + get_query(self.decoder.choice, self.decoder.threshold))
        except LinkDropped as exc:
            self.failed_polls += 1
            self.last_error = str(exc)
            raise
        self.polls += 1
        measuring = self.decoder.measuring is not False
        self._next_poll = self._clock() + (POLL_MEASURING if measuring else POLL_IDLE)
        return body

    def fetch_pauses(self, timeout: float = 2.0) -> list[float] | None:
        """The run boundaries from ``/time``: the experiment times of its START and PAUSE
        events within the samples received (a pause and a resume while the link was down,
        say), as a phyphox export's ``time.csv`` gives them; None (and nothing set) when
        the phone does not answer."""
        try:
            events = json.loads(self.request("/time", timeout=timeout))
        except (LinkDropped, ValueError, UnicodeDecodeError):
            return None
        dec = self.decoder
        if not isinstance(events, list) or dec is None or dec.first_t is None:
            return None
        times = []
        for e in events:
            if isinstance(e, dict) and e.get("event") in ("START", "PAUSE"):
                try:
                    times.append(float(e.get("experimentTime")))
                except (TypeError, ValueError):
                    continue
        dec.pauses = sorted({v for v in times if dec.first_t < v < dec.last_t})
        return dec.pauses

    def close(self) -> None:
        """Nothing stays open between requests."""
        self.is_open = False

    def stats(self) -> dict:
        """Polls answered and failed (the JSON's ``link`` adds them)."""
        return {"polls": self.polls, "failed_polls": self.failed_polls, "url": self.url}

    def __enter__(self) -> "PhyphoxLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
