"""Live analysis (``pendulum_id.live.session``, ``pendulum_id.live.link``): the session against the batch
``analyze``, the outputs as they are written, the update hook, the link with reconnection
and backoff; and the acceptance runs of issue 5 as real processes (``pendulum-id emulate``
over TCP and on a pty, ``pendulum-id live``): equality with ``analyze`` on the same quantised
samples, a lossy link, a cut link, Ctrl-C.

Every recording is simulated with a fixed seed. Child processes get timeouts and are killed
at the end of each test.
"""

from __future__ import annotations

import dataclasses
import io
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_main
from numpy.testing import assert_allclose, assert_array_equal

from pendulum_id import AnalysisConfig, analyze
from pendulum_id.cli import build_parser
from pendulum_id.cli.options import analysis_config as _analysis_config
from pendulum_id.core import physics
from pendulum_id.core.errors import ParameterError
from pendulum_id.core.recording import Recording
from pendulum_id.io.readers import read_recording
from pendulum_id.io.sinks import ANGLE_HEADER
from pendulum_id.live.emulate import Emulator, EmulatorOptions, Playback
from pendulum_id.live.link import Link, LinkError, LinkLost
from pendulum_id.live.session import LINK_KEYS, LiveSession, run_session
from pendulum_id.sim.simulate import SimulationConfig, simulate, write_csv

METHODS = ("improved", "paper")   # the methods for specific force (a live XBee link)

RADIUS = 0.42
CLI = [sys.executable, "-m", "pendulum_id.cli"]
TIMEOUT = 60


# ----------------------------------------------------------------------------- helpers

def config(rate: float) -> AnalysisConfig:
    """The paper's method: its streamed course is the batch course, row for row."""
    return AnalysisConfig(sample_rate=rate, radius=RADIUS, method="paper")




def quantised_recording(rate=500.0, duration=30.0, seed=21, **kw):
    """A simulated recording whose times are whole microseconds and whose accelerations are
    what the sensor's counts give back: exactly what ``emulate`` puts on the wire."""
    rec, truth = simulate(SimulationConfig(rate=rate, duration=duration, noise=0.03, seed=seed,
                                           **kw))
    ts = np.rint(rec.t * 1e6).astype(np.int64)
    a_t, a_n = (physics.counts_to_acceleration(physics.acceleration_to_counts(a))
                for a in (rec.a_t, rec.a_n))
    return Recording(ts / 1e6, a_t, a_n, rate, dict(rec.meta)), truth


def counts_file(path: Path, rec: Recording) -> Path:
    """The counts CSV of ``rec`` (t = the sensor timestamps / 1e6, X and Y counts)."""
    write_csv(rec, path, counts=True)
    return path


def feed_in_chunks(session, data, seed=0, sizes=(1, 7, 64, 500, 4096)):
    rng = np.random.default_rng(seed)
    i = 0
    while i < len(data):
        n = int(rng.choice(sizes))
        session.feed_bytes(data[i:i + n])
        i += n


def assert_same_identification(a: dict, b: dict, tol=1e-9):
    """Amplitudes, periods and delta of two JSON results agree within ``tol``."""
    assert len(a["amplitudes"]) == len(b["amplitudes"]) > 10
    for key in ("t", "angle_deg"):
        assert_allclose([x[key] for x in a["amplitudes"]], [x[key] for x in b["amplitudes"]],
                        rtol=0, atol=tol)
    assert len(a["periods"]) == len(b["periods"]) > 5
    for key in ("t", "period_s", "delta_per_s"):
        assert_allclose([x[key] for x in a["periods"]], [x[key] for x in b["periods"]],
                        rtol=0, atol=tol)
    for key in ("period_s", "omega1_rad_s", "delta_per_s"):
        for side in ("left", "right", "average"):
            assert a[key][side] == pytest.approx(b[key][side], abs=tol, rel=0)


def amplitude_errors_deg(result_json: dict, truth, min_deg=10.0):
    """Identified minus true amplitude (deg) for every true amplitude >= ``min_deg``, and the
    number of those found (matched within 0.1 s)."""
    tt, ta = truth.turning_points[:, 0], np.degrees(truth.turning_points[:, 1])
    errs = []
    for a in result_json["amplitudes"]:
        i = int(np.argmin(np.abs(tt - a["t"])))
        if abs(tt[i] - a["t"]) < 0.1 and abs(ta[i]) >= min_deg:
            errs.append(a["angle_deg"] - ta[i])
    return np.array(errs), int((np.abs(ta) >= min_deg).sum())


def angle_times(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, usecols=0, ndmin=1)


