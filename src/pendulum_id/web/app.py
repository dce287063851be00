"""The web view: a Starlette app serving the page at ``/``, its assets, and ``/ws``.

Every asset comes from the package (``pendulum_id/web/static``): the page works offline, and a
Content-Security-Policy keeps the browser from loading anything from elsewhere.

Needs the ``[web]`` extra (Starlette, uvicorn).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
import threading
import time
from collections.abc import Awaitable, Callable, Iterable, Iterator
from pathlib import Path
from urllib.parse import urlsplit

from pendulum_id.core.errors import PendulumIdError
from pendulum_id.core.validation import parse_host_port
from pendulum_id.web.hub import Hub

STATIC = Path(__file__).resolve().parent / "static"
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
HEADERS = {"Content-Security-Policy": CSP, "Cache-Control": "no-cache",
           "X-Content-Type-Options": "nosniff"}


def _starlette():
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise PendulumIdError("the web view needs Starlette and uvicorn: "
                              "pip install 'pendulum-id[web]'") from None


def host_allowed(host_header: str, names: Iterable[str] = ()) -> bool:
    """Whether a request's ``Host`` header names this server, not another site.

    Accepted: an IP address literal, ``localhost``, and the ``names`` the server was given
    (``--web NAME:PORT``). A DNS name of another site pointing at 127.0.0.1 (DNS rebinding)
    is refused: a page of that site could otherwise read the live data.
    """
    try:
        hostname = urlsplit("//" + host_header).hostname
    except ValueError:
        return False
    if not hostname:
        return False
    if hostname == "localhost" or hostname in {n.strip("[]").lower() for n in names}:
        return True
    try:
        ipaddress.ip_address(hostname)
    except ValueError:
        return False
    return True


class HostCheck:
    """ASGI middleware: requests whose Host is not :func:`host_allowed` get 421 (HTTP) or a
    refused upgrade (WebSocket)."""

    def __init__(self, app, names: Iterable[str] = ()) -> None:
        self.app, self.names = app, tuple(names)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] in ("http", "websocket"):
            host = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
            if not host_allowed(host, self.names):
                if scope["type"] == "http":
                    await send({"type": "http.response.start", "status": 421,
                                "headers": [(b"content-type", b"text/plain")]})
                    await send({"type": "http.response.body",
                                "body": b"misdirected request: unknown Host\n"})
                else:
                    await send({"type": "websocket.close", "code": 1008})
                return
        await self.app(scope, receive, send)


def create_app(hub: Hub, driver: Callable[[], Awaitable[None]] | None = None,
               hosts: Iterable[str] = ()):
    """The ASGI app of the view.

    Parameters
    ----------
    hub : Hub
        Where the messages come from.
    driver : async callable, optional
        Started as a task when the server starts (a replay), cancelled when it stops.
    hosts : host names the server answers to besides IP literals and localhost (the name
        given to ``--web``); any other ``Host`` is refused (:class:`HostCheck`).
    """
    _starlette()
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket, WebSocketDisconnect

    async def index(request):
        return FileResponse(STATIC / "index.html", media_type="text/html", headers=HEADERS)

    async def state(request):
        return JSONResponse({"info": hub.info, "last": hub.last, "final": hub.final,
                             "published": hub.published, "clients": hub.clients},
                            headers=HEADERS)

    async def ws_endpoint(websocket: WebSocket) -> None:
        origin = websocket.headers.get("origin")
        if origin and urlsplit(origin).netloc != websocket.headers.get("host"):
            await websocket.close(code=1008)            # another site's page: no
            return
        await websocket.accept()
        sub, frames = hub.subscribe()

        async def send() -> None:
            for text in frames:
                await websocket.send_text(text)
            while not sub.closed:
                await sub.event.wait()
                for text in sub.frames():
                    await websocket.send_text(text)

        async def receive() -> None:
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    return

        tasks = [asyncio.create_task(send()), asyncio.create_task(receive())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect,
                                         RuntimeError, OSError):
                    await task
            hub.unsubscribe(sub)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        hub.bind(asyncio.get_running_loop())
        task = asyncio.create_task(driver()) if driver is not None else None
        try:
            yield
        finally:
            hub.close()
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task

    routes = [Route("/", index), Route("/api/state", state), WebSocketRoute("/ws", ws_endpoint),
              Mount("/static", app=StaticFiles(directory=STATIC), name="static")]
    return HostCheck(Starlette(routes=routes, lifespan=lifespan), hosts)


# ----------------------------------------------------------------------------- serving

def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1); ``[v6]:PORT`` for IPv6."""
    return parse_host_port(text, "--web", default_host)


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket; a PendulumIdError names the address if it cannot be had."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise PendulumIdError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    family, _, _, _, addr = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
        sock.listen(64)
    except OSError as exc:
        sock.close()
        raise PendulumIdError(f"cannot listen on {host}:{port}: "
                              f"{exc.strerror or exc}") from None
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket) -> str:
    """The http:// address a bound socket serves."""
    host, port = sock.getsockname()[:2]
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def _server(app):
    import uvicorn
    config = uvicorn.Config(app, log_level="warning", lifespan="on",
                            timeout_graceful_shutdown=2, ws_ping_interval=None)
    return uvicorn.Server(config)


def serve(app, sock: socket.socket) -> None:
    """Serve ``app`` on ``sock`` until interrupted (Ctrl-C)."""
    _server(app).run(sockets=[sock])


class BackgroundServer:
    """``app`` served on ``sock`` by uvicorn in a daemon thread (no signal handlers there, so
    Ctrl-C stays with the main thread)."""

    def __init__(self, app, sock: socket.socket) -> None:
        self.sock = sock
        self.url = url_of(sock)
        self._server = _server(app)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]},
                                        name="pendulum-id-web", daemon=True)

    def start(self, timeout: float = 10.0) -> str:
        """Start and wait until the server accepts connections; returns its URL."""
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise PendulumIdError(f"the web server at {self.url} did not start")
            time.sleep(0.01)
        return self.url

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the server to stop, wait for it, release the socket."""
        self._server.should_exit = True
        if self._thread.is_alive():
            self._thread.join(timeout)
        self.sock.close()


@contextlib.contextmanager
def running(app, host: str = "127.0.0.1", port: int = 0,
            timeout: float = 10.0) -> Iterator[str]:
    """Serve ``app`` in a background thread for the ``with`` block; yields its URL.

    The server always stops at the end of the block (tests, scripts, benchmarks).
    """
    server = BackgroundServer(app, bind_socket(host, port))
    try:
        yield server.start(timeout)
    finally:
        server.stop(timeout)
