"""The wire format and its decoders (``pendulum_id.live.protocol``): XBee API frames, escaping,
the sensor payload, resynchronisation, checksums, lost frames, timestamps, duplicates,
several sources, the text line mode; property tests with hypothesis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from pendulum_id.live import protocol as P

A1 = bytes([0x00, 0x01])
A2 = bytes([0x12, 0x34])
A64 = bytes.fromhex("0013A20040A1B2C3")
PROP = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def _counts(rng, n):
    """Counts a sensor sends: a random walk of a few counts a sample (random bytes, which no
    arm gives, are refused as damaged frames: test_frames_damaged_past_the_checksum)."""
    def walk():
        return np.clip(rng.integers(500, 3500) + np.cumsum(rng.integers(-8, 9, n)), 0, 4095)
    return walk(), walk()


def _stream(n_frames=30, k=20, addr=A1, dt_us=2000, t0=0, seq0=0, escaped=False, seed=0,
            eos=True):
    """Frames of ``k`` samples each, timestamps t0 + i*k*dt_us; returns bytes, x, y, t_us."""
    rng = np.random.default_rng(seed)
    out, xs, ys = [], [], []
    for i in range(n_frames):
        x, y = _counts(rng, k)
        out.append(P.encode_packet(addr, seq0 + i, t0 + i * k * dt_us, x, y, escaped=escaped))
        xs.append(x)
        ys.append(y)
    if eos:
        out.append(P.encode_frame(P.encode_rx(addr, P.encode_eos(seq0 + n_frames,
                                                                 t0 + n_frames * k * dt_us)),
                                  escaped))
    t_us = t0 + np.arange(n_frames * k) * dt_us
    return b"".join(out), np.concatenate(xs), np.concatenate(ys), t_us


def _decode_all(dec, data, sizes=None):
    blocks = []
    if sizes is None:
        blocks += dec.feed(data)
    else:
        i = 0
        for s in sizes:
            blocks += dec.feed(data[i:i + s])
            i += s
        blocks += dec.feed(data[i:])
    blocks += dec.flush()
    return blocks


def _cat(blocks, source=None):
    bs = [b for b in blocks if source is None or b.source == source]
    if not bs:
        return np.empty(0), np.empty(0, int), np.empty(0, int)
    return (np.concatenate([b.t for b in bs]), np.concatenate([b.x for b in bs]),
            np.concatenate([b.y for b in bs]))


# ----------------------------------------------------------------------------- encoding

def test_checksum_and_frame_match_the_digi_example():
    # Digi's TX request example: 7E 00 0A 01 01 50 01 00 48 65 6C 6C 6F B8
    data = bytes.fromhex("010150010048656C6C6F")
    assert P.checksum(data) == 0xB8
    assert P.encode_frame(data) == bytes.fromhex("7E000A010150010048656C6C6FB8")


def test_escaping_matches_the_digi_example():
    # Digi: frame 7E 00 02 23 11 CB is sent as 7E 00 02 23 7D 31 CB in API mode 2
    assert P.encode_frame(bytes([0x23, 0x11]), escaped=True) == bytes.fromhex("7E0002237D31CB")
    for b in (0x7E, 0x7D, 0x11, 0x13):
        assert P.escape(bytes([b])) == bytes([0x7D, b ^ 0x20])
        assert P.unescape(P.escape(bytes([1, b, 2]))) == bytes([1, b, 2])
    assert P.unescape(bytes([1, 0x7D])) is None          # a lone escape at the end


def test_payload_layout_is_big_endian_seq_timestamp_count_then_xy():
    pl = P.encode_payload(0x1234, 0xA1B2C3D4, [0x0ABC, 1], [0x0123, 4095])
    assert pl == bytes.fromhex("1234" "A1B2C3D4" "02" "0ABC0123" "00010FFF")
    frame_data = P.encode_rx(A2, pl, rssi=0x28)
    assert frame_data[:5] == bytes([0x81, 0x12, 0x34, 0x28, 0x00])
    p = P.parse_rx(frame_data)
    assert (p.source, p.seq, p.timestamp, p.rssi, p.eos) == ("1234", 0x1234, 0xA1B2C3D4, 40,
                                                             False)
    assert_array_equal(p.x, [0x0ABC, 1])
    assert_array_equal(p.y, [0x0123, 4095])


def test_rx64_frames_and_the_end_of_stream_frame():
    p = P.parse_rx(P.encode_rx(A64, P.encode_payload(7, 99, [2048], [2304])))
    assert p.source == "0013A20040A1B2C3" and p.seq == 7 and len(p) == 1
    eos = P.parse_rx(P.encode_rx(A1, P.encode_eos(65535, 2**32 - 1)))
    assert eos.eos and eos.seq == 65535 and eos.timestamp == 2**32 - 1 and len(eos) == 0


def test_at_most_100_bytes_of_data_per_frame():
    assert P.MAX_SAMPLES == 23                      # 7 + 23*4 = 99 bytes
    x = np.full(23, 2048)
    assert len(P.encode_payload(0, 0, x, x)) == 99
    with pytest.raises(ValueError, match="at most 23 samples"):
        P.encode_payload(0, 0, np.full(24, 1), np.full(24, 1))
    with pytest.raises(ValueError, match="12-bit"):
        P.encode_payload(0, 0, [4096], [0])


@pytest.mark.parametrize("frame_data, why", [
    (bytes([0x90, 0, 1, 0, 0]) + P.encode_payload(0, 0, [1], [1]), "not an RX frame"),
    (P.encode_rx(A1, P.encode_payload(0, 0, [1, 2], [1, 2]))[:-4], "bytes of payload"),
    (P.encode_rx(A1, P.encode_payload(0, 0, [1], [1]) + b"\x00"), "bytes of payload"),
    (P.encode_rx(A1, bytes.fromhex("0000" "00000000" "01" "10000001")), "12-bit"),
    (P.encode_rx(A1, P.encode_eos(0, 0) + b"\x00\x01\x00\x01"), "end-of-stream frame with"),
    (bytes([0x81, 0, 1, 0]), "too short"),
])
def test_parse_rx_rejects_what_the_sensor_does_not_send(frame_data, why):
    with pytest.raises(P.ProtocolError, match=why):
        P.parse_rx(frame_data)


# ----------------------------------------------------------------------------- framing

@pytest.mark.parametrize("escaped", [False, True])
def test_frames_split_across_reads_and_several_in_one_read(escaped):
    data, x, y, t_us = _stream(escaped=escaped)
    one = P.FrameDecoder(escaped)
    frames = one.feed(data)
    byte_by_byte = P.FrameDecoder(escaped)
    frames2 = [f for i in range(len(data)) for f in byte_by_byte.feed(data[i:i + 1])]
    assert frames == frames2 and len(frames) == 31
    assert one.stats.frames == 31 and one.stats.bad_checksum == 0 and one.stats.resyncs == 0
    assert one.pending == 0


def test_delimiter_bytes_inside_the_payload_do_not_break_mode_1():
    x = np.array([0x7E, 0x7E7 & 0xFFF, 0x07D, 0x011, 0x013])
    frame = P.encode_packet(A1, 0x7E7E, 0x7E7E7E7E, x, x)
    assert frame.count(0x7E) > 5
    dec = P.FrameDecoder()
    assert len(dec.feed(frame * 3)) == 3 and dec.stats.resyncs == 0


@pytest.mark.parametrize("escaped", [False, True])
def test_garbage_between_frames_is_skipped_and_counted(escaped):
    f = P.encode_packet(A1, 1, 0, [1, 2], [3, 4], escaped=escaped)
    junk = bytes([0x00, 0x41, 0xFF, 0x13])
    dec = P.FrameDecoder(escaped)
    out = dec.feed(junk + f + junk + junk + f + f + junk)
    assert len(out) == 3
    assert dec.stats.resyncs == 3 and dec.stats.skipped_bytes == 4 * len(junk)


@pytest.mark.parametrize("escaped", [False, True])
def test_a_damaged_frame_is_counted_and_the_next_one_decoded(escaped):
    frames = [P.encode_packet(A1, i, i * 40000, np.arange(20), np.arange(20)) for i in range(5)]
    bad = bytearray(frames[2])
    bad[12] ^= 0x04                                 # a payload bit
    wire = [frames[0], frames[1], bytes(bad), frames[3], frames[4]]
    if escaped:
        wire = [bytes([0x7E]) + P.escape(f[1:]) for f in wire]
    dec = P.FrameDecoder(escaped)
    out = dec.feed(b"".join(wire))
    assert out == [f[3:-1] for f in (frames[0], frames[1], frames[3], frames[4])]
    assert dec.stats.bad_checksum == 1 and dec.stats.frames == 4
    assert dec.stats.resyncs == 0                   # the framing stayed intact


def test_a_damaged_length_resynchronises_on_the_next_delimiter():
    frames = [P.encode_packet(A1, i, i * 40000, np.arange(20), np.arange(20)) for i in range(4)]
    bad = bytearray(frames[1])
    bad[2] ^= 0x10                                  # length 0x5C -> 0x4C
    dec = P.FrameDecoder()
    out = dec.feed(frames[0] + bytes(bad) + frames[2] + frames[3])
    assert out == [frames[0][3:-1], frames[2][3:-1], frames[3][3:-1]]
    assert dec.stats.bad_checksum == 1 and dec.stats.resyncs == 1
    bad[1] ^= 0x40                                  # length 0x404C: impossible
    dec = P.FrameDecoder()
    out = dec.feed(frames[0] + bytes(bad) + frames[2] + frames[3])
    assert len(out) == 3 and dec.stats.bad_length == 1


def test_reset_drops_a_partial_frame():
    f = P.encode_packet(A1, 1, 0, [1], [2])
    dec = P.FrameDecoder()
    assert dec.feed(f[:7]) == [] and dec.pending == 7
    dec.reset()
    assert dec.stats.truncated == 1 and dec.pending == 0
    assert dec.feed(f) == [f[3:-1]]


# ----------------------------------------------------------------------------- timing

def test_samples_are_placed_by_the_sensor_timestamps():
    data, x, y, t_us = _stream(n_frames=10, k=20, dt_us=2000, t0=123_000)
    dec = P.Decoder()
    t, dx, dy = _cat(_decode_all(dec, data))
    assert_array_equal(t, t_us / 1e6)              # exact: 2000 us per sample
    assert_array_equal(dx, x) and assert_array_equal(dy, y)
    assert dec.sample_rate("0001") == 500.0
    assert dec.all_ended


def test_the_sample_interval_is_measured_not_assumed():
    rate = 501.476
    t_true = np.arange(400) / rate
    ts = np.rint(t_true * 1e6).astype(np.int64)
    frames = [P.encode_packet(A1, i, int(ts[20 * i]), np.full(20, 2048), np.full(20, 2048))
              for i in range(20)]
    dec = P.Decoder(nominal_rate=500.0)             # nominal 500, true 501.476
    t, _, _ = _cat(_decode_all(dec, b"".join(frames)))
    assert np.max(np.abs(t - t_true)) < 2e-6       # placed to within 2 us
    assert dec.sample_rate("0001") == pytest.approx(rate, rel=1e-5)


def test_the_first_frame_waits_for_the_interval():
    f0 = P.encode_packet(A1, 0, 0, np.arange(20), np.arange(20))
    f1 = P.encode_packet(A1, 1, 50_000, np.arange(20), np.arange(20))
    dec = P.Decoder(nominal_rate=500.0)
    assert dec.feed(f0) == []                      # held: 2000 us nominal, 2500 us true
    t, _, _ = _cat(dec.feed(f1))
    assert_array_equal(t, np.arange(40) * 2500.0 / 1e6)


def test_a_lone_frame_is_placed_at_the_nominal_rate_at_the_end():
    dec = P.Decoder(nominal_rate=400.0)
    assert dec.feed(P.encode_packet(A1, 0, 10, [1, 2, 3], [1, 2, 3])) == []
    t, _, _ = _cat(dec.flush())
    assert_array_equal(t, (10 + np.arange(3) * 2500.0) / 1e6)


def test_timestamps_wrap_at_32_bits():
    t0 = 2**32 - 5 * 40000 - 123
    data, x, y, t_us = _stream(n_frames=12, t0=t0)
    t, _, _ = _cat(_decode_all(P.Decoder(), data))
    assert_array_equal(t, t_us / 1e6)              # unwrapped: beyond 4294.967296 s
    assert t[-1] > 2**32 / 1e6 and np.all(np.diff(t) > 0)


def test_lost_frames_are_counted_from_sequence_gaps_across_the_wrap():
    data, *_ = _stream(n_frames=40, seq0=65520)
    frames = P.FrameDecoder().feed(data)
    drop = {3, 15, 16, 17, 30}                     # seq 65523, 65535, 0, 1, 14
    kept = b"".join(P.encode_frame(f) for i, f in enumerate(frames) if i not in drop)
    dec = P.Decoder()
    t, _, _ = _cat(_decode_all(dec, kept))
    assert dec.stats().lost_frames == 5
    assert len(t) == (40 - 5) * 20 and np.all(np.diff(t) > 0)


def test_duplicates_and_replays_are_dropped():
    data, x, y, t_us = _stream(n_frames=20, eos=False)
    frames = [P.encode_frame(f) for f in P.FrameDecoder().feed(data)]
    # frame 5 twice, frame 3 late, then the whole stream again from the start (a replay)
    wire = frames[:6] + [frames[5], frames[3]] + frames[6:12] + frames + []
    dec = P.Decoder()
    t, dx, _ = _cat(_decode_all(dec, b"".join(wire)))
    assert_array_equal(t, t_us / 1e6) and assert_array_equal(dx, x)
    s = dec.stats()
    assert s.lost_frames == 0 and s.stale_frames == 2 + 12
    assert s.duplicate_samples == (2 + 12) * 20


def test_overlapping_samples_of_a_late_timestamp_are_dropped():
    f0 = P.encode_packet(A1, 0, 0, np.arange(10), np.arange(10))
    f1 = P.encode_packet(A1, 1, 20000, np.arange(10), np.arange(10))
    f2 = P.encode_packet(A1, 2, 35000, np.arange(10), np.arange(10))  # 5 ms early
    dec = P.Decoder()
    t, x, _ = _cat(_decode_all(dec, f0 + f1 + f2))
    dt = dec.sources["0001"].dt_us                  # (20000 + 15000) / 20 us
    assert dt == 1750.0
    assert np.all(np.diff(t) > 0)
    t2 = 35000 + np.arange(10) * dt                 # f2's samples; those <= 38000 us go
    n_old = int((t2 <= 38000).sum())
    assert n_old == 2 and len(t) == 30 - n_old
    assert dec.stats().duplicate_samples == n_old
    assert_array_equal(t[-8:], t2[n_old:] / 1e6) and assert_array_equal(x[-8:], np.arange(2, 10))


def test_one_pipeline_per_source_address():
    d1, x1, _, t1 = _stream(n_frames=10, addr=A1, seed=1, dt_us=2000)
    d2, x2, _, t2 = _stream(n_frames=10, addr=A64, seed=2, dt_us=2500, t0=777)
    f1, f2 = P.FrameDecoder().feed(d1), P.FrameDecoder().feed(d2)
    mixed = b"".join(P.encode_frame(f) for pair in zip(f1, f2) for f in pair)
    dec = P.Decoder()
    blocks = _decode_all(dec, mixed)
    ta, xa, _ = _cat(blocks, "0001")
    tb, xb, _ = _cat(blocks, "0013A20040A1B2C3")
    assert_array_equal(ta, t1 / 1e6) and assert_array_equal(xa, x1)
    assert_array_equal(tb, t2 / 1e6) and assert_array_equal(xb, x2)
    assert dec.all_ended and set(dec.source_stats()) == {"0001", "0013A20040A1B2C3"}


def test_other_api_frames_and_foreign_payloads_are_counted_not_fatal():
    modem_status = P.encode_frame(bytes([0x8A, 0x00]))
    foreign = P.encode_frame(P.encode_rx(A1, b"hello"))
    good = P.encode_packet(A1, 0, 0, [1], [2])
    dec = P.Decoder()
    dec.feed(modem_status + foreign + good)
    assert dec.other_frames == 1 and dec.bad_frames == 1 and dec.stats().frames == 1


# ----------------------------------------------------------------------------- text lines

def test_text_lines_in_any_chunks():
    text = (b"# comment\nt a_t a_n\n0.000 0.1 9.8\n0.002,0.2,9.7\n\n0.004 ;0.3; 9.6\n"
            b"garbage line\n0.004 1 1\n0.006 0.4 9.5\nend\n")
    for step in (1, 3, len(text)):
        dec = P.TextDecoder()
        blocks = [b for i in range(0, len(text), step) for b in dec.feed(text[i:i + step])]
        t, a, n = _cat(blocks)
        assert_array_equal(t, [0.0, 0.002, 0.004, 0.006])
        assert_array_equal(a, [0.1, 0.2, 0.3, 0.4]) and assert_array_equal(n, [9.8, 9.7, 9.6,
                                                                                9.5])
        assert dec.bad_lines == 1 and dec.duplicate_samples == 1 and dec.header_lines == 1
        assert dec.all_ended


def test_text_lines_round_trip_exactly():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.001, 0.003, 50))
    a, n = rng.normal(0, 3, 50), rng.normal(9.8, 1, 50)
    got = _cat(P.TextDecoder().feed(P.encode_text_lines(t, a, n)))
    for g, e in zip(got, (t, a, n)):
        assert_array_equal(g, e)


# ----------------------------------------------------------------------------- properties

@st.composite
def frame_streams(draw):
    """A valid stream of sensor frames (random sources, seqs, timestamps, sizes) and its
    frame data list."""
    escaped = draw(st.booleans())
    n = draw(st.integers(1, 12))
    frames = []
    for _ in range(n):
        wide = draw(st.booleans())
        addr = draw(st.binary(min_size=8 if wide else 2, max_size=8 if wide else 2))
        k = draw(st.integers(0, P.MAX_SAMPLES))
        x = draw(st.lists(st.integers(0, 4095), min_size=k, max_size=k))
        y = draw(st.lists(st.integers(0, 4095), min_size=k, max_size=k))
        seq = draw(st.integers(0, 65535))
        ts = draw(st.integers(0, 2**32 - 1))
        frames.append(P.encode_rx(addr, P.encode_payload(seq, ts, x, y),
                                  rssi=draw(st.integers(0, 255))))
    return escaped, frames


def _chunks(data, cuts):
    idx = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0] + idx, idx + [len(data)])]


@PROP
@given(frame_streams(), st.lists(st.integers(0, 10**6), max_size=30))
def test_any_chunking_of_a_valid_stream_decodes_to_the_same_frames(stream, cuts):
    escaped, frames = stream
    data = b"".join(P.encode_frame(f, escaped) for f in frames)
    dec = P.FrameDecoder(escaped)
    out = [f for c in _chunks(data, cuts) for f in dec.feed(c)]
    assert out == frames
    assert dec.stats.frames == len(frames) and dec.stats.bad_checksum == 0
    assert dec.stats.resyncs == 0 and dec.pending == 0


@PROP
@given(st.booleans(), st.integers(1, 8), st.integers(0, 5), st.lists(st.integers(0, 10**6),
                                                                     max_size=20))
def test_any_chunking_gives_the_same_samples(escaped, n_frames, seed, cuts):
    data, x, y, t_us = _stream(n_frames=n_frames, k=7, escaped=escaped, seed=seed,
                               t0=2**32 - 30000)
    whole = _cat(_decode_all(P.Decoder(escaped), data))
    dec = P.Decoder(escaped)
    parts = [b for c in _chunks(data, cuts) for b in dec.feed(c)] + dec.flush()
    for a, b in zip(whole, _cat(parts)):
        assert_array_equal(a, b)
    assert_array_equal(whole[0], t_us / 1e6) and assert_array_equal(whole[1], x)


@PROP
@given(st.binary(max_size=3000), st.booleans(), st.lists(st.integers(0, 10**6), max_size=20))
def test_random_bytes_never_raise(data, escaped, cuts):
    dec = P.Decoder(escaped)
    for c in _chunks(data, cuts):
        for b in dec.feed(c):
            assert np.all(np.diff(b.t) > 0)
    dec.flush()
    s = dec.stats()
    assert s.bytes == len(data) and min(s.frames, s.bad_checksum, s.resyncs) >= 0
    text = P.TextDecoder()
    for c in _chunks(data, cuts):
        text.feed(c)
    text.flush()


@PROP
@given(frame_streams(), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)),
                                 min_size=1, max_size=10),
       st.binary(max_size=40), st.lists(st.integers(0, 10**6), max_size=10))
def test_damaged_streams_never_raise(stream, flips, junk, cuts):
    """Bits flipped anywhere, junk inserted: no exception, and each source's times still
    strictly increase. (Two flips can cancel in the checksum, so nothing more is promised.)"""
    escaped, frames = stream
    data = bytearray(b"".join(P.encode_frame(f, escaped) for f in frames))
    for pos, bit in flips:
        data[pos % len(data)] ^= 1 << bit
    data[len(data) // 2:len(data) // 2] = junk
    dec = P.Decoder(escaped)
    last = {}
    for c in _chunks(bytes(data), cuts):
        for b in dec.feed(c) + dec.flush():
            assert np.all(np.diff(b.t) > 0) and b.t[0] > last.get(b.source, -np.inf)
            last[b.source] = b.t[-1]


@PROP
@given(frame_streams(), st.data(), st.lists(st.integers(0, 10**6), max_size=10))
def test_a_single_bit_flip_is_always_caught(stream, data, cuts):
    """One bit flipped in the frame data or checksum of one frame: that frame is counted as
    a bad checksum and every other frame still decodes (both API modes)."""
    escaped, frames = stream
    k = data.draw(st.integers(0, len(frames) - 1))
    bit = data.draw(st.integers(0, 8 * (len(frames[k]) + 1) - 1))
    wire = []
    for i, f in enumerate(frames):
        body = bytearray(P.encode_frame(f)[1:])          # length, frame data, checksum
        if i == k:
            body[2 + bit // 8] ^= 1 << (bit % 8)
        wire.append(bytes([P.START]) + (P.escape(bytes(body)) if escaped else bytes(body)))
    dec = P.FrameDecoder(escaped)
    out = [f for c in _chunks(b"".join(wire), cuts) for f in dec.feed(c)]
    if k == len(frames) - 1 and not escaped:
        out += dec.feed(bytes([P.START]))                # mode 1 peeks at the next byte
    assert out == frames[:k] + frames[k + 1:]
    assert dec.stats.bad_checksum == 1


# -- what the 8-bit checksum cannot see -----------------------------------------------------------

def test_frames_damaged_past_the_checksum_are_dropped_not_believed():
    """Payload bytes replaced and the checksum made to fit (one damaged frame in 256 fits by
    chance): a frame whose samples no arm gives, or whose time stamp contradicts its sequence
    number, is dropped and counted; the frames after it are all kept (before, a stamp thrown
    ahead made every later sample 'not newer' and lost it)."""
    from pendulum_id.live.emulate import EmulatorOptions, Playback
    from pendulum_id.sim.simulate import SimulationConfig, simulate
    rec, _ = simulate(SimulationConfig(rate=500.0, duration=20.0, noise=0.03, seed=2))
    frames = [f for _, f in Playback(rec, EmulatorOptions(frame_samples=20))]
    rng = np.random.default_rng(5)
    damaged = list(frames)
    hit = sorted(rng.choice(np.arange(20, len(frames) - 1), 12, replace=False))
    for k, i in enumerate(hit):
        data = bytearray(P.FrameDecoder().feed(frames[i])[0])
        pay = 1 + 2 + 2                     # API id, address (16 bit), RSSI, options
        if k % 2 == 0:                      # the samples: random bytes
            data[pay + 7:] = rng.integers(0, 256, len(data) - pay - 7, dtype=np.uint8).tobytes()
            data[pay + 7::2] = bytes(b & 0x0F for b in data[pay + 7::2])   # counts <= 4095
        else:                               # the time stamp thrown 20 min ahead
            ts = int.from_bytes(data[pay + 2:pay + 6], "big") + 1_200_000_000
            data[pay + 2:pay + 6] = (ts % (1 << 32)).to_bytes(4, "big")
        damaged[i] = P.encode_frame(bytes(data))
    clean_dec, bad_dec = P.Decoder(), P.Decoder()
    clean = [b for f in frames for b in clean_dec.feed(f)] + clean_dec.flush()
    got = [b for f in damaged for b in bad_dec.feed(f)] + bad_dec.flush()
    st = bad_dec.stats()
    assert st.bad_checksum == 0                     # the checksum saw nothing
    assert st.implausible_frames == len(hit)
    assert st.duplicate_samples == 0 and st.lost_frames == len(hit)
    t_clean = np.concatenate([b.t for b in clean])
    t_got = np.concatenate([b.t for b in got])
    assert len(t_got) == len(t_clean) - 20 * len(hit)
    kept = np.isin(t_clean, t_got)
    assert_array_equal(np.concatenate([b.x for b in got]),
                       np.concatenate([b.x for b in clean])[kept])
