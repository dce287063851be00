"""The hub between a driver (replay, live link) and the browsers: messages in, fan-out.

Pure Python (no web framework), so drivers and tests can use it without Starlette.

A data message is one row of the angle course with the parameters known at that moment::

    {"t": s, "phi_deg": deg, "omega_rad_s": rad/s, "mode": int, "amplitude_deg": deg,
     "period_s": s, "delta_per_s": 1/s, "amplitude_t": s, "omega1_rad_s": rad/s,
     "course_turn_t": s, "course_turn_deg": deg, "course_omega1_rad_s": rad/s,
     "course_delta_per_s": 1/s}

(undefined values are null). ``amplitude_*`` and the moving averages are what the method
measured (the panel); ``course_*`` is the course's own latest turning point and the model it
follows from there (:class:`~pendulum_id.methods.base.Status`): the page marks that point on
the chart and draws the predicted course from it, so both lie on the course it draws, whichever
method made the course (in the paper's mode 2 the course keeps to the frozen Table 1
parameters, not the amplitudes measured since; in mode 1 the rows up to an amplitude's
detection came from the prediction made at the one before, so its mark sits off them by that
prediction's error, eq. 6). All the rows of one block carry the state after the block: the
last row's is its own. Control messages carry an ``"event"`` key: ``hello`` (what is
shown), ``history`` (the recent course for a page that connects late), ``note`` (a line for the
status, e.g. while the improved method fits the recording after the stream), ``course`` (the
end of the final result's course, where it is not the course streamed: it replaces what the
page drew from its first point on, see :func:`final_course`), ``settled`` (rows of the course
given again once they are a period old, from the best identification then: they replace what
the page drew over their times, see :func:`course_points` and
:meth:`Method.settled_rows <pendulum_id.methods.base.Method.settled_rows>`) and ``done`` (the
final result, see :func:`result_summary`). :meth:`Hub.publish` must be called in the event
loop's thread; :meth:`Hub.publish_threadsafe` from any other thread (a serial-link reader, say).

With the improved method the data messages are the provisional course (the smoothed paper
pass the method streams, about one row per 10 samples) and its parameters; ``done`` carries
the improved method's final parameters and their standard errors.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import deque
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

#: Seconds of course kept for pages that connect late.
HISTORY_SECONDS = 20.0
#: A client that falls this many messages behind gets the latest one with the rest as a trail.
MAX_BURST = 8
#: Pending messages kept per client before the oldest are dropped.
MAX_PENDING = 5000


def _num(x: Any, digits: int = 5) -> float | None:
    """A JSON-safe rounded number (None for None, NaN, inf)."""
    if x is None:
        return None
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def analyzer_state(method: Any) -> dict:
    """The parameters a method knows so far (:meth:`Method.status`), rounded for the page:
    the last measured amplitude (and its time), the moving averages of T, omega1, delta, and
    the course's latest turning point with the model it follows."""
    return state_of(method.status().to_dict())


#: The parameters of a method's status that go with every data message.
STATE_KEYS = ("amplitude_deg", "amplitude_t", "period_s", "omega1_rad_s", "delta_per_s",
              "course_turn_t", "course_turn_deg", "course_omega1_rad_s", "course_delta_per_s")


def state_of(status: Mapping[str, Any]) -> dict:
    """The :data:`STATE_KEYS` of a status dict, rounded (6 digits: the model's time and
    angle must evaluate to the course's row within 1e-3 deg over seconds)."""
    return {k: _num(status.get(k), 6) for k in STATE_KEYS}


def course_messages(rows: Any, state: Mapping[str, Any]) -> list[dict]:
    """Data messages from course rows (t, phi rad, omega, epsilon, mode) and the state."""
    rows = np.asarray(getattr(rows, "rows", rows), dtype=float)
    if rows.ndim != 2 or len(rows) == 0:
        return []
    out = []
    for t, phi, om, _eps, mode in rows[:, :5].tolist():
        m = {"t": _num(t, 4), "phi_deg": _num(math.degrees(phi), 3),
             "omega_rad_s": _num(om, 4), "mode": int(mode)}
        m.update(state)
        out.append(m)
    return out


def course_points(rows: Any) -> list[list]:
    """The points of a ``course``, ``history`` or ``settled`` event from course rows (t, phi
    rad, omega, epsilon, mode): [t, phi_deg, mode], rounded as the data messages are."""
    rows = np.asarray(getattr(rows, "rows", rows), dtype=float)
    if rows.ndim != 2 or len(rows) == 0:
        return []
    return [[_num(t, 4), _num(math.degrees(phi), 3), int(mode)]
            for t, phi, mode in rows[:, [0, 1, 4]].tolist()]


