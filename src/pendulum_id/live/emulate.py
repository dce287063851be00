"""The sensor and central modules in software: a recording played as XBee frames.

    pendulum-id emulate rec.csv --serve 127.0.0.1:5000 --speed 20
    pendulum-id emulate --simulate --duration 40 --noise 0.03 --seed 7 --pty

Each frame carries up to :data:`~pendulum_id.live.protocol.MAX_SAMPLES` samples as ADIS16006
counts (the recording's accelerations quantised with the data-sheet calibration, or with the
recording's own when it was read from counts, so a counts file is played back exactly), the
timestamp of its first sample (the recording's time in microseconds, rounded, plus
``--clock-offset``, modulo 2^32) and a sequence number. A frame is sent when its last
sample has been taken, at the recording's pace times ``--speed`` (0: as fast as the link
takes them). The end-of-stream frame follows the last one unless ``--loop`` (then the
recording starts again, its times shifted on so that the sensor clock keeps going). Each TCP
client (each reader of the pty) gets its own playback from the start, ``--start-delay``
(0.2 s) after it connected: pyserial discards what has arrived while it opens a port.

``--drop P`` loses each frame with probability P; ``--corrupt P`` flips one bit of the frame
data or checksum of a frame with probability P (the receiver's checksum must catch it). The
end-of-stream frame is never dropped or corrupted. The decisions come from ``--seed``, the
same for every client, so a replay is identical.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO

import numpy as np

from pendulum_id.core.errors import InputError, ParameterError
from pendulum_id.core.physics import (
    ADIS_COUNTS_PER_G,
    ADIS_MAX_COUNT,
    ADIS_ZERO_COUNT,
    STANDARD_GRAVITY,
)
from pendulum_id.core.recording import Recording
from pendulum_id.core.validation import parse_host_port
from pendulum_id.live import protocol as P

#: Frames written in one go at most when several are due at once.
MAX_BURST = 64
#: Wait this long (s) after a client connected (TCP) or a reader opened the pty before
#: playing: pyserial discards the input that has arrived when it opens a port (also
#: ``socket://``), which would swallow the first frames.
START_DELAY = 0.2


@dataclass
class EmulatorOptions:
    """How a recording is played.

    Parameters
    ----------
    speed : float
        Pace factor (20: twenty times real time); 0 sends as fast as the link takes it.
    drop, corrupt : float
        Probability that a frame is lost, that a frame gets one bit flipped.
    seed : int
        Seed of the drop and corrupt decisions.
    loop : bool
        Play again and again (no end-of-stream frame).
    frame_samples : int
        Samples per frame, 1 .. MAX_SAMPLES (23).
    address : str
        Source address of the first sensor, 4 hex digits (16-bit) or 16 (64-bit).
    sensors : int
        Number of sensors on the link, addresses ``address``, ``address + 1``, ...; each
        plays the same recording.
    escaped : bool
        API mode 2.
    fmt : {"api", "text"}
        XBee API frames or text lines ``t a_t a_n`` (transparent mode; ``frame_samples``
        lines per write).
    clock_offset_us : int
        Added to the sensor timestamps (to start the 32-bit clock near its wrap).
    """

    speed: float = 1.0
    drop: float = 0.0
    corrupt: float = 0.0
    seed: int = 0
    loop: bool = False
    frame_samples: int = 20
    address: str = "0001"
    sensors: int = 1
    escaped: bool = False
    fmt: str = "api"
    clock_offset_us: int = 0

    def __post_init__(self) -> None:
        if not (self.speed >= 0 and math.isfinite(self.speed)):
            raise ParameterError(f"speed must be a number >= 0, got {self.speed!r}")
        for name in ("drop", "corrupt"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ParameterError(f"{name} must be in [0, 1], got {v!r}")
        if not 1 <= self.frame_samples <= P.MAX_SAMPLES:
            raise ParameterError(f"frame samples must be in 1..{P.MAX_SAMPLES}, "
                                 f"got {self.frame_samples!r}")
        if self.sensors < 1:
            raise ParameterError(f"sensors must be >= 1, got {self.sensors!r}")
        if self.fmt == "text" and self.sensors != 1:
            raise ParameterError("the text format carries one sensor only")
        if self.fmt not in ("api", "text"):
            raise ParameterError(f"format must be 'api' or 'text', got {self.fmt!r}")
        try:
            raw, wide = P.parse_address(self.address)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        top = 1 << (8 * len(raw))
        if int.from_bytes(raw, "big") + self.sensors > top:
            raise ParameterError(f"{self.sensors} sensors do not fit above address "
                                 f"{self.address}")

    def addresses(self) -> list[bytes]:
        """The source address of each sensor: ADDRESS, ADDRESS+1, ..."""
        raw, _ = P.parse_address(self.address)
        base = int.from_bytes(raw, "big")
        return [(base + k).to_bytes(len(raw), "big") for k in range(self.sensors)]


@dataclass
class PlayStats:
    """What one playback did. ``missing`` counts the frames dropped or corrupted after the
    first intact frame of their sensor: what a receiver can detect from the sequence numbers.
    """

    frames: int = 0
    sent: int = 0
    dropped: int = 0
    corrupted: int = 0
    missing: int = 0
    eos_sent: bool = False
    loops: int = 0
    bytes: int = 0
    disconnected: bool = False
    client: str = ""

    def to_dict(self) -> dict:
        """The counts as plain data (the JSON of ``emulate --json``)."""
        return dataclasses.asdict(self)

    def summary(self) -> str:
        """One line: frames sent, dropped and corrupted."""
        end = ("end of stream sent" if self.eos_sent else
               "client went away" if self.disconnected else "stopped")
        return (f"{self.frames} frames, {self.dropped} dropped, {self.corrupted} corrupted "
                f"({self.missing} missing after the first intact frame), {self.bytes} bytes, "
                f"{end}")


class Playback:
    """The frames of one playback (one client), in the order and at the times to send them.

    Iterating yields ``(due, data)``: ``due`` the time (s, recording time from the start,
    not yet divided by the speed) at which ``data`` (the bytes of one frame) is sent.
    ``stats`` counts as it goes.
    """

    def __init__(self, recording: Recording, options: EmulatorOptions) -> None:
        self.rec = recording
        self.opt = options
        self.stats = PlayStats()
        n = len(recording)
        if n == 0:
            raise InputError("the recording holds no samples")
        meta = recording.meta
        cal = meta.get("calibration")
        if cal:                             # read from counts: give the same counts back
            g = cal["g"]
            ct = (cal["t"]["offset"], cal["t"]["counts_per_g"])
            cn = (cal["n"]["offset"], cal["n"]["counts_per_g"])
        else:
            g = float(meta.get("g", STANDARD_GRAVITY))
            ct = cn = (ADIS_ZERO_COUNT, ADIS_COUNTS_PER_G)
        self.x = _counts(recording.a_t, ct, g)
        self.y = _counts(recording.a_n, cn, g)
        t = recording.t
        self.t0 = float(t[0])
        self.ts_us = np.rint(t * 1e6).astype(np.int64)
        step = float(np.median(np.diff(t))) if n > 1 else 1.0 / recording.sample_rate
        self.period = float(t[-1] - t[0]) + step      # one loop of the recording (s)
        self.period_us = int(round(self.period * 1e6))
        k = options.frame_samples
        self.starts = list(range(0, n, k))
        self.step = step

    def __iter__(self) -> Iterator[tuple[float, bytes]]:
        opt, st = self.opt, self.stats
        rng = np.random.default_rng(opt.seed)
        addrs = opt.addresses()
        seqs = [0] * len(addrs)
        intact = [False] * len(addrs)
        k, n = opt.frame_samples, len(self.rec)
        loop = 0
        while True:
            shift_s = loop * self.period
            shift_us = loop * self.period_us + opt.clock_offset_us
            for a in self.starts:
                b = min(a + k, n)
                due = float(self.rec.t[b - 1]) - self.t0 + shift_s
                for s, addr in enumerate(addrs):
                    data = self._frame(addr, seqs[s], a, b, shift_s, shift_us)
                    seqs[s] += 1
                    st.frames += 1
                    u_drop, u_bad, u_bit = rng.random(3)
                    if u_drop < opt.drop:
                        st.dropped += 1
                        st.missing += intact[s]
                        continue
                    if u_bad < opt.corrupt:
                        data = self._corrupt(data, u_bit)
                        st.corrupted += 1
                        st.missing += intact[s]
                    else:
                        data = self._wire(data)
                        intact[s] = True
                    st.sent += 1
                    yield due, data
            if not opt.loop:
                break
            loop += 1
            st.loops = loop
        due = float(self.rec.t[-1]) - self.t0 + self.step
        end_us = int(self.ts_us[-1]) + int(round(self.step * 1e6)) + opt.clock_offset_us
        for s, addr in enumerate(addrs):
            if opt.fmt == "api":
                frame = P.encode_frame(P.encode_rx(addr, P.encode_eos(seqs[s], end_us)),
                                       opt.escaped)
            else:
                frame = b"end\n"
            yield due, frame
            if opt.fmt == "text":
                break
        st.eos_sent = True

    def _frame(self, addr: bytes, seq: int, a: int, b: int, shift_s: float,
               shift_us: int) -> bytes:
        """Unescaped frame (API) or the text lines of samples a:b."""
        if self.opt.fmt == "text":
            return P.encode_text_lines(self.rec.t[a:b] + shift_s, self.rec.a_t[a:b],
                                       self.rec.a_n[a:b])
        payload = P.encode_payload(seq, int(self.ts_us[a]) + shift_us, self.x[a:b], self.y[a:b])
        return P.encode_frame(P.encode_rx(addr, payload))

    def _wire(self, frame: bytes) -> bytes:
        if self.opt.fmt == "api" and self.opt.escaped:
            return bytes([P.START]) + P.escape(frame[1:])
        return frame

    def _corrupt(self, frame: bytes, u: float) -> bytes:
        """Flip one bit: of the frame data or the checksum (API), of the line (text)."""
        buf = bytearray(frame)
        first = 3 if self.opt.fmt == "api" else 0
        nbits = 8 * (len(buf) - first)
        bit = min(int(u * nbits), nbits - 1)
        buf[first + bit // 8] ^= 1 << (bit % 8)
        return self._wire(bytes(buf))


def _counts(a: np.ndarray, cal: tuple[float, float], g: float) -> np.ndarray:
    offset, per_g = cal
    c = np.rint(np.asarray(a, dtype=float) / g * per_g + offset)
    return np.clip(c, 0, ADIS_MAX_COUNT).astype(np.int64)


def play(playback: Playback, write: Callable[[bytes], None], speed: float,
         stop: threading.Event | None = None,
         clock: Callable[[], float] = time.perf_counter) -> PlayStats:
    """Send the frames of ``playback`` through ``write`` at their times / ``speed``.

    Frames due together go out in one write. Stops early when ``stop`` is set; an
    ``OSError`` from ``write`` (the client went away) ends the playback with
    ``stats.disconnected``.
    """
    stop = stop or threading.Event()
    st = playback.stats
    start = clock()
    burst: list[bytes] = []

    def send() -> None:
        data = b"".join(burst)
        burst.clear()
        write(data)
        st.bytes += len(data)

    try:
        for due, data in playback:
            if stop.is_set():
                break
            if speed > 0:
                wait = start + due / speed - clock()
                if wait > 0:
                    if burst:
                        send()
                        wait = start + due / speed - clock()
                    if wait > 0 and stop.wait(wait):
                        break
            burst.append(data)
            if len(burst) >= MAX_BURST:
                send()
        if burst and not stop.is_set():
            send()
    except OSError:
        st.disconnected = True
        st.eos_sent = False
    if stop.is_set():
        st.eos_sent = False
    return st


# ----------------------------------------------------------------------------- servers

def parse_hostport(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:5000``, ``:5000`` = 127.0.0.1); port 0 picks a free one."""
    return parse_host_port(text, "--serve", port_alone=False)


