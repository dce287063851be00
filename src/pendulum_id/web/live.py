"""The web view of a live link: ``pendulum-id live ... --web HOST:PORT``.

:class:`LiveView` serves the page in a background thread and is fed by the
:class:`~pendulum_id.live.session.LiveSession`'s ``on_update`` hook, which calls it in the session's
thread with ``(source, rows, status)``; the messages are handed to the server's event loop
thread-safely. The first source seen is shown. With the improved method the rows are the
provisional course the session streams, and the final result (with its standard errors) comes
in the ``done`` event when the view is closed.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from pendulum_id.web.app import BackgroundServer, bind_socket, create_app, parse_address
from pendulum_id.web.hub import (
    Hub,
    course_messages,
    course_points,
    final_course,
    result_summary,
    state_of,
)


def _method_of(session: Any) -> str | None:
    """The analysis method of the session's sources (shown by the page), None if unknown."""
    try:
        return session.make_config(getattr(session, "rate", None) or 500.0).method
    except Exception:                           # noqa: BLE001 - only a label for the page
        return None


class LiveView:
    """Serve the live view at ``address`` (``HOST:PORT``; 127.0.0.1 unless given).

    Creating it checks the address and binds the port (a bad one fails at once);
    :meth:`attach` starts serving and subscribes to a session; :meth:`close` sends the final
    result to the pages and stops the server.
    """

    def __init__(self, address: str, label: str = "") -> None:
        host, port = parse_address(address)
        self.label = label
        self.hub = Hub()
        self.server = BackgroundServer(create_app(self.hub, hosts=(host,)),
                                       bind_socket(host, port))
        self.source: str | None = None
        self.url: str | None = None

    def attach(self, session: Any, announce: bool = True) -> str:
        """Start serving and take the updates of ``session``; returns the page's URL."""
        self.url = self.server.start()
        self.hub.call_threadsafe("start", source=self.label, kind="live",
                                 method=_method_of(session))
        session.on_update.append(self.update)
        session.on_settled.append(self.settled)
        if announce:
            print(f"pendulum-id: live view at {self.url}", file=sys.stderr, flush=True)
        return self.url

    def update(self, source: str, rows: Any, status: dict) -> None:
        """The session's callback: new course rows of ``source``."""
        if self.source is None:
            self.source = source
        if source != self.source:
            return
        state = state_of(status)
        self.hub.publish_threadsafe(course_messages(rows, state))

    def settled(self, source: str, rows: Any) -> None:
        """The session's callback: rows of ``source``'s course that settled."""
        if source == self.source:
            self.hub.call_threadsafe("settle", course_points(rows))

    def close(self, session: Any = None, linger: float = 0.3) -> None:
        """Send the final result (if the session has one) and stop the server."""
        if session is not None and getattr(session, "finished", False):
            result = getattr(session, "result", None)
            summary = (result_summary(result) if result is not None
                       else {"error": f"no result: {getattr(session, 'error', None)}"})
            track = getattr(session, "tracks", {}).get(self.source)
            analyzer = getattr(track, "analyzer", None)
            end = (final_course(result, analyzer.course)
                   if result is not None and analyzer is not None else None)
            if end is not None:                 # the fit's course, not the provisional one
                self.hub.call_threadsafe("replace_course", *end)
            self.hub.call_threadsafe("finish", summary)
            time.sleep(linger)                  # let the pages receive it
        self.server.stop()
