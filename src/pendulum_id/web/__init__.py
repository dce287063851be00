"""The live web view: a page with the virtual pendulum, the angle chart and the parameters,
fed over a WebSocket by a driver (``replay`` of a recording, or the live link).

- :mod:`.hub`: the messages and their fan-out to the pages (pure Python);
- :mod:`.app`: the Starlette app (``/``, ``/static``, ``/ws``, ``/api/state``) and serving;
- :mod:`.replay`: the replay driver;
- ``static/``: the page, its script and style (shipped with the package, no CDN).

Starlette and uvicorn (the ``[web]`` extra) are imported only when the app is created.
"""

from pendulum_id.web.hub import Hub, analyzer_state, course_messages

__all__ = ["Hub", "analyzer_state", "course_messages"]
