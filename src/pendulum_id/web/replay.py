"""The replay driver: a recording fed to its method (:func:`pendulum_id.api.method_for`, routed
by the data's kind) block by block at its real pace (times ``speed``), every course row
published to the view.

Every method streams the rows :meth:`Method.feed` returns: the paper's method its course,
the improved method the provisional course of its smoothed paper pass (about one row per 10
samples), the free-swing analysis none until the end. At the end of the recording
:meth:`Method.finish` gives the final result (with the
improved method the fit of the whole recording, which takes seconds); it runs in a worker
thread, so the pages stay served meanwhile, and its parameters go out in the ``done`` event,
after the end of its course where that is not the course streamed (``course``).
"""

from __future__ import annotations

import asyncio
import math
import sys
import threading
import traceback
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from pendulum_id.api import method_for
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import NoSwingError, ParameterError
from pendulum_id.core.recording import Recording
from pendulum_id.methods import Method
from pendulum_id.web.hub import (
    Hub,
    analyzer_state,
    course_messages,
    course_points,
    final_course,
    result_summary,
)

#: Seconds between two blocks fed (wall time): ~10 samples at 500 Hz and speed 1.
TICK = 0.02
#: Rows published at a time at the end of the recording.
FINAL_CHUNK = 500


async def in_thread(fn: Callable[[], Any]) -> Any:
    """``fn()`` in a daemon thread, awaited: the event loop goes on serving meanwhile, and a
    server shutting down does not wait for it (unlike the loop's default executor)."""
    loop = asyncio.get_running_loop()
    future = loop.create_future()

    def settle(ok: bool, value: Any) -> None:
        if not future.done():
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)

    def run() -> None:
        try:
            value, ok = fn(), True
        except BaseException as exc:            # noqa: BLE001 - handed to the awaiting task
            value, ok = exc, False
        if not loop.is_closed():
            try:
                loop.call_soon_threadsafe(settle, ok, value)
            except RuntimeError:                # the loop closed in between
                pass
    threading.Thread(target=run, name="pendulum-id-finish", daemon=True).start()
    return await future


class Replay:
    """Feeds ``recording`` to a fresh method at ``speed`` x real time and publishes to ``hub``.

    Parameters
    ----------
    recording : Recording
    config : AnalysisConfig
    hub : Hub
    speed : float
        1 = real time.
    wait_for_client : bool
        Start when the first page connects (so it sees the release), else at once.
    tick : float
        Wall seconds between blocks.
    source : str
        A name for the recording (default: its ``meta["source"]``).
    given : names of the analysis settings the user gave (checked against the method).
    """

    def __init__(self, recording: Recording, config: AnalysisConfig, hub: Hub,
                 speed: float = 1.0, wait_for_client: bool = True, tick: float = TICK,
                 source: str = "", given: Iterable[str] | Mapping[str, str] = ()) -> None:
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ParameterError(f"speed must be a positive number, got {speed!r}")
        self.recording = recording
        self.config = config
        self.hub = hub
        self.speed = float(speed)
        self.wait_for_client = wait_for_client
        self.tick = tick
        self.source = source or str(recording.meta.get("source", ""))
        # made here, so a bad option fails before serving; fed from the start by run()
        self._method = method_for(recording, config, given, source=self.source)
        self.analyzer: Method | None = None
        self.rows_published = 0                 # course rows sent to the pages
        self.result = None
        self.done = asyncio.Event()

    def _settle(self, an: Method) -> None:
        """The rows of the course that settled (:meth:`Method.settled_rows`) to the pages."""
        settled = an.settled_rows()
        if settled is not None and len(settled):
            self.hub.settle(course_points(settled.rows))

    async def __call__(self) -> None:
        await self.run()

    async def run(self) -> None:
        rec, hub = self.recording, self.hub
        if self.wait_for_client:
            await hub.wait_for_client()
        t = np.asarray(rec.t, dtype=float)
        a_t = np.asarray(rec.a_t, dtype=float)
        a_n = np.asarray(rec.a_n, dtype=float)
        n = len(t)
        duration = float(t[-1] - t[0]) if n else 0.0
        hub.start(source=self.source, kind="replay", speed=self.speed,
                  duration_s=duration, t_start=float(t[0]) if n else 0.0,
                  radius_m=self.config.radius, method=self.config.method,
                  sample_rate_hz=self.config.sample_rate)
        an = self.analyzer = self._method
        loop = asyncio.get_running_loop()
        start = loop.time()
        i = 0
        while i < n:
            target = t[0] + (loop.time() - start) * self.speed
            j = int(np.searchsorted(t, target, side="right"))
            if j > i:
                rows = an.feed(t[i:j], a_t[i:j], a_n[i:j])
                i = j
                if len(rows):
                    self.rows_published += len(rows)
                    hub.publish(course_messages(rows.rows, analyzer_state(an)))
                    if an.whole_run:    # provisional rows, sent: let them go
                        an.course.release(len(an.course))
                self._settle(an)
            await asyncio.sleep(self.tick)
        if self.config.method == "improved":
            hub.note("end of the recording: fitting the improved model to the whole of it…")
        try:
            self.result = await in_thread(an.finish)
            summary: dict[str, Any] = result_summary(self.result)
        except NoSwingError as exc:
            summary = {"error": f"no swing found: {exc}"}
        except Exception as exc:                # noqa: BLE001 - the pages must hear of it
            traceback.print_exc(file=sys.stderr)
            summary = {"error": f"the analysis failed: {exc}"}
        # rows the end of the stream flushed (all of them for a method that analyses at the
        # end): in chunks, so the pages keep up with them (a page's queue is bounded)
        rest = an.course.since(self.rows_published)
        state = analyzer_state(an)
        for i in range(0, len(rest), FINAL_CHUNK):
            chunk = rest[i:i + FINAL_CHUNK]
            self.rows_published += len(chunk)
            hub.publish(course_messages(chunk, state))
            await asyncio.sleep(self.tick)
        self._settle(an)
        if self.result is not None:             # the fit's course, not the provisional one
            end = final_course(self.result, an.course)
            if end is not None:
                hub.replace_course(*end)
        hub.finish(summary)
        self.done.set()
