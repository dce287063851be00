"""The sensor module's wire format: XBee API frames carrying ADIS16006 samples.

See ``docs/protocol.md`` for the byte layout. In short::

    0x7E | length (uint16 BE) | frame data (length bytes) | checksum

    checksum  = 0xFF - (sum(frame data) & 0xFF)
    frame data = 0x81 | source (2 bytes) | RSSI | options | payload      (RX, 16-bit address)
               | 0x80 | source (8 bytes) | RSSI | options | payload      (RX, 64-bit address)
    payload    = seq (uint16 BE, wraps) | timestamp of the first sample (uint32 BE, us, wraps)
               | count (uint8) | count x (X uint16 BE, Y uint16 BE)     at most 100 bytes
    count 0xFF = end of stream (no samples follow)

API mode 2 (``escaped=True``) escapes 0x7E, 0x7D, 0x11 and 0x13 after the start delimiter
as 0x7D followed by the byte XOR 0x20. A transparent link carries plain text lines
``t a_t a_n`` instead (:class:`TextDecoder`).

The decoders take arbitrary byte chunks (frames split across reads, several in one read,
garbage in between), never raise on bad bytes, and count what they drop:

- :class:`FrameDecoder`: bytes -> verified frame data (resynchronises on 0x7E, checks the
  checksum).
- :class:`Decoder`: bytes -> :class:`Block` s of timed samples, one source address each:
  parses the sensor payload, detects lost frames from sequence gaps, places the samples by the
  sensor timestamps (unwrapped; the sample interval is measured from consecutive frames) and
  drops every sample that is not newer than the last one accepted from its source.
"""

from __future__ import annotations

import math
import re
import struct
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from pendulum_id.core.physics import ADIS_MAX_COUNT

START = 0x7E
ESCAPE = 0x7D
XON = 0x11
XOFF = 0x13
#: Bytes that API mode 2 escapes (after the start delimiter).
SPECIAL = frozenset((START, ESCAPE, XON, XOFF))

API_RX64 = 0x80
API_RX16 = 0x81
#: XBee 802.15.4: at most 100 bytes of RF data per frame.
MAX_PAYLOAD = 100
#: Largest frame data a sensor frame can have (RX64 header 11 bytes + 100 bytes of data);
#: a longer length field is a damaged or foreign frame.
MAX_FRAME_DATA = 11 + MAX_PAYLOAD
PAYLOAD_HEADER = struct.Struct(">HIB")      # seq, timestamp (us), count
#: At most this many samples fit in one frame's 100 bytes: (100 - 7) // 4.
MAX_SAMPLES = (MAX_PAYLOAD - PAYLOAD_HEADER.size) // 4
#: The count byte of an end-of-stream frame.
EOS_COUNT = 0xFF
SEQ_MOD = 1 << 16
TS_MOD = 1 << 32
_SIGNED_TS = 1 << 31

#: Window (frames) over which the sample interval is averaged.
INTERVAL_WINDOW = 32
#: Frames held back at most while the sample interval is still unknown.
MAX_HELD = 8


class ProtocolError(ValueError):
    """A frame or payload that is not what the sensor module sends (used inside the
    decoders, which count such frames instead of raising)."""


# ----------------------------------------------------------------------------- encoding

def checksum(frame_data: bytes) -> int:
    """XBee API checksum: 0xFF minus the low byte of the sum of the frame data."""
    return 0xFF - (sum(frame_data) & 0xFF)


def escape(data: bytes) -> bytes:
    """API mode 2: each of 0x7E, 0x7D, 0x11, 0x13 becomes 0x7D, byte ^ 0x20."""
    if not any(b in SPECIAL for b in data):
        return bytes(data)
    out = bytearray()
    for b in data:
        if b in SPECIAL:
            out.append(ESCAPE)
            out.append(b ^ 0x20)
        else:
            out.append(b)
    return bytes(out)