def _finite(x: Any) -> float | None:
    """A JSON-safe number, not rounded (None for None, NaN, inf and non-numbers)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    return float(x) if math.isfinite(x) else None


def result_summary(result: Any) -> dict:
    """The final figures of a :class:`~pendulum_id.core.result.Result` for the ``done`` event.

    Always: ``period_s``, ``omega1_rad_s``, ``delta_per_s`` (Table 2 averages),
    ``amplitude_deg`` (the last), ``amplitudes``, ``release_t``, ``stop_t``, ``method``. With
    the improved method also their standard errors (``period_se_s``, ``omega1_se_rad_s``,
    ``delta_se_per_s``), the period model (``T0_s``, ``T0_se_s``, ``L_eq_m``, ``L_eq_se_m``)
    and the damping law (``damping_law``); None where unknown.
    """
    d = result.to_dict()
    amps = d.get("amplitudes") or []
    out = {"period_s": _finite((d.get("period_s") or {}).get("average")),
           "omega1_rad_s": _finite((d.get("omega1_rad_s") or {}).get("average")),
           "delta_per_s": _finite((d.get("delta_per_s") or {}).get("average")),
           "amplitude_deg": _finite(amps[-1]["angle_deg"]) if amps else None,
           "amplitudes": len(amps), "release_t": _finite(d.get("release_t")),
           "stop_t": _finite(d.get("stop_t")), "method": d.get("method")}
    se = (d.get("uncertainties") or {}).get("table2")
    if isinstance(se, Mapping):
        for key, name in (("period_s", "period_se_s"), ("omega1_rad_s", "omega1_se_rad_s"),
                          ("delta_per_s", "delta_se_per_s")):
            out[name] = _finite((se.get(key) or {}).get("average"))
    pm = d.get("period_model")
    if isinstance(pm, Mapping):
        for key in ("T0_s", "T0_se_s", "L_eq_m", "L_eq_se_m"):
            out[key] = _finite(pm.get(key))
    if "damping" in d:
        out["damping_law"] = (d.get("damping") or {}).get("law")
    return out


#: Points a second of a final course sent to the pages (the streamed course has about 50).
FINAL_RATE_HZ = 50.0


def final_course(result: Any, streamed: Any = None,
                 seconds: float = HISTORY_SECONDS) -> tuple[dict, dict] | None:
    """The end of ``result``'s course for the pages, where it is not the course ``streamed``
    (with the improved method the fit's course, not the provisional one): a ``course`` event
    with its points over the last ``seconds`` (at most :data:`FINAL_RATE_HZ` a second), and the
    data message of its last point, which marks the result's last amplitude (a point of that
    course) with the final parameters and predicts nothing past the end. None where the
    result's course is the one streamed, or empty.
    """
    rows = np.asarray(result.course.rows, dtype=float)
    if streamed is not None:
        n = len(streamed)
        try:
            last = (streamed.since(max(n - 1, 0)) if hasattr(streamed, "since")
                    else np.asarray(streamed, dtype=float)[max(n - 1, 0):])
        except ValueError:      # the rows streamed were let go (Course.release): provisional
            last = None
        if last is not None and n == len(rows) and (
                not n or np.array_equal(np.asarray(last, dtype=float)[-1], rows[-1],
                                        equal_nan=True)):
            return None
    if rows.ndim != 2 or len(rows) == 0:
        return None
    rows = rows[rows[:, 0] >= rows[-1, 0] - seconds]
    span = rows[-1, 0] - rows[0, 0]
    step = max(1, int(len(rows) // max(1.0, span * FINAL_RATE_HZ)))
    points = rows[::-1][::step][::-1]           # every step-th row, ending at the last
    summary = result_summary(result)
    tps = getattr(result, "turning_points", None) or []
    last = tps[-1] if tps else None
    state = {"amplitude_deg": summary["amplitude_deg"],
             "amplitude_t": last.t if last else None,
             "period_s": summary["period_s"], "omega1_rad_s": summary["omega1_rad_s"],
             "delta_per_s": summary["delta_per_s"],
             "course_turn_t": last.t if last else None,
             "course_turn_deg": math.degrees(last.angle) if last else None,
             "course_omega1_rad_s": None, "course_delta_per_s": None}
    event = {"event": "course", "points": course_points(points)}
    return event, course_messages(points[-1:], state_of(state))[0]


def dumps(message: Mapping) -> str:
    """``obj`` as compact JSON text (NaN written as null)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False)


class Subscriber:
    """One connected page: its queue of pending messages and a wake-up event."""

    def __init__(self) -> None:
        self.pending: deque[tuple[dict, str]] = deque(maxlen=MAX_PENDING)
        self.event = asyncio.Event()
        self.closed = False

    def push(self, message: dict, text: str) -> None:
        """Queue one message for this page (bounded: the oldest go first)."""
        self.pending.append((message, text))
        self.event.set()

    def frames(self) -> list[str]:
        """The frames to send now: each pending message, or, when the page has fallen more
        than MAX_BURST behind, the latest data message with the others as its ``trail``."""
        batch = list(self.pending)
        self.pending.clear()
        self.event.clear()
        if len(batch) <= MAX_BURST:
            return [text for _, text in batch]
        out: list[str] = []
        run: list[dict] = []

        def flush() -> None:
            if run:
                last = dict(run[-1])
                if len(run) > 1:
                    last["trail"] = [[m["t"], m["phi_deg"], m["mode"]] for m in run[:-1]]
                out.append(dumps(last))
                run.clear()
        for message, text in batch:
            if "event" in message:
                flush()
                out.append(text)
            else:
                run.append(message)
        flush()
        return out


