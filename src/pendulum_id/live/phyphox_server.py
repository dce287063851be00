"""A phone running phyphox, in software: a recording served over phyphox's remote access.

    pendulum-id emulate l2LongTheta15.csv --phyphox-serve 127.0.0.1:8080 --speed 10

:class:`PhyphoxEmulator` answers ``/config``, ``/get``, ``/control`` and ``/time`` the way
phyphox does (the phyphox wiki, "Remote-interface communication",
https://phyphox.org/wiki/index.php/Remote-interface_communication; the shapes are those of
:mod:`pendulum_id.live.phyphox`), as the experiment the recording's kind calls for:
"Acceleration (without g)" (sensor ``linear_acceleration``), "Acceleration with g"
(``accelerometer``) or "Gyroscope" (``gyroscope``), with phyphox's buffer names (``acc_time``,
``accX``, ... or ``gyr_time``, ``gyrX``, ...). A two-channel recording (``t a_t a_n``) is
served as x = a_t, y = a_n, z = 0.

The experiment is measuring from :meth:`PhyphoxEmulator.start` on: a sample is in the
buffers once the experiment time (the wall time since the start, times ``speed``, stopped
while paused) has reached its time in the recording, which is served unchanged (speed 0:
all at once). After the last sample the measurement stops, as a timed run does. Values are
printed as phyphox prints them, with 8 significant digits. :meth:`stop` closes the HTTP server
and :meth:`start` opens it again on the same port while the experiment goes on, as a phone
whose network went away and came back: its buffers hold what was measured meanwhile.
``/control?cmd=clear`` empties the buffers as phyphox does: the rest of the recording comes
from experiment time 0 on, and the next ``/get`` answers in full.
"""

from __future__ import annotations

import json
import math
import threading
import time
import urllib.parse
import uuid
import zlib
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.core.recording import Recording

__all__ = ["PhyphoxEmulator", "EXPERIMENTS", "java_number"]

#: kind -> (phyphox sensor, experiment title, time buffer, x, y, z, abs buffer, export
#: labels of x/y/z and their unit)
EXPERIMENTS = {
    "linear_acceleration": ("linear_acceleration", "Acceleration (without g)", "acc_time",
                            "accX", "accY", "accZ", "acc", "Linear Acceleration", "m/s^2"),
    "specific_force": ("accelerometer", "Acceleration with g", "acc_time", "accX", "accY",
                       "accZ", "acc", "Acceleration", "m/s^2"),
    "angular_rate": ("gyroscope", "Gyroscope rotation rate", "gyr_time", "gyrX", "gyrY",
                     "gyrZ", "gyr", "Gyroscope", "rad/s"),
}


def java_number(v: float) -> str:
    """``v`` as phyphox prints a buffer value (Java's DecimalFormat ``0.#######E0``: 8
    significant digits, no trailing zeros, ``1.5E-3``); ``null`` for NaN and infinities."""
    if not math.isfinite(v):
        return "null"
    if v == 0.0:
        return "-0E0" if math.copysign(1.0, v) < 0 else "0E0"
    mant, exp = f"{v:.7E}".split("E")
    mant = mant.rstrip("0").rstrip(".")
    return f"{mant}E{int(exp)}"