class Emulator:
    """Serves playbacks of a recording over TCP or a pty (see :meth:`serve_tcp`,
    :meth:`serve_pty`). ``clients`` stops after that many clients; ``results`` collects the
    stats of every playback; ``stop`` ends everything."""

    def __init__(self, recording: Recording, options: EmulatorOptions,
                 out: IO[str] | None = None, clients: int | None = None,
                 start_delay: float = START_DELAY) -> None:
        self.recording = recording
        self.options = options
        self.start_delay = start_delay
        self.out = out if out is not None else sys.stdout
        self.clients = clients
        self.results: list[PlayStats] = []
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self.address: tuple[str, int] | None = None
        self.pty_path: str | None = None
        Playback(recording, options)        # fail early on a bad recording

    def say(self, text: str) -> None:
        """Print one line of progress (unless quiet)."""
        with self._lock:
            print(f"emulate: {text}", file=self.out, flush=True)

    def _done(self, st: PlayStats) -> None:
        with self._lock:
            self.results.append(st)
        self.say(f"client {st.client}: {st.summary()}")

    # -- TCP --------------------------------------------------------------------------------
    def serve_tcp(self, host: str, port: int, ready: Callable[[], None] | None = None) -> None:
        """Accept clients on HOST:PORT; each gets its own playback from the start (after
        ``start_delay``)."""
        try:
            srv = socket.create_server((host, port), reuse_port=False)
        except OSError as exc:
            raise InputError(f"--serve {host}:{port}: cannot listen: "
                             f"{exc.strerror or exc}") from None
        threads: list[threading.Thread] = []
        try:
            srv.settimeout(0.05)
            self.address = srv.getsockname()[:2]
            self.say(f"listening on {host}:{self.address[1]}")
            if ready is not None:
                ready()
            served = 0
            while not self.stop.is_set() and (self.clients is None or served < self.clients):
                try:
                    conn, peer = srv.accept()
                except TimeoutError:
                    continue
                served += 1
                th = threading.Thread(target=self._tcp_client, args=(conn, peer), daemon=True)
                th.start()
                threads.append(th)
            while any(th.is_alive() for th in threads):
                for th in threads:
                    th.join(0.05)
        finally:
            srv.close()
            self.stop.set()
            for th in threads:
                th.join(1.0)

    def _tcp_client(self, conn: socket.socket, peer) -> None:
        pb = Playback(self.recording, self.options)
        pb.stats.client = f"{peer[0]}:{peer[1]}"
        try:
            conn.settimeout(None)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self.stop.wait(self.start_delay):
                return
            play(pb, conn.sendall, self.options.speed, self.stop)
            if pb.stats.eos_sent:
                try:
                    conn.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
        finally:
            conn.close()
            self._done(pb.stats)

    # -- pty ----------------------------------------------------------------------------------
    def serve_pty(self, ready: Callable[[], None] | None = None) -> None:
        """Open a pseudo-terminal, print its device path, and play to each reader that opens
        it (one at a time), from the start. After the end of stream it waits for the reader
        to close the device."""
        master, slave = os.openpty()
        try:
            self.pty_path = os.ttyname(slave)
            tty.setraw(slave)
            os.close(slave)
            os.set_blocking(master, False)
            self.say(f"pty {self.pty_path}")
            if ready is not None:
                ready()
            served = 0
            while not self.stop.is_set() and (self.clients is None or served < self.clients):
                if not self._wait_reader(master, present=True):
                    break
                if self.stop.wait(self.start_delay):
                    break
                served += 1
                pb = Playback(self.recording, self.options)
                pb.stats.client = self.pty_path
                play(pb, lambda data: self._pty_write(master, data), self.options.speed,
                     self.stop)
                self._done(pb.stats)
                if not pb.stats.disconnected:
                    self._wait_reader(master, present=False)
        finally:
            os.close(master)
            self.stop.set()

    def _hangup(self, master: int) -> bool:
        """True while no process has the pty's device open."""
        p = select.poll()
        p.register(master, select.POLLHUP)
        return any(ev & select.POLLHUP for _, ev in p.poll(0))

    def _wait_reader(self, master: int, present: bool) -> bool:
        while not self.stop.is_set():
            if self._hangup(master) != present:
                return True
            self.stop.wait(0.02)
        return False

    def _pty_write(self, master: int, data: bytes) -> None:
        view = memoryview(data)
        while view:
            if self._hangup(master):
                raise BrokenPipeError("the reader closed the pty")
            try:
                n = os.write(master, view)
            except BlockingIOError:
                select.select([], [master], [], 0.05)
                if self.stop.is_set():
                    raise BrokenPipeError("stopped") from None
                continue
            view = view[n:]

    def total(self) -> dict:
        """Frames sent, dropped and corrupted over every client so far."""
        keys = ("frames", "sent", "dropped", "corrupted", "missing", "bytes")
        d = {k: sum(getattr(s, k) for s in self.results) for k in keys}
        d["clients"] = len(self.results)
        return d
