"""The emulator (``pendulum_id.live.emulate``): the frames it makes from a recording, pacing,
--drop/--corrupt/--seed/--loop, the TCP server (each client from the start) and the pty,
in-process on real sockets and a real pty; its command line."""

from __future__ import annotations

import contextlib
import io
import json
import os
import select
import socket
import threading
import time

import numpy as np
import pytest
from conftest import run_main
from numpy.testing import assert_array_equal

from pendulum_id.cli import main
from pendulum_id.core import physics
from pendulum_id.core.errors import ParameterError
from pendulum_id.core.recording import Recording
from pendulum_id.io.readers import read_recording
from pendulum_id.live import protocol as P
from pendulum_id.live.emulate import (
    Emulator,
    EmulatorOptions,
    Playback,
    parse_hostport,
    play,
)
from pendulum_id.sim.simulate import SimulationConfig, simulate, write_csv


@pytest.fixture(scope="module")
def rec():
    """4 s at 500 Hz with noise, seeded."""
    r, _ = simulate(SimulationConfig(rate=500.0, duration=4.0, noise=0.03, seed=3))
    return r


def _bytes(pb):
    return b"".join(d for _, d in pb)


def _decode(data, escaped=False):
    dec = P.Decoder(escaped)
    blocks = dec.feed(data) + dec.flush()
    t = np.concatenate([b.t for b in blocks])
    x = np.concatenate([b.x for b in blocks])
    y = np.concatenate([b.y for b in blocks])
    return dec, t, x, y




# ----------------------------------------------------------------------------- frames