def _threshold(value: str) -> tuple[float, str]:
    """phyphox's reading of ``NAME=V|REF``: V moved up by 10^floor(log10(V/1e7)) (it prints
    8 digits, so the last value read is not sent again), and REF ("" for NAME itself)."""
    v, _, ref = value.partition("|")
    x = float(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        x += float(np.power(10.0, np.floor(np.log10(x / 1e7))))
    return x, ref


class PhyphoxEmulator:
    """Serve ``recording`` as phyphox's remote access at ``host:port``.

    Parameters
    ----------
    recording : Recording
        With ``meta["xyz"]`` (a phone export) or two channels; ``meta["kind"]`` picks the
        experiment.
    host, port : str, int
        Where to listen; port 0 picks a free one (then :attr:`address`).
    speed : float
        Pace x real time; 0: every sample at once.
    clock : callable
        Wall clock (s).

    Attributes
    ----------
    requests : dict
        Requests answered per path (``/get``, ``/config``, ...).
    points_sent : int
        Samples sent in ``/get`` answers (each time buffer value counts once).
    """

    def __init__(self, recording: Recording, host: str = "127.0.0.1", port: int = 0, *,
                 speed: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not (speed >= 0 and math.isfinite(speed)):
            raise ParameterError(f"--speed must be a number >= 0, got {speed!r}")
        kind = str(recording.meta.get("kind") or "specific_force")
        if kind not in EXPERIMENTS:
            raise InputError(f"{recording.meta.get('source', 'recording')}: kind {kind!r} "
                             "has no phyphox experiment")
        xyz = recording.meta.get("xyz")
        if xyz is None or len(xyz) != len(recording):
            xyz = np.column_stack([recording.a_t, recording.a_n, np.zeros(len(recording))])
        self.kind = kind
        (self.sensor, self.title, self.t_name, *self.xyz_names, self.abs_name,
         self.label, self.unit) = EXPERIMENTS[kind]
        self.t = np.asarray(recording.t, float)
        self.data = {self.t_name: self.t}
        for i, name in enumerate(self.xyz_names):
            self.data[name] = np.asarray(xyz[:, i], float)
        self.data[self.abs_name] = np.linalg.norm(xyz, axis=1)
        self.speed = speed
        self.host, self.port = host, port
        self.address: tuple[str, int] | None = None
        self._clock = clock
        self._lock = threading.Lock()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self.session = uuid.uuid4().hex[:6]
        self._offset = 0.0                   # recording time at experiment time 0
        self._force_full = False             # after a clear (phyphox: forceFullUpdate)
        self._elapsed = 0.0                  # experiment time (s) up to _since
        self._since: float | None = None     # wall clock of the last start (None: paused)
        self.events: list[dict] = []
        self.requests: dict[str, int] = {}
        self.points_sent = 0
        self.crc32 = f"{zlib.crc32(repr((self.title, self.data.keys())).encode()):x}"

    # -- the experiment ---------------------------------------------------------------------------
    def experiment_time(self) -> float:
        """Seconds of measurement so far (x speed; infinite at speed 0)."""
        if self._since is None:
            return self._elapsed
        if self.speed == 0:
            return math.inf
        return self._elapsed + (self._clock() - self._since) * self.speed

    def _filled(self) -> int:
        """Samples in the buffers now."""
        e = self.experiment_time()
        n = int(np.searchsorted(self.t, self._offset + e, side="right"))
        if n >= len(self.t) and self._since is not None:
            self._pause()                   # the end of the recording: as a timed run
        return n

    @property
    def measuring(self) -> bool:
        """Whether the experiment is running."""
        self._filled()
        return self._since is not None

    def _event(self, name: str) -> None:
        """A START or PAUSE at the experiment time reached (``_elapsed``: call it paused
        or right at a start)."""
        self.events.append({"event": name, "experimentTime": self._elapsed,
                            "systemTime": time.time()})

    def measure(self) -> None:
        """Start (or resume) the measurement."""
        with self._lock:
            if self._since is None and self._filled() < len(self.t):
                self._event("START")
                self._since = self._clock()

    def _pause(self) -> None:
        if self._since is None:
            return
        e = self.experiment_time()
        self._elapsed = e if math.isfinite(e) else float(self.t[-1] - self._offset)
        self._since = None
        self._event("PAUSE")

    def pause(self) -> None:
        """Stop the measurement (the buffers keep their data)."""
        with self._lock:
            self._pause()

    def clear(self) -> None:
        """Empty the buffers, as phyphox's "clear data": the rest of the recording is served
        from experiment time 0 on (its times less the time of its first sample), and the
        next ``/get`` answers every buffer in full (phyphox's forced full update)."""
        with self._lock:
            n = self._filled()
            running = self._since is not None
            self._offset = float(self.t[n]) if n < len(self.t) else float(self.t[-1]) + 1.0
            self._elapsed, self._since = 0.0, (self._clock() if running else None)
            self.events = []
            self._force_full = True

    def _column(self, name: str, lo: int, n: int) -> np.ndarray:
        col = self.data[name][lo:n]
        return col - self._offset if name == self.t_name and self._offset else col

    def _first(self) -> int:
        return int(np.searchsorted(self.t, self._offset, side="left"))

    # -- the answers ----------------------------------------------------------------------------
    def config_document(self) -> dict:
        """The ``/config`` answer."""
        buffers = [{"name": n, "size": 0} for n in
                   (self.t_name, *self.xyz_names, self.abs_name)]
        outputs = [{"x": self.xyz_names[0]}, {"y": self.xyz_names[1]},
                   {"z": self.xyz_names[2]}, {"abs": self.abs_name}, {"t": self.t_name}]
        export = [{"label": "Time (s)", "buffer": self.t_name}] + [
            {"label": f"{self.label} {c} ({self.unit})", "buffer": n}
            for c, n in zip("xyz", self.xyz_names)]
        return {"crc32": self.crc32, "title": self.title, "localTitle": self.title,
                "category": "Raw Sensors", "localCategory": "Raw Sensors",
                "buffers": buffers, "inputs": [{"source": self.sensor, "outputs": outputs}],
                "export": [{"set": "Raw Data", "sources": export}]}

    def get_document(self, params: list[tuple[str, str]]) -> str:
        """The ``/get`` answer to the query's (name, value) pairs, as phyphox builds it."""
        with self._lock:
            n = self._filled()
            lo = self._first()
            full, self._force_full = self._force_full and bool(params), False
            parts = []
            for name, value in params:
                if name not in self.data:
                    continue                    # phyphox leaves out a buffer it lacks
                col = self._column(name, lo, n)
                if full:
                    value = "full"
                if value == "":
                    mode, sel = "single", col[-1:]
                elif value == "full":
                    mode, sel = "full", col
                else:
                    mode = "partial"
                    try:
                        thr, ref = _threshold(value)
                    except ValueError:
                        thr, ref = math.nan, ""
                    refcol = self._column(ref, lo, n) if ref in self.data else col
                    sel = col[~(refcol <= thr)]   # as phyphox: skipped when <= threshold
                if name == self.t_name:
                    self.points_sent += len(sel)
                text = (",".join(java_number(v) for v in sel.tolist()) if len(sel)
                        else "null" if mode == "single" else "")
                parts.append(f'"{name}":{{"size":0,"updateMode":"{mode}", "buffer":[{text}]}}')
            status = (f'"session":"{self.session}", "measuring":'
                      f'{"true" if self._since is not None else "false"}, '
                      f'"timedRun":false, "countDown":0')
        return '{"buffer":{\n' + ",\n".join(parts) + "\n},\n\"status\":{\n" + status + "\n}\n}\n"

    def control(self, cmd: str | None) -> bool:
        """``/control?cmd=...``: start, stop, clear; anything else is refused."""
        if cmd == "start":
            self.measure()
        elif cmd == "stop":
            self.pause()
        elif cmd == "clear":
            self.clear()
        else:
            return False
        return True

    def answer(self, target: str) -> tuple[int, str]:
        """(HTTP status, JSON body) for a request target such as ``/get?accX=full``."""
        parts = urllib.parse.urlsplit(target)
        path = parts.path
        params = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
        with self._lock:
            self.requests[path] = self.requests.get(path, 0) + 1
        if path == "/get":
            return 200, self.get_document(params)
        if path == "/config":
            return 200, json.dumps(self.config_document())
        if path == "/control":
            ok = self.control(dict(params).get("cmd"))
            return 200, json.dumps({"result": ok})
        if path == "/time":
            with self._lock:
                self._filled()
                return 200, json.dumps(self.events)
        return 404, json.dumps({"error": "Unknown file."})

    # -- the HTTP server ------------------------------------------------------------------------
    def start(self) -> tuple[str, int]:
        """Listen (again, on the same port after :meth:`stop`) and start measuring;
        returns the address."""
        if self._server is not None:
            return self.address
        emulator = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.0"

            def do_GET(self) -> None:           # noqa: N802 - http.server's name
                code, body = emulator.answer(self.path)
                data = body.encode("utf-8")
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, format: str, *args) -> None:  # noqa: A002 - quiet
                return

        port = self.address[1] if self.address is not None else self.port
        try:
            server = ThreadingHTTPServer((self.host, port), Handler)
        except OSError as exc:
            raise InputError(f"--phyphox-serve {self.host}:{port}: cannot listen: "
                             f"{exc.strerror or exc}") from None
        server.daemon_threads = True
        self._server = server
        self.address = server.server_address[:2]
        self._thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True, name="phyphox-emulator")
        self._thread.start()
        if not self.events:
            self.measure()
        return self.address

    def stop(self) -> None:
        """Stop answering (the experiment goes on; :meth:`start` listens again)."""
        server, self._server = self._server, None
        if server is not None:
            server.shutdown()
            server.server_close()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    @property
    def done(self) -> bool:
        """Whether every sample of the recording is in the buffers."""
        with self._lock:
            return self._filled() >= len(self.t)

    def __enter__(self) -> "PhyphoxEmulator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