def unescape(data: bytes) -> bytes | None:
    """Undo :func:`escape`; None if the data end in a lone escape byte."""
    if ESCAPE not in data:
        return bytes(data)
    out = bytearray()
    i = 0
    while True:
        e = data.find(ESCAPE, i)
        if e < 0:
            out += data[i:]
            return bytes(out)
        out += data[i:e]
        if e + 1 >= len(data):
            return None
        out.append(data[e + 1] ^ 0x20)
        i = e + 2


def encode_frame(frame_data: bytes, escaped: bool = False) -> bytes:
    """One API frame: delimiter, length, frame data, checksum (escaped in API mode 2)."""
    if not 0 < len(frame_data) < SEQ_MOD:
        raise ValueError(f"frame data must hold 1..65535 bytes, got {len(frame_data)}")
    body = struct.pack(">H", len(frame_data)) + bytes(frame_data) + bytes([checksum(frame_data)])
    return bytes([START]) + (escape(body) if escaped else body)


def encode_payload(seq: int, timestamp_us: int, x=(), y=()) -> bytes:
    """The sensor payload: seq, timestamp of the first sample (us), count, X/Y counts.

    ``seq`` and ``timestamp_us`` are taken modulo 2^16 and 2^32 (they wrap).
    """
    x = np.asarray(x, dtype=np.int64)
    y = np.asarray(y, dtype=np.int64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError("x and y must be 1-D arrays of the same length")
    if len(x) > MAX_SAMPLES:
        raise ValueError(f"at most {MAX_SAMPLES} samples fit in a frame, got {len(x)}")
    if len(x) and (min(x.min(), y.min()) < 0 or max(x.max(), y.max()) > ADIS_MAX_COUNT):
        raise ValueError(f"counts must be 12-bit (0..{ADIS_MAX_COUNT})")
    head = PAYLOAD_HEADER.pack(seq % SEQ_MOD, timestamp_us % TS_MOD, len(x))
    return head + np.column_stack([x, y]).astype(">u2").tobytes()


def encode_eos(seq: int, timestamp_us: int) -> bytes:
    """The end-of-stream payload: count 0xFF, no samples."""
    return PAYLOAD_HEADER.pack(seq % SEQ_MOD, timestamp_us % TS_MOD, EOS_COUNT)


def parse_address(text: str | int) -> tuple[bytes, bool]:
    """A source address given as hex text (``"0001"``, ``"0x0013A20040A1B2C3"``) or int.

    Returns
    -------
    (bytes, wide)
        2 bytes (16-bit address) or 8 bytes (64-bit, ``wide`` True; more than 4 hex digits).
    """
    if isinstance(text, int):
        value, digits = text, 4 if text < SEQ_MOD else 16
    else:
        s = text.strip().lower()
        s = s[2:] if s.startswith("0x") else s
        if not re.fullmatch(r"[0-9a-f]{1,16}", s):
            raise ValueError(f"source address must be 1-16 hex digits, got {text!r}")
        value, digits = int(s, 16), 4 if len(s) <= 4 else 16
    if value < 0 or value >= 1 << (4 * digits):
        raise ValueError(f"source address out of range: {text!r}")
    return value.to_bytes(digits // 2, "big"), digits == 16


def format_address(raw: bytes) -> str:
    """The label of a source address: 4 or 16 upper-case hex digits."""
    return raw.hex().upper()


def encode_rx(address: bytes, payload: bytes, rssi: int = 40, options: int = 0) -> bytes:
    """Frame data of an RX frame as the central module's XBee delivers it.

    A 2-byte ``address`` gives API 0x81 (16-bit source), an 8-byte one API 0x80 (64-bit).
    """
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"at most {MAX_PAYLOAD} bytes of data per frame, got {len(payload)}")
    if len(address) == 2:
        api = API_RX16
    elif len(address) == 8:
        api = API_RX64
    else:
        raise ValueError(f"address must be 2 or 8 bytes, got {len(address)}")
    return bytes([api]) + bytes(address) + bytes([rssi & 0xFF, options & 0xFF]) + payload


def encode_packet(address: bytes, seq: int, timestamp_us: int, x=(), y=(), *,
                  escaped: bool = False, rssi: int = 40) -> bytes:
    """A whole sensor frame on the wire: :func:`encode_rx` of :func:`encode_payload`."""
    return encode_frame(encode_rx(address, encode_payload(seq, timestamp_us, x, y), rssi),
                        escaped)


# ----------------------------------------------------------------------------- frame decoder

@dataclass
class FrameStats:
    """What the framing layer saw.

    frames: frames with a valid checksum. bad_checksum: frames that started where a frame was
    expected (after a good frame, at the start of the stream, or anywhere in API mode 2) and
    failed the checksum. bad_length: such frames with an impossible length field.
    resyncs: runs of bytes skipped to find the next start delimiter; skipped_bytes: their
    total. truncated: incomplete frames thrown away (cut by a reconnect, or by the next
    delimiter in API mode 2).
    """

    bytes: int = 0
    frames: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    truncated: int = 0


class FrameDecoder:
    """Incremental XBee API frame decoder: :meth:`feed` byte chunks, get frame data back.

    Without escaping (API mode 1) a 0x7E may occur inside a frame, so after a frame fails the
    checksum the decoder first looks whether the next frame starts right after the damaged
    one (its length field intact: a damaged payload), else it scans on from the byte after
    the failed delimiter. Candidates met while scanning that fail are not counted as bad
    frames (they are mostly payload bytes), only as part of the resync. In API mode 2 the
    delimiter is unambiguous and every failed frame is counted.
    """

    def __init__(self, escaped: bool = False) -> None:
        self.escaped = escaped
        self.stats = FrameStats()
        self._buf = bytearray()
        self._in_sync = True            # the next byte should be a delimiter
        self._skipping = False          # inside a run of skipped bytes

    def feed(self, chunk: bytes) -> list[bytes]:
        """Add a chunk; returns the frame data (API id first) of every complete good frame."""
        if not chunk:
            return []
        self.stats.bytes += len(chunk)
        self._buf += chunk
        return self._decode_escaped() if self.escaped else self._decode_plain()

    def reset(self) -> None:
        """Drop a partial frame (the link was reopened: its rest will never come)."""
        if self._buf:
            if self._buf[0] == START:
                self.stats.truncated += 1
            else:
                self.stats.skipped_bytes += len(self._buf)
        self._buf.clear()
        self._in_sync = True
        self._skipping = False

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def _skip(self, count: int) -> None:
        if count <= 0:
            return
        if not self._skipping:
            self.stats.resyncs += 1
            self._skipping = True
        self.stats.skipped_bytes += count
        self._in_sync = False

    def _decode_plain(self) -> list[bytes]:
        buf, st, out = self._buf, self.stats, []
        n, pos = len(buf), 0
        while pos < n:
            if buf[pos] != START:
                j = buf.find(START, pos)
                self._skip((n if j < 0 else j) - pos)
                if j < 0:
                    pos = n
                    break
                pos = j
            if n - pos < 3:
                break
            length = (buf[pos + 1] << 8) | buf[pos + 2]
            if length == 0 or length > MAX_FRAME_DATA:
                if self._in_sync:
                    st.bad_length += 1
                self._skipping = False
                self._skip(1)
                pos += 1
                continue
            end = pos + 3 + length                  # index of the checksum byte
            if end >= n:
                break
            data = bytes(buf[pos + 3:end])
            if (sum(data) + buf[end]) & 0xFF == 0xFF:
                out.append(data)
                st.frames += 1
                pos = end + 1
                self._in_sync, self._skipping = True, False
                continue
            if not self._in_sync:                   # a candidate met while scanning
                self._skipping = False
                self._skip(1)
                pos += 1
                continue
            if end + 1 >= n:                        # peek: does a frame start right after?
                break
            st.bad_checksum += 1
            if buf[end + 1] == START:               # payload damaged, framing intact
                pos = end + 1
                self._skipping = False
            else:                                   # length damaged or garbage follows
                self._skipping = False
                self._skip(1)
                pos += 1
        del buf[:pos]
        return out

    def _decode_escaped(self) -> list[bytes]:
        buf, st, out = self._buf, self.stats, []
        n, pos = len(buf), 0
        while pos < n:
            j = buf.find(START, pos)
            if j < 0:
                self._skip(n - pos)
                pos = n
                break
            self._skip(j - pos)
            k = buf.find(START, j + 1)
            stop = n if k < 0 else k
            raw = unescape(bytes(buf[j + 1:stop]))
            if raw is None or len(raw) < 3:
                if k < 0:                           # wait for more bytes
                    pos = j
                    break
                st.truncated += 1
                pos = k
                continue
            length = (raw[0] << 8) | raw[1]
            if length == 0 or length > MAX_FRAME_DATA:
                st.bad_length += 1
                self._skipping = False
                self._skip(stop - j)
                pos = stop
                continue
            if len(raw) < 3 + length:
                if k < 0:
                    pos = j
                    break
                st.truncated += 1
                pos = k
                continue
            data, cs = raw[2:2 + length], raw[2 + length]
            if (sum(data) + cs) & 0xFF == 0xFF:
                out.append(data)
                st.frames += 1
                self._in_sync, self._skipping = True, False
            else:
                st.bad_checksum += 1
                self._skipping = False
            extra = len(raw) - 3 - length           # bytes after the checksum: garbage
            if extra > 0:
                self._skip(extra)
            pos = stop
        del buf[:pos]
        return out


# ----------------------------------------------------------------------------- payload

@dataclass(frozen=True)
class Packet:
    """One sensor frame, parsed: source label, seq, first-sample timestamp (us, 32 bit),
    X and Y counts (uint16 arrays), RSSI; ``eos`` for the end-of-stream frame."""

    source: str
    seq: int
    timestamp: int
    x: np.ndarray
    y: np.ndarray
    rssi: int
    eos: bool = False

    def __len__(self) -> int:
        return len(self.x)


_EMPTY = np.empty(0, dtype=np.uint16)


def parse_rx(frame_data: bytes) -> Packet:
    """Parse the frame data of an RX frame (0x81 or 0x80) carrying a sensor payload.

    Raises
    ------
    ProtocolError
        Another frame type, or a payload that is not the sensor's (wrong length for its
        sample count, too many samples, a count above 12 bits).
    """
    if not frame_data:
        raise ProtocolError("empty frame")
    api = frame_data[0]
    if api == API_RX16:
        head = 5
    elif api == API_RX64:
        head = 11
    else:
        raise ProtocolError(f"not an RX frame (API id 0x{api:02X})")
    if len(frame_data) < head + PAYLOAD_HEADER.size:
        raise ProtocolError(f"RX frame too short ({len(frame_data)} bytes)")
    source = format_address(frame_data[1:head - 2])
    rssi = frame_data[head - 2]
    payload = frame_data[head:]
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes (at most {MAX_PAYLOAD})")
    seq, ts, count = PAYLOAD_HEADER.unpack_from(payload)
    if count == EOS_COUNT:
        if len(payload) != PAYLOAD_HEADER.size:
            raise ProtocolError("end-of-stream frame with data")
        return Packet(source, seq, ts, _EMPTY, _EMPTY, rssi, eos=True)
    if count > MAX_SAMPLES or len(payload) != PAYLOAD_HEADER.size + 4 * count:
        raise ProtocolError(f"{len(payload)} bytes of payload for {count} samples")
    xy = np.frombuffer(payload, dtype=">u2", offset=PAYLOAD_HEADER.size).astype(np.uint16)
    if count and int(xy.max()) > ADIS_MAX_COUNT:
        raise ProtocolError("a sample is not a 12-bit count")
    return Packet(source, seq, ts, xy[0::2], xy[1::2], rssi)


# ----------------------------------------------------------------------------- sample decoder

@dataclass
class Block:
    """Timed samples of one source: t (s, strictly increasing), x, y.

    For the API protocol x and y are the raw X (tangential) and Y (normal) counts; for the
    text protocol they are a_t and a_n in m/s^2; for a phone (phyphox) x, y, z are its three
    axes in SI units. ``seq`` is the sequence number of the frame (None for text and phones).
    """

    source: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    seq: int | None = None
    z: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class SourceStats:
    """Per source: frames (data and end-of-stream), accepted samples, frames lost by the
    sequence numbers, stale frames and samples dropped as not newer than the last accepted
    one, sequence restarts (seq went back while the time went on), end of stream seen."""

    frames: int = 0
    samples: int = 0
    lost_frames: int = 0
    stale_frames: int = 0
    duplicate_samples: int = 0
    seq_restarts: int = 0
    implausible_frames: int = 0         # checksum right, contents no sensor could send
    eos: bool = False
    rssi: int | None = None
    first_t: float | None = None
    last_t: float | None = None
    last_seq: int | None = None
    sample_interval_us: float | None = None

    def to_dict(self) -> dict:
        """The counts as plain data."""
        return asdict(self)


#: A frame whose samples step by more than this on the median (counts: 1 g) is garbage.
MAX_STEP_COUNTS = 256
#: A frame a few sequence numbers on whose time is off by more than this (s) is garbage.
MAX_TIME_SLIP = 0.5
#: "A few sequence numbers": up to this many frames lost in between.
MAX_SEQ_AHEAD = 200


class _Source:
    """Sequence and timestamp bookkeeping of one source address."""

    def __init__(self, label: str, nominal_dt_us: float) -> None:
        self.label = label
        self.stats = SourceStats()
        self.nominal_dt_us = nominal_dt_us
        self.last_seq: int | None = None
        self.ref: int | None = None         # unwrapped timestamp of the last frame accepted
        self.last_n = 0                     # its sample count
        self.last_t = -math.inf             # time (us) of the last sample accepted
        self.intervals: deque[tuple[int, int]] = deque(maxlen=INTERVAL_WINDOW)
        self._sum_us = 0                    # sums over ``intervals``
        self._sum_n = 0
        self.dt_us: float | None = None
        self.held: list[tuple[int, Packet]] = []

    def unwrap(self, ts: int) -> int:
        if self.ref is None:
            return ts
        return self.ref + ((ts - self.ref + _SIGNED_TS) % TS_MOD) - _SIGNED_TS

    def _learn(self, ext: int) -> None:
        """A frame consecutive to the last one: one more measurement of the sample interval."""
        if self.last_n <= 0 or ext <= self.ref:
            return
        per = (ext - self.ref) / self.last_n
        if not 50.0 <= per <= 1e6:          # 1 Hz .. 20 kHz: else not a sample interval
            return
        if self.dt_us is not None and not 0.5 * self.dt_us <= per <= 2.0 * self.dt_us:
            return
        if len(self.intervals) == self.intervals.maxlen:
            d0, k0 = self.intervals[0]
            self._sum_us -= d0
            self._sum_n -= k0
        self.intervals.append((ext - self.ref, self.last_n))
        self._sum_us += ext - self.ref
        self._sum_n += self.last_n
        self.dt_us = self._sum_us / self._sum_n          # exact: integer sums
        self.stats.sample_interval_us = self.dt_us

    def implausible(self, p: Packet, ext: int) -> bool:
        """Whether a frame the checksum passed holds what no sensor sends (the 8-bit checksum
        lets about 1 in 256 damaged frames through): once the sample interval is known,

        - a sequence number that says "the next frame or a few later" with a timestamp far
          from where that frame's samples must start (more than :data:`MAX_TIME_SLIP` s);
        - samples jumping by more than a g (:data:`MAX_STEP_COUNTS`) from one to the next on
          the median: an arm moves smoothly at these rates; random bytes do not.
        """
        if len(p) >= 3:
            for c in (p.x, p.y):
                if float(np.median(np.abs(np.diff(c.astype(np.int64))))) > MAX_STEP_COUNTS:
                    return True
        if self.dt_us is None or self.ref is None or self.last_seq is None:
            return False
        d = (p.seq - self.last_seq) % SEQ_MOD
        if 0 < d <= MAX_SEQ_AHEAD:
            expected = self.ref + d * self.last_n * self.dt_us
            return abs(ext - expected) > MAX_TIME_SLIP * 1e6
        return False

    def accept(self, p: Packet) -> list[Block]:
        st = self.stats
        st.frames += 1
        st.rssi = p.rssi
        ext = self.unwrap(p.timestamp)
        if self.implausible(p, ext):
            st.implausible_frames += 1
            return []
        if self.ref is not None and (ext < self.ref or (ext == self.ref and not p.eos)):
            st.stale_frames += 1            # older than the last frame: replay or reorder
            if p.eos:
                return []
            if self.dt_us is None:          # cannot be placed yet: drop it
                st.duplicate_samples += len(p)
                return []
            return self._place(ext, p)
        if self.last_seq is not None:
            d = (p.seq - self.last_seq) % SEQ_MOD
            if 0 < d < SEQ_MOD // 2:
                st.lost_frames += d - 1
                if d == 1:
                    self._learn(ext)
            elif d != 0:
                st.seq_restarts += 1
        self.last_seq, self.ref, self.last_n = p.seq, ext, len(p)
        st.last_seq = p.seq
        if p.eos:
            st.eos = True
            return self.release()
        if self.dt_us is None and len(self.held) < MAX_HELD:
            self.held.append((ext, p))      # wait for a consecutive frame: the interval
            return []
        return self.release() + self._place(ext, p)

    def release(self) -> list[Block]:
        """Place the frames held back while the sample interval was unknown (with the
        nominal interval if it still is)."""
        held, self.held = self.held, []
        out = []
        for ext, p in held:
            out.extend(self._place(ext, p))
        return out

    def _place(self, ext: int, p: Packet) -> list[Block]:
        n = len(p)
        if n == 0:
            return []
        dt = self.dt_us if self.dt_us is not None else self.nominal_dt_us
        t_us = ext + np.arange(n) * dt
        st = self.stats
        x, y = p.x, p.y
        if t_us[0] <= self.last_t:          # overlaps what was accepted: keep what is newer
            keep = t_us > self.last_t
            kept = int(np.count_nonzero(keep))
            st.duplicate_samples += n - kept
            if kept == 0:
                return []
            t_us, x, y = t_us[keep], x[keep], y[keep]
        else:
            kept = n
        self.last_t = float(t_us[-1])
        t = t_us / 1e6
        st.samples += kept
        if st.first_t is None:
            st.first_t = float(t[0])
        st.last_t = float(t[-1])
        return [Block(self.label, t, x, y, p.seq)]


@dataclass
class DecoderStats:
    """Everything the decoder counted, over all sources (see :meth:`Decoder.stats`)."""

    frames: int
    samples: int
    bad_checksum: int
    lost_frames: int
    resyncs: int
    bad_length: int
    bad_frames: int
    other_frames: int
    stale_frames: int
    duplicate_samples: int
    implausible_frames: int
    truncated: int
    skipped_bytes: int
    bytes: int
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The counts as plain data (the JSON ``link``)."""
        d = asdict(self)
        d.update(d.pop("extra"))
        return d


class Decoder:
    """Bytes of the API protocol -> timed sample :class:`Block` s, one pipeline per source.

    Parameters
    ----------
    escaped : bool
        API mode 2 (escaped bytes).
    nominal_rate : float
        Sample rate (Hz) used to place samples only while the sample interval of a source is
        still unknown: a source's first frames are held back until a consecutive frame gives
        the interval (at most :data:`MAX_HELD` frames, and at :meth:`flush`).

    Notes
    -----
    The time of sample k of a frame is (T + k*dt)/1e6 s, T the frame's timestamp unwrapped
    across the 32-bit wrap (relative to the previous frame of that source, so a jump up to
    +-35 min is understood), dt the mean sample interval (us) over the last
    :data:`INTERVAL_WINDOW` consecutive frames. A sample not newer than the last accepted one
    of its source is dropped (a replayed or reordered frame), so each source's times strictly
    increase. Sequence numbers count lost frames: a jump by d (mod 2^16, d < 2^15) forward
    means d - 1 lost; a frame older in time than the last one is stale and counts nothing.
    """

    units = "counts"

    def __init__(self, escaped: bool = False, nominal_rate: float = 500.0) -> None:
        self.frames = FrameDecoder(escaped)
        self.nominal_dt_us = 1e6 / nominal_rate
        self.sources: dict[str, _Source] = {}
        self.bad_frames = 0                 # good checksum, but not a sensor frame
        self.other_frames = 0               # other API frames (modem status, ...): ignored

    def feed(self, chunk: bytes) -> list[Block]:
        """Decode a chunk of bytes; returns the blocks of samples it completed, in order."""
        out: list[Block] = []
        for data in self.frames.feed(chunk):
            if data[0] not in (API_RX16, API_RX64):
                self.other_frames += 1
                continue
            try:
                p = parse_rx(data)
            except ProtocolError:
                self.bad_frames += 1
                continue
            src = self.sources.get(p.source)
            if src is None:
                src = self.sources[p.source] = _Source(p.source, self.nominal_dt_us)
            out.extend(src.accept(p))
        return out

    def flush(self) -> list[Block]:
        """End of the stream: place the frames still held back (with the nominal rate if a
        source never gave its sample interval)."""
        out: list[Block] = []
        for src in self.sources.values():
            out.extend(src.release())
        return out

    def reset_link(self) -> None:
        """The link was reopened: drop the partial frame; the per-source state stays."""
        self.frames.reset()

    def ended(self, source: str) -> bool:
        """Whether ``source`` sent its end-of-stream frame."""
        s = self.sources.get(source)
        return s is not None and s.stats.eos

    @property
    def all_ended(self) -> bool:
        """Every source seen has sent its end-of-stream frame (and there is one)."""
        return bool(self.sources) and all(s.stats.eos for s in self.sources.values())

    def source_stats(self) -> dict[str, SourceStats]:
        """The counts of every source address seen."""
        return {k: s.stats for k, s in self.sources.items()}

    def source_stat(self, source: str) -> SourceStats | None:
        """The counts of ``source``, None if it was never seen."""
        s = self.sources.get(source)
        return None if s is None else s.stats

    @property
    def bad_checksum(self) -> int:
        """Frames rejected for a bad checksum."""
        return self.frames.stats.bad_checksum

    def sample_rate(self, source: str) -> float | None:
        """The measured sample rate of ``source`` (Hz), None while unknown."""
        s = self.sources.get(source)
        return None if s is None or s.dt_us is None else 1e6 / s.dt_us

    def stats(self) -> DecoderStats:
        """The decoder's counts so far."""
        f = self.frames.stats
        ss = [s.stats for s in self.sources.values()]
        return DecoderStats(
            frames=sum(s.frames for s in ss), samples=sum(s.samples for s in ss),
            bad_checksum=f.bad_checksum, lost_frames=sum(s.lost_frames for s in ss),
            resyncs=f.resyncs, bad_length=f.bad_length, bad_frames=self.bad_frames,
            other_frames=self.other_frames, stale_frames=sum(s.stale_frames for s in ss),
            implausible_frames=sum(s.implausible_frames for s in ss),
            duplicate_samples=sum(s.duplicate_samples for s in ss), truncated=f.truncated,
            skipped_bytes=f.skipped_bytes, bytes=f.bytes)


# ----------------------------------------------------------------------------- text lines

TEXT_SOURCE = "text"
_SPLIT = re.compile(rb"[\s,;]+")


class TextDecoder:
    """Transparent mode: lines ``t a_t a_n`` (s, m/s^2; blanks, commas or semicolons between).

    Blank lines, ``#`` comments and a header line are skipped; a line ``end`` ends the stream.
    A malformed line is counted in ``bad_lines``; a line whose time is not newer than the last
    accepted one is counted in ``duplicate_samples``. One source, labelled ``"text"``.
    """

    units = "m/s^2"
    #: A line longer than this without a newline is garbage.
    MAX_LINE = 4096

    def __init__(self) -> None:
        self._buf = bytearray()
        self.lines = 0
        self.samples = 0
        self.bad_lines = 0
        self.header_lines = 0
        self.duplicate_samples = 0
        self.bytes = 0
        self.truncated = 0
        self.eos = False
        self.last_t = -math.inf
        self.first_t: float | None = None
        self.sources: dict[str, object] = {}

    def feed(self, chunk: bytes) -> list[Block]:
        """Decode the lines in ``data``; returns the sample blocks they complete."""
        if not chunk:
            return []
        self.bytes += len(chunk)
        self._buf += chunk
        cut = self._buf.rfind(b"\n")
        if cut < 0:
            if len(self._buf) > self.MAX_LINE:
                self.bad_lines += 1
                self._buf.clear()
            return []
        lines = bytes(self._buf[:cut]).split(b"\n")
        del self._buf[:cut + 1]
        ts, at, an = [], [], []
        for line in lines:
            self._line(line, ts, at, an)
        if not ts:
            return []
        self.sources.setdefault(TEXT_SOURCE, None)
        t = np.array(ts)
        return [Block(TEXT_SOURCE, t, np.array(at), np.array(an))]

    def _line(self, line: bytes, ts: list, at: list, an: list) -> None:
        s = line.strip()
        if not s or s.startswith(b"#"):
            return
        self.lines += 1
        if s.lower() == b"end":
            self.eos = True
            return
        fields = _SPLIT.split(s)
        try:
            if len(fields) != 3:
                raise ValueError
            t, a, b = (float(f) for f in fields)
            if not (math.isfinite(t) and math.isfinite(a) and math.isfinite(b)):
                raise ValueError
        except ValueError:
            if self.samples == 0 and not ts and not any(_is_float(f) for f in fields):
                self.header_lines += 1      # a header such as "t a_t a_n"
            else:
                self.bad_lines += 1
            return
        if t <= self.last_t:
            self.duplicate_samples += 1
            return
        self.last_t = t
        if self.first_t is None:
            self.first_t = t
        self.samples += 1
        ts.append(t)
        at.append(a)
        an.append(b)

    def flush(self) -> list[Block]:
        """The samples of a last line without its newline, at the end."""
        if not self._buf:
            return []
        rest = bytes(self._buf)
        self._buf.clear()
        return self.feed(rest + b"\n")

    def reset_link(self) -> None:
        """The link was reopened: drop a partial line."""
        if self._buf:
            self.truncated += 1
        self._buf.clear()

    def ended(self, source: str) -> bool:
        """Whether ``source`` sent its end of stream."""
        return self.eos

    @property
    def all_ended(self) -> bool:
        """Whether every source sent its end of stream."""
        return self.eos

    def source_stats(self) -> dict[str, SourceStats]:
        """The counts of the (one) text source."""
        if not self.samples and not self.eos:
            return {}
        return {TEXT_SOURCE: SourceStats(frames=self.lines, samples=self.samples,
                                         duplicate_samples=self.duplicate_samples,
                                         eos=self.eos, first_t=self.first_t,
                                         last_t=None if self.samples == 0 else self.last_t)}

    def source_stat(self, source: str) -> SourceStats | None:
        """The counts of ``source``, None if it was never seen."""
        return self.source_stats().get(source)

    bad_checksum = 0

    def sample_rate(self, source: str) -> float | None:
        """The sample rate measured from the time stamps, None before two."""
        return None

    def stats(self) -> DecoderStats:
        """The decoder's counts so far."""
        return DecoderStats(
            frames=self.lines, samples=self.samples, bad_checksum=0, lost_frames=0,
            resyncs=0, bad_length=0, bad_frames=self.bad_lines, other_frames=0,
            stale_frames=0, duplicate_samples=self.duplicate_samples, implausible_frames=0,
            truncated=self.truncated, skipped_bytes=0, bytes=self.bytes,
            extra={"bad_lines": self.bad_lines, "header_lines": self.header_lines})


def _is_float(b: bytes) -> bool:
    try:
        float(b)
    except ValueError:
        return False
    return True


def encode_text_lines(t, a_t, a_n) -> bytes:
    """Samples as text lines ``t a_t a_n`` (shortest round-trip repr of each value)."""
    return "".join(f"{ti!r} {ai!r} {ni!r}\n" for ti, ai, ni in
                   zip(np.asarray(t, float).tolist(), np.asarray(a_t, float).tolist(),
                       np.asarray(a_n, float).tolist())).encode("ascii")
