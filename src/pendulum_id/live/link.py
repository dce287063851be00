"""The link to the central module: open with pyserial's ``serial_for_url``, read what has
arrived, reopen with backoff when it drops.

Any URL pyserial understands works: a device (``/dev/ttyUSB0``, ``COM3``, a pty such as
``/dev/pts/5``), ``socket://host:port`` (the emulator's TCP server), ``loop://`` (tests),
``rfc2217://...``. The port is opened non-blocking (``timeout=0``); :meth:`Link.read` waits
with ``select`` on the port's file descriptor where it has one (devices, sockets) and by
short sleeps otherwise (``loop://``), then returns whatever bytes are there.
"""

from __future__ import annotations

import io
import select
import threading
import time
from collections.abc import Callable

from pendulum_id.core.errors import PendulumIdError

#: Largest read in one call (bytes).
READ_SIZE = 1 << 16
#: Backoff between reconnection attempts: first delay, factor, cap (s).
BACKOFF_FIRST = 0.05
BACKOFF_FACTOR = 2.0
BACKOFF_MAX = 2.0


class LinkError(PendulumIdError):
    """The link cannot be opened (bad URL, or not within the reconnect timeout)."""


class LinkDropped(Exception):
    """The open link failed while reading (device gone, socket closed). Internal: the live
    driver reacts by reopening."""


class LinkLost(LinkError):
    """A dropped link could not be reopened within the reconnect timeout."""


def _serial_module():
    try:
        import serial
    except ImportError:                     # pragma: no cover - pyserial is in the extras
        raise PendulumIdError("the live link needs pyserial: pip install 'pendulum-id[live]'"
                              ) from None
    return serial


def open_with_backoff(link, open_once: Callable[[], None],
                      retry_on: tuple[type[BaseException], ...], deadline: float,
                      gave_up: Callable[[str], str], clock: Callable[[], float],
                      wait: Callable[[float], object]) -> None:
    """Call ``open_once`` until it returns, retrying on ``retry_on`` with a backoff from
    BACKOFF_FIRST, times BACKOFF_FACTOR, up to BACKOFF_MAX, until ``deadline`` (a ``clock()``
    value). Serves every link: ``link`` has ``url``, ``attempts`` and ``last_error`` (kept
    up to date), ``on_wait`` (told before each retry) and ``cancel`` (an Event or None).

    Raises
    ------
    LinkError
        ``gave_up(last error)`` at the deadline, or cancelled.
    """
    delay = BACKOFF_FIRST
    while True:
        try:
            open_once()
            return
        except retry_on as exc:
            link.attempts += 1
            link.last_error = str(exc) or type(exc).__name__
        left = deadline - clock()
        if left <= 0:
            raise LinkError(gave_up(link.last_error))
        if link.cancel is not None and link.cancel.is_set():
            raise LinkError(f"{link.url}: not opened (cancelled): {link.last_error}")
        pause = min(delay, left)
        if link.on_wait is not None:
            link.on_wait(f"waiting for {link.url} ({link.last_error}); retry in {pause:.2f} s")
        wait(pause)
        delay = min(delay * BACKOFF_FACTOR, BACKOFF_MAX)