class Children:
    """Child processes of a test, with their stdout/stderr in files; all killed at the end."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.procs: list[subprocess.Popen] = []

    def start(self, name: str, *args) -> subprocess.Popen:
        out = open(self.folder / f"{name}.out", "w")
        err = open(self.folder / f"{name}.err", "w")
        p = subprocess.Popen(CLI + [str(a) for a in args], stdout=out, stderr=err,
                             cwd=self.folder)
        out.close()
        err.close()
        p.name = name
        self.procs.append(p)
        return p

    def text(self, name: str, stream: str = "out") -> str:
        return (self.folder / f"{name}.{stream}").read_text()

    def wait_for(self, name: str, pattern: str, timeout: float = 20.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = re.search(pattern, self.text(name))
            if m:
                return m
            p = next(p for p in self.procs if p.name == name)
            if p.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{name}: no {pattern!r} in its output: {self.text(name)!r} "
                             f"{self.text(name, 'err')!r}")

    def finish(self, p: subprocess.Popen, timeout: float = TIMEOUT) -> int:
        try:
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
            raise AssertionError(f"{p.name} did not finish within {timeout} s: "
                                 f"{self.text(p.name)!r} {self.text(p.name, 'err')!r}")

    def kill_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(10)


@pytest.fixture
def children(tmp_path):
    c = Children(tmp_path)
    yield c
    c.kill_all()


def wait_rows(path: Path, min_t: float, timeout: float = 20.0) -> None:
    """Wait until the angle file being written holds a row beyond ``min_t`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            lines = path.read_text().splitlines()
            if len(lines) > 2 and lines[-2].split(",")[0] and float(lines[-2].split(",")[0]) > min_t:
                return
        time.sleep(0.02)
    raise AssertionError(f"{path}: no row beyond {min_t} s")


@pytest.fixture(scope="module")
def q500(tmp_path_factory):
    """The quantised 30 s recording at 500 Hz, its counts file, and analyze's result on it."""
    d = tmp_path_factory.mktemp("q500")
    rec, truth = quantised_recording()
    path = counts_file(d / "counts.csv", rec)
    out = {"rec": read_recording(path), "path": path, "truth": truth}
    for method in METHODS:
        rc, _, err = run_main(["analyze", path, "--radius", RADIUS, "--method", method,
                               "--json", d / f"{method}.json", "--angle-out",
                               d / f"{method}.csv", "-q"])
        assert rc == 0, err
        out[method] = {"json": json.loads((d / f"{method}.json").read_text()),
                       "angle": (d / f"{method}.csv").read_text()}
    out.update(out["paper"])                # the default of these tests: the paper's method
    return out


# ----------------------------------------------------------------------------- the session

def test_session_equals_analyze_for_any_chunking(q500, tmp_path):
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions()))
    for seed in (0, 1):
        angle = tmp_path / f"angle{seed}.csv"
        raw = tmp_path / f"raw{seed}.csv"
        s = LiveSession(config, angle_out=str(angle), raw_out=str(raw))
        feed_in_chunks(s, data, seed)
        assert s.ended
        doc = s.finish()
        assert_same_identification(doc, q500["json"], tol=0.0)       # identical, in fact
        assert angle.read_text() == q500["angle"]
        assert_array_equal(np.loadtxt(raw, delimiter=",", skiprows=1),
                           np.loadtxt(q500["path"], delimiter=",", skiprows=1))
        assert list(doc["link"])[:6] == list(LINK_KEYS)
        assert doc["link"]["samples"] == len(q500["rec"]) and doc["link"]["lost_frames"] == 0
        assert doc["live"]["ended"] == "end of stream" and doc["source_address"] == "0001"


def test_escaped_frames_and_64_bit_address(q500):
    opts = EmulatorOptions(escaped=True, address="0013A200400A0B0C", frame_samples=23)
    data = b"".join(d for _, d in Playback(q500["rec"], opts))
    s = LiveSession(config, escaped=True)
    feed_in_chunks(s, data, 3)
    doc = s.finish()
    assert doc["source_address"] == "0013A200400A0B0C"
    assert_same_identification(doc, q500["json"], tol=0.0)


def test_text_protocol_equals_analyze(q500):
    rec = q500["rec"]
    data = b"".join(d for _, d in Playback(rec, EmulatorOptions(fmt="text")))
    s = LiveSession(config, protocol="text")
    feed_in_chunks(s, data, 4)
    doc = s.finish()
    batch = analyze(rec, config=config(rec.sample_rate)).to_dict()
    assert_same_identification(doc, batch, tol=0.0)


def test_two_sensors_two_pipelines_two_files(q500, tmp_path):
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions(sensors=2)))
    angle = tmp_path / "angle.csv"
    s = LiveSession(config, angle_out=str(angle))
    feed_in_chunks(s, data, 5)
    doc = s.finish()
    assert [x["address"] for x in doc["sources"]] == ["0001", "0002"]
    second = tmp_path / "angle.0002.csv"
    assert doc["sources"][1]["angle_out"] == str(second)
    assert angle.read_text() == second.read_text() == q500["angle"]
    assert_same_identification(doc["sources"][1]["result"], q500["json"], tol=0.0)
    assert doc["link"]["samples"] == 2 * len(q500["rec"])


def test_automatic_batch_grows_with_the_sensors_and_changes_no_result(q500, tmp_path):
    """batch="auto": 1 ms of sensor time per source (one sensor: frame by frame), at most
    1 s; the rows and the identification are those of frame-by-frame analysis."""
    from pendulum_id.live.session import AUTO_BATCH_MAX, AUTO_BATCH_PER_SOURCE
    now = [0.0]
    s = LiveSession(config, batch="auto", angle_out=str(tmp_path / "a.csv"),
                    clock=lambda: now[0])
    assert s.batch_s == AUTO_BATCH_PER_SOURCE == 0.001
    frames = [d for _, d in Playback(q500["rec"], EmulatorOptions(sensors=3))]
    analysed = []
    s.on_update.append(lambda src, rows, st: analysed.append(len(rows)))
    for f in frames:
        now[0] += 0.04 / 3
        s.feed_bytes(f)
    doc = s.finish()
    assert s.batch_s == pytest.approx(0.003) and doc["live"]["batch"] == "auto"
    # a 20-sample frame spans 38 ms > 3 ms: every frame of a source is analysed at once
    # (but a source's first, held until the second gives the sample interval, and the
    # end-of-stream frames)
    assert len(analysed) == len(frames) - 2 * 3
    for k, src in enumerate(doc["sources"]):
        path = tmp_path / ("a.csv" if k == 0 else f"a.{src['address']}.csv")
        assert path.read_text() == q500["angle"]
    assert_same_identification(doc["sources"][2]["result"], q500["json"], tol=0.0)
    many = LiveSession(config, batch="auto")
    many.tracks = {f"{k:04X}": None for k in range(5000)}
    assert many.batch_s == AUTO_BATCH_MAX == 1.0
    with pytest.raises(ValueError, match="batch must be a number >= 0 or 'auto', got 'soon'"):
        LiveSession(config, batch="soon")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["live", "--port", "loop://", "--radius", "0.4",
                                   "--batch", "-1"])


def test_times_at_the_papers_rate_come_from_the_timestamps():
    """501.476 Hz: timestamps are rounded to 1 us and the interval is measured; the live
    times stay within 2 us of the recording's and the identification agrees closely."""
    rec, _ = quantised_recording(rate=501.476, duration=20.0, seed=4)
    data = b"".join(d for _, d in Playback(rec, EmulatorOptions()))
    s = LiveSession(config)
    got = []
    s.on_update.append(lambda src, rows, st: got.append(rows[:, 0].copy()))
    feed_in_chunks(s, data, 6)
    doc = s.finish()
    assert doc["sample_rate_hz"] == pytest.approx(501.476, rel=1e-5)
    batch = analyze(rec, config=config(rec.sample_rate)).to_dict()
    # the same sample values at times < 2 us apart: the same amplitudes, times within 5 us
    a, b = doc["amplitudes"], batch["amplitudes"]
    assert len(a) == len(b) > 20
    assert_allclose([x["t"] for x in a], [x["t"] for x in b], rtol=0, atol=5e-6)
    assert_allclose([x["angle_deg"] for x in a], [x["angle_deg"] for x in b], rtol=0, atol=1e-9)
    for key in ("period_s", "delta_per_s"):
        assert doc[key]["average"] == pytest.approx(batch[key]["average"], rel=1e-4)
    t_rows = np.concatenate(got)
    assert np.all(np.diff(t_rows) > 0)


def test_the_angle_file_is_appended_and_flushed_as_it_goes(q500, tmp_path):
    now = [0.0]
    angle = tmp_path / "angle.csv"
    s = LiveSession(config, angle_out=str(angle), flush_interval=0.5, clock=lambda: now[0])
    produced = [0]
    s.on_update.append(lambda src, rows, st: produced.__setitem__(0, produced[0] + len(rows)))
    assert angle.read_text() == ANGLE_HEADER + "\n"        # created at once
    frames = [d for _, d in Playback(q500["rec"], EmulatorOptions())]
    in_sync_at, stale = 0.0, []
    for f in frames[:100]:
        now[0] += 0.04                                    # a frame every 40 ms
        s.feed_bytes(f)
        on_disk = len(angle.read_text().splitlines()) - 1
        assert on_disk <= produced[0]
        if on_disk == produced[0]:
            in_sync_at = now[0]
        stale.append(now[0] - in_sync_at)
    assert max(stale) <= 0.5 + 1e-9                       # never more than 0.5 s behind
    assert min(stale) == 0.0 and max(stale) > 0.0         # ... but it does wait
    now[0] += 0.5
    s.tick()                                              # no bytes: the flush is due
    assert len(angle.read_text().splitlines()) - 1 == produced[0] > 100
    immediate = LiveSession(config, angle_out=str(tmp_path / "b.csv"))   # default: at once
    for f in frames[:3]:
        immediate.feed_bytes(f)
    assert len((tmp_path / "b.csv").read_text().splitlines()) == 1 + 5   # 3 x 20 samples / 10
    s.finish()
    immediate.finish()


def test_update_hook_gets_every_row_and_a_status(q500):
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions()))
    s = LiveSession(config)
    seen, statuses = [], []

    def hook(source, rows, status):
        assert source == "0001" and rows.shape[1] == 5 and len(rows) >= 1
        seen.append(rows.copy())
        statuses.append(status)

    def broken(source, rows, status):
        raise RuntimeError("viewer bug")
    s.on_update += [hook, broken]
    feed_in_chunks(s, data, 7)
    doc = s.finish()
    assert_array_equal(np.vstack(seen), s.result.course.rows)
    last = statuses[-1]
    for key in ("t", "samples", "samples_per_s", "frames", "lost_frames", "bad_checksum",
                "amplitude_deg", "period_s", "delta_per_s", "mode", "state"):
        assert key in last
    assert last["period_s"] == pytest.approx(doc["period_s"]["average"], rel=0.05)
    assert last["samples"] == len(q500["rec"]) and last["ended"]
    assert s.callback_errors == len(seen) and "viewer bug" in s.callback_error
    assert doc["live"]["callback_errors"] == len(seen)


def test_status_line():
    rec, _ = quantised_recording(duration=10.0, seed=8)
    s = LiveSession(config)
    assert s.status_line().startswith("live: waiting for samples")
    pb = Playback(rec, EmulatorOptions(drop=0.05, corrupt=0.05, seed=8))
    feed_in_chunks(s, b"".join(d for _, d in pb), 8)
    line = s.status_line()
    st = s.status()
    assert re.search(r"amp [+-]\d+\.\d\d deg", line) and re.search(r"T 1\.2\d{3} s", line)
    assert re.search(r"delta -0\.\d{5} 1/s", line) and re.search(r"mode [012]", line)
    assert f"lost {pb.stats.missing}" in line and f"bad {pb.stats.corrupted}" in line
    assert "S/s" in line and st["lost_frames"] == pb.stats.missing
    s.finish()


@pytest.mark.parametrize("method", METHODS)
def test_the_method_is_passed_through(method):
    args = build_parser().parse_args(["live", "--port", "loop://", "--radius", "0.42",
                                      "--method", method])
    s = LiveSession(lambda rate: _analysis_config(args, rate))
    rec, _ = quantised_recording(duration=3.0, seed=9)
    s.feed_bytes(b"".join(d for _, d in Playback(rec, EmulatorOptions())))
    assert s.tracks["0001"].analyzer.config.method == method
    s.close()


# ----------------------------------------------------------------------------- the link

def test_loop_url_and_run_session_until_the_end_of_stream(q500):
    link = Link("loop://")
    link.open()
    frames = [d for _, d in Playback(q500["rec"], EmulatorOptions(frame_samples=23))]
    s = LiveSession(config)

    def writer():
        for i in range(0, len(frames), 50):
            link.write(b"".join(frames[i:i + 50]))
            time.sleep(0.001)
    th = threading.Thread(target=writer)
    th.start()
    reason = run_session(s, link, duration=30.0)
    th.join()
    link.close()
    assert reason == "end of stream"
    assert_same_identification(s.finish(), q500["json"], tol=0.0)


def test_open_retries_with_backoff_until_the_timeout():
    import serial
    now = [0.0]
    sleeps = []
    attempts = []

    def opener(url, **kw):
        attempts.append(now[0])
        raise serial.SerialException("could not open port: nothing there")

    def sleep(s):
        sleeps.append(s)
        now[0] += s
    link = Link("socket://127.0.0.1:9", reconnect_timeout=8.0, opener=opener, sleep=sleep,
                clock=lambda: now[0])
    with pytest.raises(LinkError, match="cannot open: could not open port"):
        link.open()
    # doubling from 50 ms, capped at 2 s, the last wait cut to the deadline
    assert sleeps == pytest.approx([0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 2.0, 2.0, 0.85])
    assert attempts == pytest.approx(np.concatenate([[0], np.cumsum(sleeps)]))
    with pytest.raises(LinkLost, match="not reopened within 8 s"):
        link.reconnect()


def test_reconnect_succeeds_when_the_port_comes_back():
    import serial
    now = [0.0]
    calls = []

    class Fake:
        def fileno(self):
            raise OSError

        def read(self, n):
            return b""

        def close(self):
            pass

    def opener(url, **kw):
        calls.append(now[0])
        if len(calls) < 4:
            raise serial.SerialException("refused")
        return Fake()

    def sleep(s):
        now[0] += s
    link = Link("socket://x:1", reconnect_timeout=10.0, opener=opener, sleep=sleep,
                clock=lambda: now[0])
    link.reconnect()
    assert link.reconnects == 1 and calls == pytest.approx([0.0, 0.05, 0.15, 0.35])
    assert link.is_open


def test_bad_url_and_unreachable_port_fail_cleanly(tmp_path):
    rc, out, err = run_main(["live", "--port", "nosuch://x", "--radius", RADIUS])
    assert rc == 2 and err.startswith("pendulum-id: error: nosuch://x:") and err.count("\n") == 1
    import socket
    with socket.socket() as s:                       # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    rc, out, err = run_main(["live", "--port", f"socket://127.0.0.1:{port}", "--radius", RADIUS,
                             "--reconnect-timeout", "0.3", "--json", tmp_path / "o.json",
                             "--angle-out", tmp_path / "a.csv", "--raw-out", tmp_path / "r.csv"])
    assert rc == 2 and "cannot open" in err and "Traceback" not in err
    assert 0.3 <= time.monotonic() - t0 < 5
    assert list(tmp_path.iterdir()) == []            # no output left behind
    rc, out, err = run_main(["live", "--port", "loop://", "--duration", "-1"])
    assert rc == 2 and "--duration must be a positive number" in err


def _serve_in_thread(rec, opts, clients=None):
    emu = Emulator(rec, opts, out=io.StringIO(), clients=clients)
    ready = threading.Event()
    th = threading.Thread(target=emu.serve_tcp, args=("127.0.0.1", 0),
                          kwargs={"ready": ready.set}, daemon=True)
    th.start()
    assert ready.wait(5)
    return emu, th


def test_duration_ends_a_run_on_an_endless_stream(tmp_path):
    rec, _ = quantised_recording(duration=6.0, seed=10)
    emu, th = _serve_in_thread(rec, EmulatorOptions(speed=10.0, loop=True))
    try:
        t0 = time.monotonic()
        rc, out, err = run_main(["live", "--port", f"socket://127.0.0.1:{emu.address[1]}",
                                 "--radius", RADIUS, "--method", "paper", "--duration", "1.5",
                                 "--json",
                                 tmp_path / "o.json", "-q"])
        wall = time.monotonic() - t0
    finally:
        emu.stop.set()
        th.join(5)
    assert rc == 0, err
    assert 1.4 <= wall < 6.0
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["live"]["ended"] == "duration"
    assert doc["link"]["samples"] > 5000 and doc["link"]["lost_frames"] == 0
    assert len(doc["amplitudes"]) >= 3


def test_link_lost_for_good_writes_the_outputs_and_exits_1(tmp_path):
    rec, _ = quantised_recording(duration=20.0, seed=12)
    emu, th = _serve_in_thread(rec, EmulatorOptions(speed=10.0), clients=1)
    stopper = threading.Timer(1.2, emu.stop.set)      # the emulator goes away mid-stream
    stopper.start()
    try:
        rc, out, err = run_main(["live", "--port", f"socket://127.0.0.1:{emu.address[1]}",
                                 "--radius", RADIUS, "--method", "paper",
                                 "--reconnect-timeout", "0.5",
                                 "--json", tmp_path / "o.json", "--angle-out",
                                 tmp_path / "a.csv"])
    finally:
        stopper.cancel()
        emu.stop.set()
        th.join(5)
    assert rc == 1 and "link lost and not reopened within 0.5 s" in err
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["live"]["ended"] == "link lost" and doc["link"]["drops"] == 1
    t = angle_times(tmp_path / "a.csv")
    assert len(t) > 100 and np.all(np.diff(t) > 0)
    assert "ended: link lost" in out


def test_an_analysis_that_raises_at_the_end_still_writes_the_json(tmp_path, monkeypatch):
    """A bug in a method's final step must not lose the run: the JSON (with link) is
    written, the error and its traceback go to stderr, the exit status is 1."""
    rec, _ = quantised_recording(duration=8.0, seed=14)
    emu, th = _serve_in_thread(rec, EmulatorOptions(speed=20.0), clients=1)
    from pendulum_id.methods.paper import stream as pipeline

    def broken(self):
        raise RuntimeError("method bug")
    monkeypatch.setattr(pipeline.PaperMethod, "finish", broken)
    try:
        rc, out, err = run_main(["live", "--port", f"socket://127.0.0.1:{emu.address[1]}",
                                 "--radius", RADIUS, "--method", "paper", "--json",
                                 tmp_path / "o.json", "--angle-out", tmp_path / "a.csv"])
    finally:
        emu.stop.set()
        th.join(5)
    assert rc == 1
    assert "source 0001: analysis failed: RuntimeError: method bug" in err
    assert "Traceback" in err
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["error"].startswith("analysis failed") and doc["link"]["samples"] == len(rec)
    assert len(angle_times(tmp_path / "a.csv")) > 300


def test_stop_is_honoured_while_waiting_for_a_dropped_link():
    """A dropped link is being reopened (30 s timeout); setting ``stop`` (what Ctrl-C does)
    ends the run at once, with the analysis intact."""
    rec, _ = quantised_recording(duration=20.0, seed=13)
    emu, th = _serve_in_thread(rec, EmulatorOptions(speed=10.0), clients=1)
    stop = threading.Event()
    link = Link(f"socket://127.0.0.1:{emu.address[1]}", reconnect_timeout=30.0, cancel=stop)
    link.open()
    s = LiveSession(config)
    threading.Timer(1.0, emu.stop.set).start()           # the link drops after ~1 s
    threading.Timer(1.6, stop.set).start()               # Ctrl-C while reconnecting
    t0 = time.monotonic()
    reason = run_session(s, link, stop=stop)
    assert reason == "stopped" and time.monotonic() - t0 < 3.5
    th.join(5)
    link.close()
    doc = s.finish("interrupted")
    assert doc["link"]["drops"] == 1 and doc["link"]["reconnects"] == 0
    assert doc["link"]["samples"] > 2000 and doc["live"]["ended"] == "interrupted"


# ----------------------------------------------------------------------------- acceptance

@pytest.mark.parametrize("method", METHODS)
def test_acceptance_live_over_tcp_equals_analyze(q500, children, tmp_path, method):
    """Issue 5: the quantised recording played by ``emulate`` over TCP at --speed 20 and
    analysed by ``live`` gives the amplitudes, periods and delta of ``analyze`` on the same
    samples, within 1e-9 -- with each method. With the paper's method the angle file is the
    same byte for byte; the improved method fits the whole run at the end, so the rows live
    writes as it goes are its provisional course."""
    emu = children.start("emu", "emulate", q500["path"], "--serve", "127.0.0.1:0",
                         "--speed", "20", "--clients", "1")
    port = int(children.wait_for("emu", r"listening on 127\.0\.0\.1:(\d+)").group(1))
    live = children.start("live", "live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                          RADIUS, "--method", method, "--json", "live.json",
                          "--angle-out", "live.csv", "--raw-out", "raw.csv")
    t0 = time.monotonic()
    assert children.finish(live) == 0, children.text("live", "err")
    assert time.monotonic() - t0 >= 30.0 / 20 * 0.9            # it really was paced
    assert children.finish(emu) == 0
    doc = json.loads((tmp_path / "live.json").read_text())
    assert doc["method"] == method
    assert_same_identification(doc, q500[method]["json"], tol=1e-9)
    t = angle_times(tmp_path / "live.csv")
    assert len(t) == len(q500["rec"]) // 10 and np.all(np.diff(t) > 0)
    final, settled = tmp_path / "live.final.csv", tmp_path / "live.settled.csv"
    if method == "paper":
        assert (tmp_path / "live.csv").read_text() == q500["angle"]
        assert not final.exists()               # its course is final as it is written
        assert not settled.exists() and doc["sources"][0]["angle_settled_out"] is None
    else:
        # the final course beside the running rows: the fit over the whole run, as analyze's
        # (to the last digit printed, 1e-5 deg: the fits agree to 1e-9, not bit for bit)
        assert doc["sources"][0]["angle_final_out"] == "live.final.csv"
        assert_allclose(np.loadtxt(final, delimiter=",", skiprows=1),
                        np.loadtxt(io.StringIO(q500[method]["angle"]), delimiter=",",
                                   skiprows=1), rtol=0, atol=1.5e-5)
        # the rows as they were written: the running course, near the truth once the swing
        # is identified (issue 13: the first identification comes at the sixth turning point;
        # when it lands depends on the worker thread, about 0.1 deg here, 0.3 the target)
        rows = np.loadtxt(tmp_path / "live.csv", delimiter=",", skiprows=1)
        truth = q500["truth"]
        late = np.isfinite(rows[:, 1]) & (rows[:, 0] > 10.0)
        err = rows[late, 1] - np.degrees(np.interp(rows[late, 0], truth.t, truth.phi))
        assert late.sum() > 0.6 * len(rows) and np.sqrt(np.mean(err ** 2)) < 0.3
        # the settled course: every row again (at its time), once a period old; over the
        # whole swing, the first periods too, within 0.1 deg RMS (issue 13)
        assert doc["sources"][0]["angle_settled_out"] == "live.settled.csv"
        again = np.loadtxt(settled, delimiter=",", skiprows=1)
        assert doc["sources"][0]["rows_settled"] == len(again)
        assert_array_equal(again[:, 0], rows[:, 0])
        swing = np.isin(again[:, 4], (1, 2))
        err = again[swing, 1] - np.degrees(np.interp(again[swing, 0], truth.t, truth.phi))
        assert swing.sum() > 0.8 * len(rows) and np.sqrt(np.mean(err ** 2)) < 0.1
    assert_array_equal(np.loadtxt(tmp_path / "raw.csv", delimiter=",", skiprows=1),
                       np.loadtxt(q500["path"], delimiter=",", skiprows=1))
    lk = doc["link"]
    assert (lk["samples"], lk["bad_checksum"], lk["lost_frames"], lk["resyncs"],
            lk["reconnects"]) == (len(q500["rec"]), 0, 0, 0, 0)
    assert lk["frames"] == 751 + 1                               # data + end of stream
    assert "end of stream sent" in children.text("emu")
    assert "ended: end of stream" in children.text("live")


@pytest.mark.parametrize("method", METHODS)
def test_acceptance_lossy_link(children, tmp_path, method):
    """Issue 5: --drop 0.01 --corrupt 0.002: live finishes, its lost_frames and bad_checksum
    are what the emulator reports, and the amplitudes stay within 0.3 deg RMS of the truth
    (with each method)."""
    seed = 3
    sim = ["--simulate", "--rate", "501.476", "--duration", "40", "--noise", "0.03",
           "--seed", seed]
    emu = children.start("emu", "emulate", *sim, "--serve", "127.0.0.1:0", "--speed", "20",
                         "--drop", "0.01", "--corrupt", "0.002", "--clients", "1",
                         "--json", "emu.json")
    port = int(children.wait_for("emu", r"listening on 127\.0\.0\.1:(\d+)").group(1))
    live = children.start("live", "live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                          RADIUS, "--method", method, "--json", "live.json",
                          "--angle-out", "live.csv")
    assert children.finish(live) == 0, children.text("live", "err")
    assert children.finish(emu) == 0
    sent = json.loads((tmp_path / "emu.json").read_text())["clients"][0]
    assert sent["dropped"] >= 3 and sent["corrupted"] >= 2     # the seed makes both happen
    lk = json.loads((tmp_path / "live.json").read_text())["link"]
    assert lk["bad_checksum"] == sent["corrupted"]
    assert lk["lost_frames"] == sent["missing"] == sent["dropped"] + sent["corrupted"]
    assert lk["frames"] == sent["frames"] - sent["dropped"] - sent["corrupted"] + 1
    assert re.search(rf"{sent['dropped']} dropped, {sent['corrupted']} corrupted",
                     children.text("emu"))
    _, truth = simulate(SimulationConfig(rate=501.476, duration=40.0, noise=0.03, seed=seed))
    doc = json.loads((tmp_path / "live.json").read_text())
    errs, n_true = amplitude_errors_deg(doc, truth)
    assert len(errs) == n_true >= 50
    assert np.sqrt(np.mean(errs ** 2)) <= 0.3
    t = angle_times(tmp_path / "live.csv")
    assert np.all(np.diff(t) > 0)


def test_acceptance_pty(q500, children, tmp_path):
    """Issue 5: ``emulate --pty`` and ``live`` on the printed device path."""
    emu = children.start("emu", "emulate", q500["path"], "--pty", "--speed", "20",
                         "--clients", "1")
    dev = children.wait_for("emu", r"pty (/dev/\S+)").group(1)
    live = children.start("live", "live", "--port", dev, "--radius", RADIUS,
                          "--method", "paper", "--json", "live.json", "--angle-out", "live.csv")
    assert children.finish(live) == 0, children.text("live", "err")
    assert children.finish(emu) == 0
    doc = json.loads((tmp_path / "live.json").read_text())
    assert doc["link"]["samples"] == len(q500["rec"]) and doc["link"]["bad_checksum"] == 0
    assert_same_identification(doc, q500["json"], tol=1e-9)
    assert (tmp_path / "live.csv").read_text() == q500["angle"]


def test_acceptance_link_cut_and_restored(q500, children, tmp_path):
    """Issue 5: the emulator is stopped mid-run and started again; live reconnects and
    carries on; the angle file has no duplicated or out-of-order rows -- here it is even
    the same as analyze's, since no sample went missing."""
    first = children.start("emu1", "emulate", q500["path"], "--serve", "127.0.0.1:0",
                           "--speed", "20")
    port = int(children.wait_for("emu1", r"listening on 127\.0\.0\.1:(\d+)").group(1))
    live = children.start("live", "live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                          RADIUS, "--method", "paper", "--json", "live.json",
                          "--angle-out", "live.csv", "--reconnect-timeout", "30")
    wait_rows(tmp_path / "live.csv", 8.0)
    first.send_signal(signal.SIGTERM)
    assert children.finish(first, 10) == 0
    assert "total: 1 client(s)" in children.text("emu1")
    assert live.poll() is None                                   # live waits for the link
    second = children.start("emu2", "emulate", q500["path"], "--serve", f"127.0.0.1:{port}",
                            "--speed", "20", "--clients", "1")
    assert children.finish(live) == 0, children.text("live", "err")
    assert children.finish(second) == 0
    doc = json.loads((tmp_path / "live.json").read_text())
    lk = doc["link"]
    assert lk["reconnects"] == 1 and lk["lost_frames"] == 0
    assert lk["stale_frames"] > 100 and lk["samples"] == len(q500["rec"])
    t = angle_times(tmp_path / "live.csv")
    assert np.all(np.diff(t) > 0)                                # no duplicate, no disorder
    assert (tmp_path / "live.csv").read_text() == q500["angle"]
    assert_same_identification(doc, q500["json"], tol=1e-9)


def test_ctrl_c_writes_the_json(children, tmp_path):
    emu = children.start("emu", "emulate", "--simulate", "--rate", "500", "--duration", "20",
                         "--noise", "0.03", "--seed", "2", "--serve", "127.0.0.1:0",
                         "--speed", "8", "--loop")
    port = int(children.wait_for("emu", r"listening on 127\.0\.0\.1:(\d+)").group(1))
    live = children.start("live", "live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                          RADIUS, "--method", "paper", "--json", "live.json",
                          "--angle-out", "live.csv")
    wait_rows(tmp_path / "live.csv", 7.0)
    live.send_signal(signal.SIGINT)
    assert children.finish(live, 20) == 0, children.text("live", "err")
    doc = json.loads((tmp_path / "live.json").read_text())
    assert doc["live"]["ended"] == "interrupted"
    assert set(LINK_KEYS) <= set(doc["link"]) and doc["link"]["samples"] > 3000
    assert len(doc["amplitudes"]) >= 3
    rows = angle_times(tmp_path / "live.csv")
    assert rows[-1] == pytest.approx(doc["t_end"], abs=0.05)
    emu.send_signal(signal.SIGTERM)
    assert children.finish(emu, 10) == 0


# -- bounded by design: the source cap, SIGTERM while waiting, the Host check --------------------

def test_sources_beyond_the_cap_are_refused_and_counted(q500, tmp_path):
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions(sensors=5)))
    angle = tmp_path / "angle.csv"
    s = LiveSession(config, angle_out=str(angle), max_sources=2)
    feed_in_chunks(s, data, 5)
    doc = s.finish()
    assert [x["address"] for x in doc["sources"]] == ["0001", "0002"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["angle.0002.csv", "angle.csv"]
    refused = doc["refused_sources"]
    assert refused["count"] == 3 and refused["addresses"] == ["0003", "0004", "0005"]
    assert refused["blocks"] == 3 * -(-len(q500["rec"]) // 20)
    assert "more than 2 sources" in refused["why"]
    assert any("3 source(s) refused" in w for w in doc["warnings"])
    assert_same_identification(doc, q500["json"], tol=0.0)     # the first is untouched
    with pytest.raises(ParameterError, match="max_sources must be an integer >= 1, got 0"):
        LiveSession(config, max_sources=0)


def test_sources_whose_files_cannot_be_opened_are_refused(q500, tmp_path, monkeypatch):
    """Out of file descriptors: the session goes on with the sources it has."""
    from pendulum_id.live import session as S
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions(sensors=3)))
    real = S._open_out

    def no_more(path, header):
        if path.endswith(".0003.csv"):
            raise OSError(24, "Too many open files")
        return real(path, header)
    monkeypatch.setattr(S, "_open_out", no_more)
    s = LiveSession(config, angle_out=str(tmp_path / "a.csv"))
    feed_in_chunks(s, data, 5)
    doc = s.finish()
    assert [x["address"] for x in doc["sources"]] == ["0001", "0002"]
    assert doc["refused_sources"]["count"] == 1 and "Too many open files" in \
        doc["refused_sources"]["why"]
    assert not (tmp_path / "a.0003.csv").exists()


def test_a_settled_file_that_cannot_be_written_is_noted_and_the_session_goes_on(q500,
                                                                                tmp_path):
    """The improved method's settled rows go beside the angle file; where that file cannot
    be opened (a directory of its name), the JSON says so and the session goes on: the
    angle file whole, the result, no settled file."""
    data = b"".join(d for _, d in Playback(q500["rec"], EmulatorOptions()))
    (tmp_path / "a.settled.csv").mkdir()
    improved = lambda rate: dataclasses.replace(config(rate), method="improved")  # noqa: E731
    s = LiveSession(improved, angle_out=str(tmp_path / "a.csv"))
    feed_in_chunks(s, data, 6)
    doc = s.finish()
    src = doc["sources"][0]
    assert src["angle_settled_out"] is None and src["rows_settled"] > 0
    assert "a.settled.csv: cannot write" in src["settled_error"]
    assert doc["method"] == "improved" and len(doc["amplitudes"]) > 20
    rows = np.loadtxt(tmp_path / "a.csv", delimiter=",", skiprows=1)
    assert len(rows) == src["rows"] == len(q500["rec"]) // 10
    assert (tmp_path / "a.settled.csv").is_dir()


def _wait_for_handler(proc: subprocess.Popen, signum: int, timeout: float = 30.0) -> None:
    """Wait until ``proc`` catches ``signum`` (Linux: the SigCgt mask of /proc/PID/status), so a
    signal sent next meets the command's handler and not the interpreter's start-up, however
    slow the machine is; elsewhere, wait a fixed 1.5 s."""
    status = Path(f"/proc/{proc.pid}/status")
    if not status.exists():
        time.sleep(1.5)
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        caught = re.search(r"^SigCgt:\s*([0-9a-f]+)", status.read_text(), re.M)
        if caught and int(caught.group(1), 16) >> (signum - 1) & 1:
            time.sleep(0.2)                 # the handler is in; let the link's wait begin
            return
        time.sleep(0.02)


def test_sigterm_while_waiting_for_the_link_is_ctrl_c(tmp_path):
    """The link never opens: SIGTERM ends the wait like Ctrl-C, and no file is left."""
    with socket.socket() as probe:              # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    exe = Path(sys.executable).parent / "pendulum-id"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "pendulum_id.cli"]
    angle, js = tmp_path / "a.csv", tmp_path / "o.json"
    proc = subprocess.Popen(cmd + ["live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                                   str(RADIUS), "--reconnect-timeout", "60", "--angle-out", str(angle),
                                   "--json", str(js), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_handler(proc, signal.SIGTERM)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not angle.exists() and not js.exists()


def test_the_source_cap_over_tcp(tmp_path):
    """Five sensors on a link served over 127.0.0.1, ``live --max-sources 2``: two followed,
    three refused and counted, the JSON written, exit 0."""
    rec, _ = quantised_recording(duration=6.0, seed=12)
    emu, th = _serve_in_thread(rec, EmulatorOptions(speed=20.0, sensors=5), clients=1)
    try:
        rc, out, err = run_main(["live", "--port", f"socket://127.0.0.1:{emu.address[1]}",
                                 "--radius", RADIUS, "--method", "paper", "--max-sources", "2",
                                 "--json", tmp_path / "o.json", "--angle-out",
                                 tmp_path / "a.csv", "-q"])
    finally:
        emu.stop.set()
        th.join(5)
    doc = json.loads((tmp_path / "o.json").read_text())
    assert rc in (0, 2), err            # 2: a short swing may hold no period; the JSON stands
    assert [s["address"] for s in doc["sources"]] == ["0001", "0002"]
    assert doc["refused_sources"]["count"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.0002.csv", "a.csv", "o.json"]
