"""A phone running phyphox as the live sensor: the remote-access client and the emulator,
over real HTTP on 127.0.0.1 (pendulum_id.live.phyphox, pendulum_id.live.phyphox_server)."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from conftest import REAL, run_main, strict_json
from numpy.testing import assert_allclose
from synth_phone import RADIUS, gravity_free, gyro, motion, rotation, write_phyphox

from pendulum_id import analyze
from pendulum_id.core.errors import InputError
from pendulum_id.io.readers import read_recording
from pendulum_id.live.phyphox import PhyphoxDecoder, choose_buffers, get_query
from pendulum_id.live.phyphox_server import PhyphoxEmulator, _threshold, java_number

STRING = REAL / "harinlee_phone_string" / "l2LongTheta15.csv"
ROD = REAL / "kit_p1_phone_rod" / "data_raw.csv"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def synth_file(tmp_path_factory):
    """A 12 s gravity-free phyphox export of a 20 deg swing on a tilted phone."""
    truth = motion(phi0_deg=20.0, duration=12.0, hold=0.5, rate=100.0)
    path = tmp_path_factory.mktemp("phone") / "synth.csv"
    write_phyphox(path, truth.t, gravity_free(truth) @ rotation().T)
    return path


# ----------------------------------------------------------------------------- the protocol

def test_numbers_and_thresholds_as_phyphox_prints_and_reads_them():
    assert java_number(8.152291659e-3) == "8.1522917E-3"
    assert java_number(1.0) == "1E0"
    assert java_number(-0.4637309790) == "-4.6373098E-1"
    assert java_number(322.92) == "3.2292E2"
    assert java_number(float("nan")) == "null"
    thr, ref = _threshold("40.1|acc_time")
    assert ref == "acc_time"
    assert thr == pytest.approx(40.1 + 1e-6, abs=1e-12)   # moved up past the 8th digit
    assert _threshold("0")[0] == 0.0


def test_the_emulator_answers_as_phyphox_does(synth_file):
    rec = read_recording(synth_file)
    with PhyphoxEmulator(rec, speed=0) as emu:
        base = f"http://127.0.0.1:{emu.address[1]}"
        cfg = _get(base + "/config")
        assert cfg["title"] == "Acceleration (without g)"
        assert re.fullmatch(r"[0-9a-f]+", cfg["crc32"])
        assert cfg["inputs"][0]["source"] == "linear_acceleration"
        assert {"t": "acc_time"} in cfg["inputs"][0]["outputs"]
        full = _get(base + "/get?acc_time=full&accX=full&nosuch=full")
        assert set(full["buffer"]) == {"acc_time", "accX"}          # unknown: left out
        assert full["buffer"]["acc_time"]["updateMode"] == "full"
        assert set(full["status"]) == {"session", "measuring", "timedRun", "countDown"}
        assert full["status"]["measuring"] is False                 # speed 0: all there
        t = np.array(full["buffer"]["acc_time"]["buffer"])
        assert len(t) == len(rec)
        assert_allclose(t, rec.t, rtol=1e-7)
        cut = float(t[500])
        part = _get(base + "/get?" + get_query(choose_buffers(cfg), cut))
        assert part["buffer"]["accX"]["updateMode"] == "partial"
        assert part["buffer"]["acc_time"]["buffer"][0] == pytest.approx(t[501], rel=1e-7)
        assert len(part["buffer"]["accY"]["buffer"]) == len(rec) - 501
        single = _get(base + "/get?accX=")
        assert single["buffer"]["accX"]["updateMode"] == "single"
        assert len(single["buffer"]["accX"]["buffer"]) == 1
        assert _get(base + "/control?cmd=clear") == {"result": True}
        again = _get(base + "/get?" + get_query(choose_buffers(cfg), cut))
        assert again["buffer"]["acc_time"]["updateMode"] == "full"    # forced after a clear
        assert again["status"]["session"] == full["status"]["session"]
        assert _get(base + "/control?cmd=dance") == {"result": False}
        events = _get(base + "/time")
        assert isinstance(events, list)


def test_the_emulator_paces_the_experiment_and_pauses(synth_file):
    rec = read_recording(synth_file)
    now = [0.0]
    emu = PhyphoxEmulator(rec, speed=2.0, clock=lambda: now[0])
    emu.measure()
    now[0] = 1.0                                       # 2 s of experiment
    n = int(np.searchsorted(rec.t, 2.0, side="right"))
    assert emu._filled() == n
    emu.pause()
    now[0] = 5.0
    assert emu._filled() == n and not emu.measuring
    emu.measure()
    now[0] = 100.0
    assert emu._filled() == len(rec) and not emu.measuring    # the end: as a timed run
    assert [e["event"] for e in emu.events] == ["START", "PAUSE", "START", "PAUSE"]


def test_buffers_are_chosen_from_the_config(synth_file):
    rec = read_recording(synth_file)
    cfg = PhyphoxEmulator(rec).config_document()
    ch = choose_buffers(cfg)
    assert (ch.sensor, ch.kind, ch.names) == ("linear_acceleration", "linear_acceleration",
                                              ("acc_time", "accX", "accY", "accZ"))
    both = {"inputs": [{"source": "gyroscope", "outputs": [
        {"x": "gyrX"}, {"y": "gyrY"}, {"z": "gyrZ"}, {"t": "gyr_time"}]}] + cfg["inputs"]}
    assert choose_buffers(both).sensor == "linear_acceleration"
    named = choose_buffers(both, "gyr_time,gyrX,gyrY,gyrZ")
    assert (named.sensor, named.kind) == ("gyroscope", "angular_rate")
    with pytest.raises(InputError, match=r"--phyphox-buffers: give four .* got .acc_time,accX."):
        choose_buffers(both, "acc_time,accX")
    with pytest.raises(InputError, match=r"not the t,x,y,z outputs .* \(offered: gyroscope: gyr_time"):
        choose_buffers(both, "t,a,b,c")
    with pytest.raises(InputError, match=r"no accelerometer or gyroscope input .* audio"):
        choose_buffers({"inputs": [{"source": "audio", "outputs": [{"out": "rec"}]}]})
    with pytest.raises(InputError, match=r"no 'inputs' list"):
        choose_buffers({"title": "x"})


def test_the_decoder_counts_what_it_cannot_use():
    cfg = {"inputs": [{"source": "linear_acceleration", "outputs": [
        {"x": "accX"}, {"y": "accY"}, {"z": "accZ"}, {"t": "acc_time"}]}]}
    dec = PhyphoxDecoder(choose_buffers(cfg))

    def answer(t, x, measuring=True, session="s1"):
        buf = {"acc_time": {"buffer": t}, "accX": {"buffer": x}, "accY": {"buffer": x},
               "accZ": {"buffer": x}}
        return json.dumps({"buffer": buf, "status": {"session": session,
                                                     "measuring": measuring}}).encode()

    t = [round(0.01 * k, 2) for k in range(1, 31)]
    x = [0.1] * 30
    x[3] = None                                        # a NaN comes as null
    (b,) = dec.feed(answer(t, x))
    assert len(b) == 29 and dec.nan_points == 1 and dec.threshold == pytest.approx(0.30)
    assert dec.feed(answer(t[-2:], [0.1, 0.1])) == []  # not newer: dropped, counted
    assert dec.duplicate_samples == 2
    assert dec.feed(b"<html>nope</html>") == []
    assert dec.feed(json.dumps({"buffer": {"acc_time": {"buffer": [1.0]}}}).encode()) == []
    assert dec.bad_answers == 2
    assert "not JSON" in dec.messages[0] and "lacks the buffer 'accX'" in dec.messages[1]
    (b,) = dec.feed(answer([0.31, 0.32, 2.0, 2.01], [0.1] * 4))
    assert dec.gaps == 1 and dec.gap_s == pytest.approx(1.68)
    assert not dec.all_ended
    dec.feed(answer([], [], measuring=False))
    assert dec.all_ended and dec.ended_why is None
    st = dec.stats().to_dict()
    assert (st["answers"], st["samples"], st["bad_answers"], st["points"]) == (6, 33, 2, 36)
    # the phone's buffers start again: the run ends with what it had
    dec = PhyphoxDecoder(choose_buffers(cfg))
    dec.feed(answer(t, [0.1] * 30))
    assert dec.feed(answer(t, [0.1] * 30, session="s2")) == [] and dec.all_ended
    assert dec.session_changes == 1 and "session changed" in dec.ended_why


# ----------------------------------------------------------------------------- live

def _live(url, tmp_path, *extra, name="live"):
    js, ang, raw = (tmp_path / f"{name}.json", tmp_path / f"{name}.csv",
                    tmp_path / f"{name}.raw.csv")
    rc, out, err = run_main(["live", "--phyphox", url, "--json", js, "--angle-out", ang,
                             "--raw-out", raw, "-q", *extra])
    return rc, err, js, ang, raw


@pytest.mark.skipif(not STRING.is_file(), reason="real recordings not present")
def test_acceptance_live_phyphox_equals_analyze_across_a_server_restart(tmp_path):
    """The gravity-free phyphox recording served at 30x by the emulator, the server stopped
    for 0.4 s mid-run and started again on the same port: the live run has every sample once
    and the periods and amplitudes of analyze."""
    rec = read_recording(STRING)
    ref = analyze(STRING, radius=0.2585).to_dict()
    emu = PhyphoxEmulator(rec, speed=30.0)
    host, port = emu.start()

    def outage():
        time.sleep(0.5)
        emu.stop()
        time.sleep(0.4)
        emu.start()
    th = threading.Thread(target=outage)
    th.start()
    try:
        rc, err, js, ang, raw = _live(f"http://{host}:{port}", tmp_path, "--radius", "0.2585",
                                      "--reconnect-timeout", "10")
    finally:
        th.join()
        emu.stop()
    assert rc == 0, err
    doc = strict_json(js)
    lk = doc["link"]
    assert lk["reconnects"] >= 1 and lk["failed_polls"] >= 1
    assert lk["samples"] == len(rec) and lk["duplicate_samples"] == 0
    assert lk["gaps"] == 0 and lk["nan_points"] == 0 and lk["bad_answers"] == 0
    assert lk["polls"] == lk["answers"] > 10 and lk["bytes"] > 100_000
    assert doc["live"]["ended"] == "end of stream"
    for side in ("left", "right", "average"):
        assert doc["period_s"][side] == pytest.approx(ref["period_s"][side], rel=5e-4)
    got = np.array([(a["t"], a["angle_deg"]) for a in doc["amplitudes"]])
    want = np.array([(a["t"], a["angle_deg"]) for a in ref["amplitudes"]])
    assert got.shape == want.shape == (79, 2)
    assert_allclose(got[:, 1], want[:, 1], atol=0.01)
    assert_allclose(got[:, 0], want[:, 0], atol=1e-4)
    # the raw file is a phyphox export: analyze reads it to the same result
    again = analyze(raw, radius=0.2585).to_dict()
    assert again["period_s"]["average"] == pytest.approx(doc["period_s"]["average"], rel=1e-9)
    rows = np.loadtxt(ang, delimiter=",", skiprows=1)
    assert len(rows) == doc["sources"][0]["rows"] > 3000


def test_an_unreachable_phone_fails_cleanly_after_the_reconnect_timeout(tmp_path):
    port = _free_port()
    t0 = time.monotonic()
    rc, err, js, ang, raw = _live(f"http://127.0.0.1:{port}", tmp_path,
                                  "--reconnect-timeout", "0.4")
    assert rc == 2
    assert 0.4 <= time.monotonic() - t0 < 5.0
    line = err.strip()
    assert "\n" not in line and "Traceback" not in line
    assert re.search(rf"127\.0\.0\.1:{port}: no answer from phyphox within 0\.4 s", line)
    assert not js.exists() and not ang.exists() and not raw.exists()
    rc, _, err = run_main(["live", "--phyphox", "ftp://phone", "-q"])
    assert rc == 2 and "expected http://HOST:PORT" in err
    rc, _, err = run_main(["live", "--port", "loop://", "--phyphox-buffers", "a,b,c,d"])
    assert rc == 2 and "--phyphox-buffers needs --phyphox" in err
    rc, _, err = run_main(["live", "--phyphox", f"http://127.0.0.1:{port}", "--escaped"])
    assert rc == 2 and "--escaped: an option of the XBee link" in err


class _Faulty:
    """A server in front of the emulator: answers /config as phyphox; of the /get answers,
    every 4th is not JSON, every 7th lacks accY, and three values of accX become null."""

    def __init__(self, emu: PhyphoxEmulator, html_config: bool = False) -> None:
        self.emu, self.n, self.nulls = emu, 0, 0
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):                   # noqa: N802
                code, body = outer.emu.answer(self.path)
                if self.path.startswith("/config") and html_config:
                    body = "<html><body>router login</body></html>"
                if self.path.startswith("/get?acc_time="):
                    outer.n += 1
                    doc = json.loads(body)
                    if outer.n % 4 == 0:
                        body = "<html>Internal error</html>"
                    elif outer.n % 7 == 0:
                        del doc["buffer"]["accY"]
                        body = json.dumps(doc)
                    elif outer.nulls < 3 and len(doc["buffer"]["accX"]["buffer"]) > 5:
                        doc["buffer"]["accX"]["buffer"][2] = None
                        outer.nulls += 1
                        body = json.dumps(doc)
                data = body.encode()
                self.send_response(code)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args):
                return

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self):
        self.emu.measure()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def test_bad_answers_and_nan_points_are_counted_and_the_session_goes_on(synth_file, tmp_path):
    rec = read_recording(synth_file)
    ref = analyze(synth_file, radius=RADIUS).to_dict()
    with _Faulty(PhyphoxEmulator(rec, speed=20.0)) as srv:
        rc, err, js, ang, raw = _live(srv.url, tmp_path, "--radius", RADIUS)
    assert rc == 0, err
    doc = strict_json(js)
    lk = doc["link"]
    assert lk["bad_answers"] >= 5 and lk["nan_points"] == 3
    assert lk["samples"] == len(rec) - 3 and lk["duplicate_samples"] == 0
    assert any("not JSON" in m for m in lk["bad_answer_messages"])
    assert any("lacks the buffer 'accY'" in m for m in lk["bad_answer_messages"])
    warn = [ln for ln in err.splitlines() if "answer(s) could not be used" in ln]
    assert len(warn) == 1 and len(warn[0]) < 300
    assert doc["period_s"]["average"] == pytest.approx(ref["period_s"]["average"], rel=5e-4)
    assert len(doc["amplitudes"]) == len(ref["amplitudes"])


def test_an_address_that_is_not_phyphox_is_refused(synth_file, tmp_path):
    with _Faulty(PhyphoxEmulator(read_recording(synth_file)), html_config=True) as srv:
        rc, err, js, ang, raw = _live(srv.url, tmp_path, "--radius", RADIUS)
    assert rc == 2
    assert re.fullmatch(r"pendulum-id: .*/config: the answer is not JSON: not phyphox's "
                        r"remote access .*\n", err)
    assert not js.exists() and not ang.exists()


def test_a_gyroscope_and_an_accelerometer_with_g(tmp_path):
    """The emulator as the gyroscope experiment (the rate about z) and as the accelerometer
    with g (the paper's method, which writes its course while the run goes on, to the web
    view too; with --axes, the projection analyze makes with them)."""
    truth = motion(phi0_deg=25.0, duration=10.0, hold=0.5, rate=100.0)
    gyr = tmp_path / "rec_gyr.csv"
    write_phyphox(gyr, truth.t, gyro(truth), kind="angular_rate")
    with PhyphoxEmulator(read_recording(gyr), speed=0) as emu:
        rc, err, js, _, _ = _live(f"http://127.0.0.1:{emu.address[1]}", tmp_path, name="gyr")
    assert rc == 0, err
    doc = strict_json(js)
    assert doc["link"]["sensor"] == "gyroscope" and doc["link"]["buffers"][0] == "gyr_time"
    assert doc["period_s"]["average"] == pytest.approx(
        analyze(gyr).to_dict()["period_s"]["average"], rel=5e-4)

    g = 9.80665
    sf = np.column_stack([RADIUS * truth.epsilon + g * np.sin(truth.phi),
                          RADIUS * truth.omega ** 2 + g * np.cos(truth.phi),
                          np.zeros(len(truth.t))])
    acc = tmp_path / "rec_acc.csv"
    write_phyphox(acc, truth.t, sf + 0.02 * np.random.default_rng(3).standard_normal(sf.shape),
                  kind="specific_force")
    web = _free_port()
    published: list[int] = []
    done = threading.Event()

    def watch():                        # the live view, while the run goes on
        import httpx
        while not done.is_set():
            try:
                published.append(httpx.get(f"http://127.0.0.1:{web}/api/state",
                                           timeout=2).json()["published"])
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
    watcher = threading.Thread(target=watch)
    with PhyphoxEmulator(read_recording(acc), speed=10.0) as emu:
        rc, _, err = run_main(["live", "--phyphox", f"http://127.0.0.1:{emu.address[1]}"])
        assert rc == 2 and "includes g: the improved method needs --radius M" in err
        watcher.start()
        try:
            rc, err, js, ang, _ = _live(f"http://127.0.0.1:{emu.address[1]}", tmp_path,
                                        "--radius", RADIUS, "--method", "paper", "--axes", "x,y",
                                        "--web", f"127.0.0.1:{web}", name="acc")
        finally:
            done.set()
            watcher.join()
        polls = emu.requests.get("/get", 0)
    assert rc == 0, err
    doc = strict_json(js)
    assert doc["link"]["sensor"] == "accelerometer" and doc["settings"]["method"] == "paper"
    want = analyze(acc, radius=RADIUS, method="paper", axes="x,y").to_dict()
    assert doc["period_s"]["average"] == pytest.approx(want["period_s"]["average"], rel=5e-4)
    assert len(doc["amplitudes"]) == len(want["amplitudes"]) >= 10
    assert_allclose([a["angle_deg"] for a in doc["amplitudes"]],
                    [a["angle_deg"] for a in want["amplitudes"]], atol=1e-6)
    assert doc["sources"][0]["axes"]["source"] == "option"
    assert polls == doc["link"]["polls"] >= 2     # incremental reads, not one
    assert max(published, default=0) > 0           # the course reached the page
    # the improved method fits the whole run at its end: axes from all of it, as analyze
    with PhyphoxEmulator(read_recording(acc), speed=0) as emu:
        rc, err, js, _, raw = _live(f"http://127.0.0.1:{emu.address[1]}", tmp_path,
                                    "--radius", RADIUS, name="improved")
    assert rc == 0, err
    doc = strict_json(js)
    assert doc["sources"][0]["axes"]["source"] == "principal components"
    want = analyze(raw, radius=RADIUS).to_dict()
    for side in ("left", "right", "average"):
        assert doc["period_s"][side] == pytest.approx(want["period_s"][side], rel=1e-9)


def test_the_emulate_command_serves_a_recording_for_live(synth_file, tmp_path):
    """``emulate --phyphox-serve`` in its own process, ``live --phyphox`` against it."""
    proc = subprocess.Popen([sys.executable, "-m", "pendulum_id", "emulate", str(synth_file),
                             "--phyphox-serve", "127.0.0.1:0", "--speed", "0", "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        address = proc.stdout.readline().strip()
        assert re.fullmatch(r"127\.0\.0\.1:\d+", address), proc.stderr.read()
        rc, err, js, _, _ = _live(f"http://{address}", tmp_path, "--radius", RADIUS)
        assert rc == 0, err
        assert strict_json(js)["link"]["samples"] == len(read_recording(synth_file))
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0
    rc, _, err = run_main(["emulate", synth_file, "--phyphox-serve", "127.0.0.1:0", "--drop",
                           "0.1"])
    assert rc == 2 and "--drop: an option of the XBee emulator" in err


def test_data_cleared_on_the_phone_end_the_run_with_what_it_had(synth_file, tmp_path):
    rec = read_recording(synth_file)
    emu = PhyphoxEmulator(rec, speed=10.0)
    host, port = emu.start()
    timer = threading.Timer(0.7, emu.clear)            # at 7 s of the 12 s experiment
    timer.start()
    try:
        rc, err, js, ang, raw = _live(f"http://{host}:{port}", tmp_path, "--radius", RADIUS)
    finally:
        timer.join()
        emu.stop()
    assert rc == 0, err
    doc = strict_json(js)
    assert doc["live"]["ended"] == "end of stream"
    assert doc["link"]["ended_why"] == "the phone's data were cleared"
    assert 0 < doc["link"]["samples"] < len(rec)
    kept = np.loadtxt(raw, delimiter=",", skiprows=1)
    assert kept[-1, 0] < 7.5 and len(kept) == doc["link"]["samples"]
    assert doc["period_s"]["average"] == pytest.approx(1.42, rel=0.02)


def test_a_pause_while_the_link_is_down_is_a_run_boundary(synth_file, tmp_path):
    """The phone paused and resumed while its server was away: /time tells, and the run
    boundary reaches the analysis as a phyphox export's time.csv would."""
    rec = read_recording(synth_file)
    emu = PhyphoxEmulator(rec, speed=20.0)
    host, port = emu.start()

    def outage():
        time.sleep(0.25)
        emu.stop()
        emu.pause()
        time.sleep(0.2)
        emu.measure()
        emu.start()
    th = threading.Thread(target=outage)
    th.start()
    try:
        rc, err, js, _, _ = _live(f"http://{host}:{port}", tmp_path, "--radius", RADIUS)
    finally:
        th.join()
        emu.stop()
    doc = strict_json(js)
    assert rc == 0, (err, doc["link"], emu.events)
    pause = emu.events[1]["experimentTime"]
    assert [e["event"] for e in emu.events[:3]] == ["START", "PAUSE", "START"]
    assert doc["link"]["pauses"] == [pytest.approx(pause)] and 4.0 < pause < 6.5
    assert doc["link"]["samples"] == len(rec) and doc["link"]["reconnects"] >= 1
    assert doc["pauses"] == doc["link"]["pauses"]            # what the analysis used