class Link:
    """A serial-like link opened by URL, with reconnection.

    Parameters
    ----------
    url : str
        Anything ``serial.serial_for_url`` opens.
    baudrate : int
        For real serial ports (ignored by sockets and ptys' peers).
    reconnect_timeout : float
        How long (s) :meth:`open` and :meth:`reconnect` keep trying before giving up.
    opener : callable, optional
        Replaces ``serial.serial_for_url`` (tests).
    sleep, clock : callable, optional
        Replace ``time.sleep`` and ``time.monotonic`` (tests).
    on_wait : callable, optional
        Called as ``on_wait(message)`` before each retry (status display).
    cancel : threading.Event, optional
        When set, :meth:`open` and :meth:`reconnect` stop retrying (``LinkError``); their
        waits end at once.

    Attributes
    ----------
    reconnects : int
        Successful reopenings after a drop.
    attempts : int
        Failed opening attempts so far.
    serial : the pyserial object while open, else None.
    """

    def __init__(self, url: str, *, baudrate: int = 115200, reconnect_timeout: float = 30.0,
                 opener: Callable | None = None, sleep: Callable[[float], None] = time.sleep,
                 clock: Callable[[], float] = time.monotonic,
                 on_wait: Callable[[str], None] | None = None,
                 cancel: threading.Event | None = None) -> None:
        self.url = url
        self.baudrate = baudrate
        self.reconnect_timeout = reconnect_timeout
        self._opener = opener
        self._sleep = sleep
        self._clock = clock
        self.on_wait = on_wait
        self.cancel = cancel
        self.serial = None
        self._fd: int | None = None
        self.reconnects = 0
        self.attempts = 0
        self.drops = 0
        self.last_error: str | None = None

    # -- opening ----------------------------------------------------------------------------
    def _open_once(self) -> None:
        serial = _serial_module()
        opener = self._opener or serial.serial_for_url
        try:
            ser = opener(self.url, baudrate=self.baudrate, timeout=0)
        except ValueError as exc:           # pyserial: unknown URL scheme or bad option
            raise LinkError(f"{self.url}: {exc}") from None
        try:
            fd = ser.fileno()
        except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
            fd = None
        self.serial, self._fd = ser, fd

    def open(self, deadline: float | None = None) -> None:
        """Open the link, retrying with backoff until ``deadline`` (a ``clock()`` value;
        default now + ``reconnect_timeout``).

        Raises
        ------
        LinkError
            Bad URL (at once) or still failing at the deadline (naming the URL and the
            last error).
        """
        serial = _serial_module()
        if deadline is None:
            deadline = self._clock() + self.reconnect_timeout
        open_with_backoff(self, self._open_once, (serial.SerialException, OSError), deadline,
                          lambda error: f"{self.url}: cannot open: {error}",
                          self._clock, self.cancel.wait if self.cancel is not None
                          else self._sleep)

    def reconnect(self, deadline: float | None = None) -> None:
        """After a drop: close, then reopen with backoff until ``deadline`` (default now +
        ``reconnect_timeout``).

        Raises
        ------
        LinkLost
            Not reopened in time.
        """
        self.close()
        if deadline is None:
            deadline = self._clock() + self.reconnect_timeout
        try:
            self.open(deadline)
        except LinkError as exc:
            raise LinkLost(f"link lost and not reopened within {self.reconnect_timeout:g} s: "
                           f"{exc}") from None
        self.reconnects += 1

    # -- reading ----------------------------------------------------------------------------
    def read(self, timeout: float) -> bytes:
        """Wait up to ``timeout`` s for bytes; return all that are there (b"" if none).

        Raises
        ------
        LinkDropped
            The link failed (closed by the peer, device gone).
        """
        serial = _serial_module()
        ser = self.serial
        if ser is None:
            raise LinkDropped("link not open")
        try:
            if self._fd is not None:
                ready, _, _ = select.select([self._fd], [], [], max(timeout, 0.0))
                if not ready:
                    return b""
            data = ser.read(READ_SIZE)
        except (serial.SerialException, OSError, ValueError, TypeError) as exc:
            # TypeError/ValueError: pyserial on a port closed under it
            self.drops += 1
            self.last_error = str(exc) or type(exc).__name__
            raise LinkDropped(self.last_error) from None
        if not data and self._fd is None and timeout > 0:
            self._sleep(min(timeout, 0.005))
        return data

    def write(self, data: bytes) -> None:
        """Write to the link (tests with ``loop://``; the live driver only reads)."""
        self.serial.write(data)

    def close(self) -> None:
        """Close the link (a second call does nothing)."""
        ser, self.serial, self._fd = self.serial, None, None
        if ser is not None:
            try:
                ser.close()
            except Exception:               # noqa: BLE001 - closing a dead port
                pass

    @property
    def is_open(self) -> bool:
        """Whether the link is open now."""
        return self.serial is not None

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