def test_frames_carry_the_quantised_samples_and_their_timestamps(rec):
    pb = Playback(rec, EmulatorOptions(frame_samples=20))
    frames = P.FrameDecoder().feed(_bytes(pb))
    packets = [P.parse_rx(f) for f in frames]
    assert len(packets) == -(-len(rec) // 20) + 1 and packets[-1].eos
    assert [p.seq for p in packets] == list(range(len(packets)))
    ts = np.rint(rec.t * 1e6).astype(np.int64)
    assert [p.timestamp for p in packets[:-1]] == ts[::20].tolist()
    assert packets[-1].timestamp == ts[-1] + 2000
    x = np.concatenate([p.x for p in packets])
    assert_array_equal(x, physics.acceleration_to_counts(rec.a_t))
    assert all(len(f) <= 5 + P.MAX_PAYLOAD for f in frames)
    dec, t, _, y = _decode(_bytes(Playback(rec, EmulatorOptions())))
    assert_array_equal(t, ts / 1e6) and assert_array_equal(y, physics.acceleration_to_counts(rec.a_n))


def test_a_counts_file_is_played_back_exactly(tmp_path, rec):
    path = tmp_path / "counts.csv"
    write_csv(rec, path, counts=True)
    back = read_recording(path)
    pb = Playback(back, EmulatorOptions(frame_samples=23))
    _, _, x, y = _decode(_bytes(pb))
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    assert_array_equal(x, raw[:, 1]) and assert_array_equal(y, raw[:, 2])


def test_drop_and_corrupt_rates_and_what_is_reported(rec):
    opts = EmulatorOptions(drop=0.1, corrupt=0.05, seed=11, frame_samples=1)
    pb = Playback(rec, opts)
    data = _bytes(pb)
    st = pb.stats
    n = st.frames
    assert n == len(rec)
    for k, p in ((st.dropped, 0.1), (st.corrupted, 0.9 * 0.05)):
        sd = np.sqrt(n * p * (1 - p))
        assert abs(k - n * p) < 4 * sd, (k, n * p)
    dec, t, _, _ = _decode(data)
    s = dec.stats()
    assert s.bad_checksum == st.corrupted            # every flipped bit is caught
    assert s.lost_frames == st.missing               # ... and each missing frame counted
    assert st.missing == st.dropped + st.corrupted - pb_leading(opts, rec)


def pb_leading(opts, rec):
    """Frames dropped or corrupted before the first intact one (not detectable)."""
    rng = np.random.default_rng(opts.seed)
    k = 0
    while True:
        u = rng.random(3)
        if u[0] >= opts.drop and u[1] >= opts.corrupt:
            return k
        k += 1


def test_the_seed_makes_playback_reproducible(rec):
    a = _bytes(Playback(rec, EmulatorOptions(drop=0.05, corrupt=0.05, seed=5)))
    b = _bytes(Playback(rec, EmulatorOptions(drop=0.05, corrupt=0.05, seed=5)))
    c = _bytes(Playback(rec, EmulatorOptions(drop=0.05, corrupt=0.05, seed=6)))
    assert a == b and a != c


def test_corrupt_flips_exactly_one_bit_of_the_checksummed_part(rec):
    clean = P.FrameDecoder().feed(_bytes(Playback(rec, EmulatorOptions())))
    pb = Playback(rec, EmulatorOptions(corrupt=1.0, seed=2))
    dirty = [d for _, d in pb][:-1]
    assert pb.stats.corrupted == len(clean) - 1
    for f, d in zip(clean, dirty):
        good = P.encode_frame(f)
        assert len(d) == len(good) and d[:3] == good[:3]
        diff = np.unpackbits(np.frombuffer(bytes(a ^ b for a, b in zip(good, d)), np.uint8))
        assert diff.sum() == 1
        assert P.FrameDecoder().feed(d) == []


def test_escaped_mode_and_the_clock_offset_wrap(rec):
    off = 2**32 - 1_000_000                          # the sensor clock wraps after 1 s
    data = _bytes(Playback(rec, EmulatorOptions(escaped=True, clock_offset_us=off)))
    plain = _bytes(Playback(rec, EmulatorOptions(clock_offset_us=off)))
    assert len(data) > len(plain)                    # escapes were inserted
    assert data.count(0x7E) == len(P.FrameDecoder().feed(plain))   # 0x7E: delimiters only
    dec, t, _, _ = _decode(data, escaped=True)
    ts = np.rint(rec.t * 1e6).astype(np.int64) + off
    assert_array_equal(t, ts / 1e6) and dec.all_ended


def test_loop_continues_seq_and_time(rec):
    pb = Playback(rec, EmulatorOptions(loop=True, frame_samples=23))
    it = iter(pb)
    n = -(-len(rec) // 23)
    items = [next(it) for _ in range(2 * n + 5)]
    dues = [d for d, _ in items]
    assert np.all(np.diff(dues) > 0)
    dec, t, _, _ = _decode(b"".join(d for _, d in items))
    assert np.all(np.diff(t) > 0) and dec.stats().lost_frames == 0
    assert t[-1] > 2 * rec.duration and not dec.all_ended
    period = rec.duration + 0.002
    assert t[n * 23] == pytest.approx(period, abs=1e-6)


def test_several_sensors_and_64_bit_addresses(rec):
    data = _bytes(Playback(rec, EmulatorOptions(sensors=3, address="0013A20040000001")))
    dec = P.Decoder()
    blocks = dec.feed(data)
    assert set(dec.sources) == {"0013A20040000001", "0013A20040000002", "0013A20040000003"}
    for src in dec.sources:
        assert sum(len(b) for b in blocks if b.source == src) == len(rec)
    assert dec.all_ended


def test_text_format(rec):
    data = _bytes(Playback(rec, EmulatorOptions(fmt="text")))
    dec = P.TextDecoder()
    blocks = dec.feed(data)
    assert_array_equal(np.concatenate([b.t for b in blocks]), rec.t)
    assert_array_equal(np.concatenate([b.y for b in blocks]), rec.a_n)
    assert dec.all_ended


def test_options_are_checked():
    for kw, msg in (({"drop": 1.5}, "drop must be in"), ({"speed": -1}, "speed"),
                    ({"frame_samples": 24}, "frame samples"), ({"address": "xyz"}, "hex"),
                    ({"sensors": 2, "address": "FFFF"}, "do not fit"),
                    ({"fmt": "text", "sensors": 2}, "one sensor")):
        with pytest.raises(ParameterError, match=msg):
            EmulatorOptions(**kw)
    assert parse_hostport("127.0.0.1:0") == ("127.0.0.1", 0)
    assert parse_hostport("[::1]:5000") == ("::1", 5000)
    assert parse_hostport(":7") == ("127.0.0.1", 7)
    with pytest.raises(ParameterError):
        parse_hostport("localhost")


# ----------------------------------------------------------------------------- pacing

def test_play_keeps_the_recordings_pace_times_speed():
    t = np.arange(1001) / 500.0                      # 2 s
    r = Recording(t, np.zeros_like(t), np.full_like(t, 9.80665), 500.0)
    got = []
    stamps = []

    def write(data):
        got.append(data)
        stamps.append(time.perf_counter())
    t0 = time.perf_counter()
    play(Playback(r, EmulatorOptions(frame_samples=20)), write, speed=10.0)
    elapsed = time.perf_counter() - t0
    assert 0.19 <= elapsed <= 0.6                    # 2.002 s / 10 (slack for load)
    dec, tt, _, _ = _decode(b"".join(got))
    assert len(tt) == 1001
    # the first frame is due when its 20th sample is taken: 38 ms / 10
    assert stamps[0] - t0 == pytest.approx(0.0038, abs=0.05)


# ----------------------------------------------------------------------------- servers

def _recv_all(sock, timeout=10.0):
    sock.settimeout(timeout)
    chunks = []
    while True:
        b = sock.recv(65536)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


@contextlib.contextmanager
def serving(emu):
    """``emu`` serving TCP on a free port in a thread: yields (port, thread); at the end waits
    for it to finish its clients, and stops it if it has not."""
    ready = threading.Event()
    th = threading.Thread(target=emu.serve_tcp, args=("127.0.0.1", 0), kwargs={"ready": ready.set})
    th.start()
    try:
        assert ready.wait(5)
        yield emu.address[1], th
    finally:
        th.join(10)
        emu.stop.set()
        th.join(5)


def test_tcp_server_gives_each_client_the_stream_from_the_start(rec):
    emu = Emulator(rec, EmulatorOptions(speed=0), out=io.StringIO(), clients=2)
    with serving(emu) as (port, th):
        with socket.create_connection(("127.0.0.1", port)) as a:
            first = _recv_all(a)
        with socket.create_connection(("127.0.0.1", port)) as b:
            second = _recv_all(b)
    assert not th.is_alive()
    assert first == second == _bytes(Playback(rec, EmulatorOptions()))
    assert [s.eos_sent for s in emu.results] == [True, True]
    log = emu.out.getvalue()
    assert f"listening on 127.0.0.1:{port}" in log and log.count("end of stream sent") == 2


def test_tcp_client_going_away_is_survived(rec):
    emu = Emulator(rec, EmulatorOptions(speed=1.0), out=io.StringIO(), clients=2)
    with serving(emu) as (port, th):
        a = socket.create_connection(("127.0.0.1", port))
        a.settimeout(5)
        assert a.recv(100)                           # the first frames arrive
        a.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        a.close()                                    # reset: the server's writes fail
        deadline = time.monotonic() + 5
        while not emu.results and time.monotonic() < deadline:
            time.sleep(0.02)
        assert emu.results and emu.results[0].disconnected and not emu.results[0].eos_sent
        emu.options.speed = 0                        # the next client: as fast as it goes
        with socket.create_connection(("127.0.0.1", port)) as b:
            data = _recv_all(b)
    dec, t, _, _ = _decode(data)
    assert len(t) == len(rec) and dec.all_ended


def test_pty_serves_a_reader_from_the_start(rec):
    emu = Emulator(rec, EmulatorOptions(speed=0), out=io.StringIO(), clients=1)
    ready = threading.Event()
    th = threading.Thread(target=emu.serve_pty, kwargs={"ready": ready.set})
    th.start()
    fd = None
    try:
        assert ready.wait(5)
        assert emu.pty_path.startswith("/dev/")
        fd = os.open(emu.pty_path, os.O_RDWR | os.O_NOCTTY)
        chunks, dec, deadline = [], P.Decoder(), time.monotonic() + 10
        while not dec.all_ended and time.monotonic() < deadline:
            r, _, _ = select.select([fd], [], [], 0.2)
            if r:
                data = os.read(fd, 65536)
                chunks.append(data)
                dec.feed(data)
    finally:
        if fd is not None:
            os.close(fd)
        th.join(10)
        emu.stop.set()
    assert not th.is_alive()
    assert b"".join(chunks) == _bytes(Playback(rec, EmulatorOptions()))
    assert emu.results[0].eos_sent


# ----------------------------------------------------------------------------- command line

def test_cli_needs_a_recording_or_simulate(tmp_path):
    rc, out, err = run_main(["emulate", "--serve", "127.0.0.1:0"])
    assert rc == 2 and "give a recording REC or --simulate" in err
    rc, out, err = run_main(["emulate", tmp_path / "missing.csv", "--serve", "127.0.0.1:0"])
    assert rc == 2 and "missing.csv: no such file" in err
    rc, out, err = run_main(["emulate", "--simulate", "--serve", "127.0.0.1:0", "--drop", "2"])
    assert rc == 2 and "drop must be in [0, 1]" in err
    rc, out, err = run_main(["emulate", "--simulate", "--serve", "nowhere"])
    assert rc == 2 and "HOST:PORT" in err
    for e in (err,):
        assert "Traceback" not in e and e.count("\n") == 1


def test_cli_emulate_serves_a_simulation_and_writes_its_json(tmp_path):
    """In-process: a thread connects once the server prints its port."""
    out_json = tmp_path / "emu.json"
    buf = io.StringIO()
    result = {}

    def client():
        deadline = time.monotonic() + 20
        while "listening on" not in buf.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)
        port = int(buf.getvalue().split("listening on 127.0.0.1:")[1].split()[0])
        with socket.create_connection(("127.0.0.1", port)) as s:
            result["data"] = _recv_all(s)
    th = threading.Thread(target=client)
    th.start()
    with contextlib.redirect_stdout(buf):
        rc = main(["emulate", "--simulate", "--duration", "3", "--rate", "500", "--seed", "4",
                   "--serve", "127.0.0.1:0", "--speed", "0", "--clients", "1",
                   "--drop", "0.05", "--json", str(out_json)])
    th.join(10)
    assert rc == 0
    d = json.loads(out_json.read_text())
    c = d["clients"][0]
    assert c["eos_sent"] and c["frames"] == 76 and d["total"]["dropped"] == c["dropped"] > 0
    dec, t, _, _ = _decode(result["data"])
    assert dec.stats().lost_frames == c["missing"]
    assert "total: 1 client(s), 76 frames" in buf.getvalue()