class Hub:
    """Fan-out of messages to every connected page, with the recent history and the info."""

    def __init__(self, history_seconds: float = HISTORY_SECONDS) -> None:
        self.history_seconds = history_seconds
        self.history: deque[list] = deque()
        self.info: dict[str, Any] = {}
        self.last: dict | None = None
        self.final: dict | None = None
        self.note_message: dict | None = None
        self.published = 0
        self._subscribers: set[Subscriber] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._first_client: asyncio.Event | None = None

    # -- the event loop ---------------------------------------------------------------------
    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach to the server's event loop (done by the app at startup)."""
        self._loop = loop
        self._first_client = asyncio.Event()

    async def wait_for_client(self) -> None:
        """Return once a page has connected."""
        if self._first_client is not None:
            await self._first_client.wait()

    # -- drivers ------------------------------------------------------------------------------
    def start(self, **info: Any) -> None:
        """A new session (replay or live): forget the old course, tell the pages."""
        self.info = {k: v for k, v in info.items()}
        self.history.clear()
        self.last = None
        self.final = None
        self.note_message = None
        self._broadcast({"event": "hello", **self.info})

    def publish(self, messages: Iterable[dict]) -> None:
        """Send data messages to every page (call in the event loop's thread)."""
        for m in messages:
            self.published += 1
            self.last = m
            self.history.append([m["t"], m["phi_deg"], m["mode"]])
            self._broadcast(m)
        if self.last is not None and self.last["t"] is not None:
            horizon = self.last["t"] - self.history_seconds
            while self.history and self.history[0][0] is not None \
                    and self.history[0][0] < horizon:
                self.history.popleft()

    def replace_course(self, event: dict, last: dict) -> None:
        """The final course (:func:`final_course`): the pages redraw from its first point on,
        and ``last`` is the latest message (kept for pages that connect later)."""
        self.history = deque(event["points"])
        self.last = last
        self._broadcast(event)
        self._broadcast(last)

    def settle(self, points: list[list]) -> None:
        """Settled points (:func:`course_points`, in time order): the pages redraw their
        times with them, and the history kept for pages that connect later holds them."""
        points = [p for p in points if p[0] is not None]
        if not points:
            return
        lo, hi = points[0][0], points[-1][0]
        kept = [p for p in self.history if p[0] is None or not lo <= p[0] <= hi]
        horizon = (self.last["t"] if self.last is not None and self.last["t"] is not None
                   else hi) - self.history_seconds
        k = next((i for i, p in enumerate(kept) if p[0] is not None and p[0] > hi), len(kept))
        self.history = deque(kept[:k] + [p for p in points if p[0] >= horizon] + kept[k:])
        self._broadcast({"event": "settled", "points": points})

    def note(self, text: str) -> None:
        """A line for the pages' status (kept for pages that connect later, until done)."""
        self.note_message = {"event": "note", "text": str(text)}
        self._broadcast(self.note_message)

    def finish(self, summary: Mapping[str, Any]) -> None:
        """The session is over: the final result (or why there is none)."""
        self.final = {"event": "done", **summary}
        self.note_message = None
        self._broadcast(self.final)

    def publish_threadsafe(self, messages: Iterable[dict]) -> None:
        """:meth:`publish` from another thread; dropped if the server is not running."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.publish, list(messages))

    def call_threadsafe(self, name: str, /, *args: Any, **kwargs: Any) -> None:
        """Run ``start`` / ``note`` / ``settle`` / ``finish`` / ``publish`` from another
        thread."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(lambda: getattr(self, name)(*args, **kwargs))

    # -- pages --------------------------------------------------------------------------------
    def subscribe(self) -> tuple[Subscriber, list[str]]:
        """A new page: its subscriber and the frames that bring it up to date."""
        sub = Subscriber()
        self._subscribers.add(sub)
        if self._first_client is not None:
            self._first_client.set()
        frames = [dumps({"event": "hello", **self.info})]
        if self.history:
            frames.append(dumps({"event": "history", "points": list(self.history)}))
        if self.last is not None:
            frames.append(dumps(self.last))
        if self.note_message is not None:
            frames.append(dumps(self.note_message))
        if self.final is not None:
            frames.append(dumps(self.final))
        return sub, frames

    def unsubscribe(self, sub: Subscriber) -> None:
        """Forget a page that went away."""
        sub.closed = True
        sub.event.set()
        self._subscribers.discard(sub)

    def close(self) -> None:
        """Release every page (server shutdown)."""
        for sub in list(self._subscribers):
            self.unsubscribe(sub)

    @property
    def clients(self) -> int:
        """How many pages are connected."""
        return len(self._subscribers)

    def _broadcast(self, message: dict) -> None:
        if not self._subscribers:
            return
        text = dumps(message)
        for sub in self._subscribers:
            sub.push(message, text)
