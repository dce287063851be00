"""Tests of the live web view (``pendulum_id.web``): the messages, the app over HTTP and
WebSocket, the ``replay`` command, and the page in a real browser.

The browser tests drive Debian's Chromium (/usr/bin/chromium) with Playwright, headless; they
are skipped only when no browser can be had. Every server binds 127.0.0.1 on an ephemeral port
and is shut down at the end of its test. Every simulation is seeded.

Both methods are streamed: the paper's sends its course, the improved method (the default) the
provisional course of its smoothed paper pass while the recording plays (about one row per 10
samples, far fewer than the final course's one per sample) and its final parameters, with
standard errors, in the ``done`` event. Tests about the page rather than the method use the
paper's method where that saves time.
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from pendulum_id import AnalysisConfig, analyze  # noqa: E402
from pendulum_id.cli import main  # noqa: E402
from pendulum_id.core.errors import ParameterError, PendulumIdError  # noqa: E402
from pendulum_id.sim.simulate import (  # noqa: E402
    SimulationConfig,
    paper_demo_config,
    simulate,
    write_csv,
)
from pendulum_id.web.app import bind_socket, create_app, parse_address, running  # noqa: E402
from pendulum_id.web.hub import MAX_BURST, Hub, Subscriber, course_messages, dumps  # noqa: E402
from pendulum_id.web.replay import Replay  # noqa: E402

RADIUS = 0.42
KEYS = {"t", "phi_deg", "omega_rad_s", "mode", "amplitude_deg", "period_s", "delta_per_s"}
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


METHODS = ("paper", "improved")


@pytest.fixture(scope="module")
def swing():
    """A short simulated swing: released at -25 deg after 1 s, 10 s long."""
    rec, _ = simulate(SimulationConfig(phi0_deg=-25.0, hold=1.0, duration=10.0, noise=0.03,
                                       seed=5))
    return rec


@pytest.fixture(scope="module")
def analysed(swing):
    """``analysed(method)``: the configuration and the batch analysis of ``swing`` (cached)."""
    cache: dict = {}

    def get(method: str):
        if method not in cache:
            config = AnalysisConfig(sample_rate=swing.sample_rate, radius=RADIUS, method=method)
            cache[method] = config, analyze(swing, config=config)
        return cache[method]
    return get


def streamed_rows(rec, config, block: int = 250) -> np.ndarray:
    """The course rows an Analyzer returns while it is fed ``rec`` block by block."""
    from pendulum_id.methods import make_method
    an = make_method(config)
    parts = [an.feed(rec.t[k:k + block], rec.a_t[k:k + block], rec.a_n[k:k + block]).rows
             for k in range(0, len(rec.t), block)]
    return np.vstack(parts)


# ----------------------------------------------------------------------------- messages

STATE = {"amplitude_deg": -24.9, "amplitude_t": 1.1, "period_s": 1.26, "omega1_rad_s": 4.98,
         "delta_per_s": -0.019}


def check_messages(rows: np.ndarray, nan_in_mode0: bool) -> list[dict]:
    msgs = course_messages(rows, STATE)
    assert len(msgs) == len(rows)
    assert all(KEYS <= set(m) for m in msgs)
    assert all(m["period_s"] == 1.26 for m in msgs)  # the state goes with every row
    modes = {m["mode"] for m in msgs}
    assert {-1, 0} <= modes                      # held still, then the first periods
    mode0 = [m for m in msgs if m["mode"] == 0]
    if nan_in_mode0:
        assert all(m["phi_deg"] is None for m in mode0)   # NaN in mode 0 -> null
    else:
        assert all(m["phi_deg"] is not None for m in msgs)
    for m in msgs[:: max(1, len(msgs) // 40)]:
        back = json.loads(dumps(m))               # allow_nan=False: would raise on NaN
        assert back["t"] == pytest.approx(m["t"])
    held = [m for m in msgs if m["mode"] == -1]
    assert held[0]["phi_deg"] == pytest.approx(-25.0, abs=0.5)
    return msgs


@pytest.mark.parametrize("method", METHODS)
def test_course_messages_have_the_fields_and_are_strict_json(swing, analysed, method):
    """The rows a replay streams make messages: the paper's course (mode 0 has no angle yet);
    with the improved method the provisional rows (the same kind, one per ~10 samples) and,
    as well, the final course (an angle at every sample, mode 0 included)."""
    config, result = analysed(method)
    if method == "paper":
        check_messages(result.course.rows[:400], nan_in_mode0=True)
        return
    rows = streamed_rows(swing, config)
    assert len(result.course) > 5 * len(rows)     # provisional: ~1 row per 10 samples
    msgs = check_messages(rows[:400], nan_in_mode0=True)
    assert np.all(np.diff([m["t"] for m in msgs]) > 0)
    final = check_messages(result.course.rows[:2000], nan_in_mode0=False)
    assert np.median(np.diff([m["t"] for m in final])) == pytest.approx(1 / swing.sample_rate,
                                                                         rel=0.01)


def test_a_slow_client_gets_the_latest_message_with_a_trail():
    sub = Subscriber()
    msgs = [{"t": k * 0.02, "phi_deg": float(k), "mode": 1} for k in range(3 * MAX_BURST)]
    for m in msgs[:MAX_BURST]:
        sub.push(m, dumps(m))
    assert len(sub.frames()) == MAX_BURST        # a small backlog: every message
    for m in msgs:
        sub.push(m, dumps(m))
    done = {"event": "done", "period_s": 1.25}
    sub.push(done, dumps(done))
    frames = [json.loads(f) for f in sub.frames()]
    assert len(frames) == 2
    assert frames[0]["t"] == msgs[-1]["t"] and len(frames[0]["trail"]) == len(msgs) - 1
    assert frames[1] == done


def test_hub_history_keeps_the_recent_course():
    hub = Hub(history_seconds=2.0)
    hub.start(source="x")
    hub.publish([{"t": k * 0.1, "phi_deg": 0.0, "mode": 1} for k in range(100)])
    assert hub.published == 100
    assert hub.history[0][0] >= 9.9 - 2.0 - 1e-9 and hub.history[-1][0] == pytest.approx(9.9)
    sub, frames = hub.subscribe()
    kinds = [json.loads(f).get("event") for f in frames]
    assert kinds == ["hello", "history", None]   # info, the recent course, the latest state
    hub.unsubscribe(sub)
    assert hub.clients == 0


def test_hub_settled_points_replace_the_history_over_their_times():
    """A ``settled`` event: the rows given again once a period old replace the history over
    their times (for pages that connect later), the later rows stay, and the pages get it."""
    hub = Hub(history_seconds=5.0)
    hub.start(source="x")
    hub.publish([{"t": k * 0.1, "phi_deg": 10.0, "mode": 1} for k in range(40)])
    sub, _ = hub.subscribe()
    hub.settle([[k * 0.1, 5.0, 1] for k in range(10, 20)])
    t = [p[0] for p in hub.history]
    assert t == sorted(t) and len(t) == 40
    assert [p[1] for p in hub.history] == [10.0] * 10 + [5.0] * 10 + [10.0] * 20
    (frame,) = [json.loads(f) for f in sub.frames()]
    assert frame["event"] == "settled" and len(frame["points"]) == 10
    hub.settle([])                                  # nothing settled: nothing sent
    assert sub.frames() == []


# ----------------------------------------------------------------------------- addresses

@pytest.mark.parametrize("text, expected", [("127.0.0.1:8000", ("127.0.0.1", 8000)),
                                            (":0", ("127.0.0.1", 0)),
                                            ("9000", ("127.0.0.1", 9000)),
                                            ("[::1]:8080", ("::1", 8080)),
                                            ("0.0.0.0:80", ("0.0.0.0", 80))])
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["host:port", "127.0.0.1:70000", "127.0.0.1:"])
def test_parse_address_rejects(text):
    with pytest.raises(ParameterError):
        parse_address(text)


def test_a_busy_port_is_a_clear_error():
    sock = bind_socket("127.0.0.1", 0)
    try:
        port = sock.getsockname()[1]
        with pytest.raises(PendulumIdError, match=f"cannot listen on 127.0.0.1:{port}"):
            bind_socket("127.0.0.1", port).close()
    finally:
        sock.close()


@pytest.mark.parametrize("extra, message",
                         [(["--speed", "0"], "--speed must be a positive number"),
                          (["--web", "nowhere:x"], "--web: expected HOST:PORT")])
def test_replay_bad_options_exit_2(tmp_path, capsys, swing, extra, message):
    path = tmp_path / "rec.csv"
    write_csv(swing, path)
    code = main(["replay", str(path), "--radius", "0.42", *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("pendulum-id: error: ") and err.count("\n") == 1
    assert message in err


def test_replay_missing_file_exit_2(tmp_path, capsys):
    code = main(["replay", str(tmp_path / "none.csv"), "--web", "127.0.0.1:0"])
    assert code == 2
    assert "none.csv: no such file" in capsys.readouterr().err


# ----------------------------------------------------------------------------- app, no browser

def _ws_url(url: str) -> str:
    return url.replace("http://", "ws://") + "ws"


def split_frames(frames: list[dict]) -> tuple[list[dict], dict | None, list[dict]]:
    """The data messages of a stream before the final result's ``course`` event, that event
    (None if there is none) and the data messages after it."""
    k = next((i for i, m in enumerate(frames) if m.get("event") == "course"), len(frames))
    data = lambda part: [m for m in part if "event" not in m]   # noqa: E731
    return data(frames[:k]), (frames[k] if k < len(frames) else None), data(frames[k + 1:])


def check_final_course(course: dict | None, after: list[dict], done: dict, result) -> None:
    """The end of the fit's course as sent after the stream: its points are the result's
    course (every ~20 ms over the last 20 s or all of it, ending at its last row); the data
    message after it marks the result's last amplitude on it and predicts nothing."""
    assert course is not None and len(after) == 1
    pts = np.array([[np.nan if v is None else v for v in p] for p in course["points"]])
    rows = result.course.rows
    assert pts[-1, 0] == pytest.approx(rows[-1, 0], abs=1e-4)
    assert pts[-1, 0] - pts[0, 0] == pytest.approx(min(20.0, rows[-1, 0] - rows[0, 0]),
                                                   abs=0.05)
    assert np.median(np.diff(pts[:, 0])) == pytest.approx(0.02, abs=0.003)
    k = np.searchsorted(rows[:, 0], pts[:, 0] - 5e-5)
    assert np.allclose(pts[:, 1], np.degrees(rows[k, 1]), atol=1e-3, equal_nan=True)
    m = after[0]
    assert m["t"] == pytest.approx(pts[-1, 0]) and m["course_omega1_rad_s"] is None
    assert m["course_turn_deg"] == pytest.approx(done["amplitude_deg"], abs=1e-5)
    assert m["period_s"] == pytest.approx(done["period_s"], rel=1e-5)
    te, pe = course_extreme(pts[:, 0], pts[:, 1], m["course_turn_t"])
    assert m["course_turn_deg"] == pytest.approx(pe, abs=0.02)
    assert m["course_turn_t"] == pytest.approx(te, abs=0.021)


@pytest.mark.parametrize("method", METHODS)
def test_app_serves_page_assets_and_streams(swing, analysed, method):
    """The page, its assets and /ws: every row the replay streamed reaches the page, then the
    final result (the improved method's with its standard errors and model, after a note)."""
    import httpx
    from websockets.sync.client import connect
    rec = swing
    config, result = analysed(method)
    hub = Hub()
    replay = Replay(rec, config, hub, speed=50.0)
    with running(create_app(hub, replay)) as url:
        page = httpx.get(url, timeout=5)
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert "default-src 'self'" in page.headers["content-security-policy"]
        for asset in ("static/app.js", "static/style.css"):
            assert httpx.get(url + asset, timeout=5).status_code == 200
        assert "http://" not in page.text and "https://" not in page.text
        with connect(_ws_url(url), open_timeout=5) as ws:
            hello = json.loads(ws.recv(timeout=5))
            assert hello["event"] == "hello"
            frames = []
            while not frames or frames[-1].get("event") != "done":
                frames.append(json.loads(ws.recv(timeout=10)))
        done = frames[-1]
        notes = [m for m in frames if m.get("event") == "note"]
        data, course, after = split_frames(frames)
        assert all(KEYS <= set(m) for m in data)
        rows = sum(1 + len(m.get("trail", [])) for m in data)
        streamed = replay.rows_published
        assert rows == streamed == len(replay.analyzer.course)   # every row reached the page
        state = httpx.get(url + "api/state", timeout=5).json()
        assert state["published"] == streamed
        assert state["final"]["period_s"] == done["period_s"]
    d = result.to_dict()
    assert replay.result is not None and replay.result.method == method
    assert done["method"] == method
    assert done["period_s"] == pytest.approx(d["period_s"]["average"], rel=1e-9)
    assert done["delta_per_s"] == pytest.approx(d["delta_per_s"]["average"], rel=1e-9)
    assert done["amplitudes"] == len(d["amplitudes"])
    if method == "paper":
        assert rows == len(result.course) and not notes
        assert "period_se_s" not in done
        assert course is None and not after     # the course streamed is the result's
    else:
        assert 5 * rows < len(result.course)      # provisional rows, not the final course
        assert len(notes) == 1 and "fitting" in notes[0]["text"]
        check_final_course(course, after, done, replay.result)
        se = d["uncertainties"]["table2"]
        assert done["period_se_s"] == pytest.approx(se["period_s"]["average"], rel=1e-9)
        assert 0 < done["period_se_s"] < 1e-3
        assert done["delta_se_per_s"] == pytest.approx(se["delta_per_s"]["average"], rel=1e-9)
        assert done["T0_s"] == pytest.approx(d["period_model"]["T0_s"], rel=1e-12)
        assert done["T0_s"] < done["period_s"]   # a finite amplitude swings slower
        assert done["damping_law"] == d["damping"]["law"]


# ----------------------------------------------------------------------------- marks and ghost

@pytest.fixture(scope="module")
def fading():
    """A swing that fades into the paper's mode 2: released at -16 deg, 30 s, 0.05 1/s; the
    last amplitudes are measured by arccos of a noisy a_n (coarse), the course keeps to the
    parameters frozen in Table 1 (here the measured last amplitude was 4.1 deg where the
    course turned at 3.2 deg)."""
    rec, _ = simulate(SimulationConfig(phi0_deg=-16.0, hold=1.0, duration=30.0, viscous=0.05,
                                       noise=0.03, seed=11))
    return rec


def ghost_at(m: dict, t: float) -> float:
    """The predicted course of a data message at time t, as the page draws it (app.js)."""
    tau = t - m["course_turn_t"]
    return (m["course_turn_deg"] * math.exp(m["course_delta_per_s"] * tau)
            * math.cos(m["course_omega1_rad_s"] * tau))


def course_extreme(t: np.ndarray, phi: np.ndarray, near: float) -> tuple[float, float]:
    """(t, phi) of the drawn course's largest |phi| within 0.1 s of ``near``."""
    w = np.flatnonzero(np.abs(t - near) <= 0.1)
    assert len(w) >= 5 and np.all(np.isfinite(phi[w])), f"no course drawn around {near}"
    k = w[np.argmax(np.abs(phi[w]))]
    return float(t[k]), float(phi[k])


@pytest.fixture(scope="module")
def fading_replayed(fading):
    """``fading_replayed(method)``: a replay of ``fading`` at speed 400 (cached): what the
    driver published (``info``, ``sent``: every data message, ``done``) and what a page got
    over /ws (``frames``)."""
    from websockets.sync.client import connect
    cache: dict = {}

    def get(method: str) -> dict:
        if method not in cache:
            config = AnalysisConfig(sample_rate=fading.sample_rate, radius=RADIUS,
                                    method=method)
            hub, sent = Hub(), []
            publish = hub.publish
            hub.publish = lambda messages: publish(sent.extend(messages) or messages)
            frames = []
            replay = Replay(fading, config, hub, speed=400.0)
            with running(create_app(hub, replay)) as url:
                with connect(_ws_url(url), open_timeout=5) as ws:
                    while not frames or frames[-1].get("event") != "done":
                        frames.append(json.loads(ws.recv(timeout=10)))
            cache[method] = {"info": dict(hub.info), "sent": sent, "done": hub.final,
                             "frames": frames, "result": replay.result}
        return cache[method]
    return get


@pytest.mark.parametrize("method", METHODS)
def test_end_of_replay_mark_and_ghost_lie_on_the_drawn_course(fading_replayed, method):
    """What /ws sends at the end of a replay (issue 16): the last amplitude mark is the drawn
    course's own turning point (angle within 0.02 deg, time within a row), and the predicted
    course starts at the course's angle at that moment (within 0.01 deg). With the improved
    method the fit's course follows, its mark the final result's last amplitude."""
    replayed = fading_replayed(method)
    frames = replayed["frames"]
    data, course, after = split_frames(frames)
    done = frames[-1]
    if method == "paper":
        assert course is None and not after
    else:
        check_final_course(course, after, done, replayed["result"])
    points = [p for m in data for p in m.get("trail", []) + [[m["t"], m["phi_deg"], m["mode"]]]]
    t = np.array([p[0] for p in points])
    phi = np.array([np.nan if p[1] is None else p[1] for p in points])
    assert np.all(np.diff(t) > 0) and t[-1] > 29.9
    last = data[-1]
    assert last["mode"] == 2                      # faded below 10 deg: frozen parameters
    assert 29.9 - 1.3 < last["course_turn_t"] <= last["t"]   # within the last period
    te, pe = course_extreme(t, phi, last["course_turn_t"])
    assert last["course_turn_deg"] == pytest.approx(pe, abs=0.02)
    assert last["course_turn_t"] == pytest.approx(te, abs=0.021)    # rows ~20 ms apart
    assert ghost_at(last, last["t"]) == pytest.approx(last["phi_deg"], abs=0.01)
    # the measured amplitude stays on the panel: the final one at the end
    assert done["amplitude_deg"] is not None and last["amplitude_deg"] is not None


@pytest.mark.parametrize("rec_name", ["swing", "fading"])
def test_every_block_sends_a_mark_and_ghost_of_its_course(request, rec_name):
    """The paper's course fed 10 samples at a time (one row, as a replay at speed 1 does):
    after every block the message's ghost starts at the row's angle (0.01 deg), and its mark
    is the drawn course's turning point - in mode 2 within 0.03 deg; in mode 1 within the
    prediction error of that amplitude (eq. 6) + 0.03 deg, since the rows up to its detection
    came from the prediction made at the amplitude before."""
    from pendulum_id.methods import make_method
    from pendulum_id.web.hub import analyzer_state
    rec = request.getfixturevalue(rec_name)
    an = make_method(AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS,
                                    method="paper"))
    pts, last = [], []
    for k in range(0, len(rec.t), 10):
        rows = an.feed(rec.t[k:k + 10], rec.a_t[k:k + 10], rec.a_n[k:k + 10])
        msgs = course_messages(rows.rows, analyzer_state(an))
        pts += [(m["t"], np.nan if m["phi_deg"] is None else m["phi_deg"]) for m in msgs]
        if msgs and msgs[-1]["mode"] in (1, 2):
            last.append(msgs[-1])
    t, phi = np.array(pts).T
    errors = {round(p.t, 6): abs(math.degrees(p.error)) for p in an.predictor.predictions}
    assert len(last) > 0.8 * (len(t) - np.sum(t < 4.0))   # modes 1/2 from ~4 s on
    checked = {1: 0, 2: 0}
    for m in last:
        assert ghost_at(m, m["t"]) == pytest.approx(m["phi_deg"], abs=0.01), m
        turn = m["course_turn_t"]
        assert turn <= m["t"] + 1e-4             # (t is sent to 0.1 ms)
        w = np.abs(t - turn) <= 0.1
        if turn + 0.1 > m["t"] or not np.all(np.isfinite(phi[w])):
            continue                    # the course around it not drawn (yet, or mode 0)
        _, pe = course_extreme(t, phi, turn)
        measured = round(m["amplitude_t"], 6) == round(turn, 6)
        slack = errors.get(round(turn, 6), 0.0) if measured else 0.0
        assert abs(m["course_turn_deg"] - pe) <= slack + 0.03, (m, pe, slack)
        checked[m["mode"]] += 1
    assert checked[1] > 100 and (checked[2] > 100) == (rec_name == "fading")


def test_cross_site_websocket_is_refused():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    with running(create_app(Hub())) as url:
        with pytest.raises(InvalidStatus):
            with connect(_ws_url(url), origin="http://evil.example", open_timeout=5) as ws:
                ws.recv(timeout=5)


def test_a_page_of_another_host_name_is_refused():
    """DNS rebinding: a site's name pointed at 127.0.0.1, and a matching Origin. Neither
    /api/state nor /ws answers it; the server's own addresses do."""
    import socket

    import httpx
    from websockets.sync.client import connect
    with running(create_app(Hub(), hosts=("pendulum.lab",))) as url:
        port = url.rstrip("/").rsplit(":", 1)[1]
        evil = f"evil.example:{port}"
        r = httpx.get(url + "api/state", headers={"Host": evil}, timeout=5)
        assert r.status_code == 421 and "unknown Host" in r.text
        for host, status in ((evil, b"403"), (f"127.0.0.1:{port}", b"101")):
            # the upgrade by hand: Host and Origin of the same (rebound) site
            with socket.create_connection(("127.0.0.1", int(port)), timeout=5) as sk:
                sk.sendall((f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n"
                            "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                            f"Sec-WebSocket-Version: 13\r\nOrigin: http://{host}\r\n\r\n").encode())
                assert sk.recv(200).split(b"\r\n")[0].split()[1] == status, host
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"pendulum.lab:{port}"):
            assert httpx.get(url + "api/state", headers={"Host": host},
                             timeout=5).status_code == 200, host
        with connect(_ws_url(url), open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["event"] == "hello"


@pytest.mark.parametrize("method", METHODS)
def test_live_session_feeds_the_view(swing, analysed, method):
    """``live --web``: the LiveSession's on_update hook drives the view; the pages get every
    row the session streamed and, at the end, the session's result."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from pendulum_id.live.session import LiveSession
    from pendulum_id.web.live import LiveView
    rec = swing
    _, result = analysed(method)
    session = LiveSession(lambda rate: AnalysisConfig(sample_rate=rate, radius=RADIUS,
                                                      method=method),
                          protocol="text", rate=rec.sample_rate)
    view = LiveView("127.0.0.1:0", label="socket://test")
    url = view.attach(session, announce=False)
    streamed: list[int] = []
    session.on_update.append(lambda source, rows, status: streamed.append(len(rows)))
    messages = []
    try:
        with connect(_ws_url(url), open_timeout=5) as ws:
            first = json.loads(ws.recv(timeout=5))
            assert first["event"] == "hello" and first["method"] == method
            lines = [f"{t!r} {a!r} {n!r}\n" for t, a, n in
                     zip(rec.t.tolist(), rec.a_t.tolist(), rec.a_n.tolist())]
            for k in range(0, len(lines), 250):
                session.feed_bytes("".join(lines[k:k + 250]).encode())
            session.finish()
            view.close(session)
            try:
                while True:
                    messages.append(json.loads(ws.recv(timeout=5)))
            except ConnectionClosed:
                pass
    finally:
        view.close()
    data, course, after = split_frames(messages)
    done = [m for m in messages if m.get("event") == "done"]
    assert all(KEYS <= set(m) for m in data)
    rows = sum(1 + len(m.get("trail", [])) for m in data)
    assert rows == sum(streamed) > 0               # every row the session streamed
    if method == "paper":
        assert rows == len(result.course)
        assert course is None and not after
    else:
        assert 5 * rows < len(result.course)      # provisional rows, not the final course
        check_final_course(course, after, done[0], session.result)
    assert any(m["mode"] == 1 and m["period_s"] for m in data)
    last = data[-1]                                # the course's own mark and model go too
    assert last["mode"] == 1 and last["course_turn_t"] <= last["t"] + 1e-4
    assert ghost_at(last, last["t"]) == pytest.approx(last["phi_deg"], abs=0.01)
    assert len(done) == 1
    assert done[0]["method"] == method
    assert done[0]["period_s"] == pytest.approx(result.to_dict()["period_s"]["average"],
                                                rel=1e-6)
    assert (done[0].get("period_se_s") is not None) == (method == "improved")


def test_live_has_the_web_option():
    from pendulum_id.cli import build_parser
    args = build_parser().parse_args(["live", "--port", "loop://", "--web", "127.0.0.1:0"])
    assert args.web == "127.0.0.1:0"


def test_replay_command_serves_and_stops(tmp_path, swing):
    """The real command in a subprocess: serves on an ephemeral port, stops on Ctrl-C."""
    import httpx
    path = tmp_path / "rec.csv"
    write_csv(swing, path)
    exe = Path(sys.executable).parent / "pendulum-id"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "pendulum_id.cli"]
    proc = subprocess.Popen(cmd + ["replay", str(path), "--radius", "0.42", "--speed", "4",
                                   "--web", "127.0.0.1:0", "--no-wait", "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:")
        assert "pendulum-id" in httpx.get(url, timeout=5).text
        deadline = time.monotonic() + 10
        while httpx.get(url + "api/state", timeout=5).json()["published"] == 0:
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert "Traceback" not in err
    assert proc.returncode == 0                    # Ctrl-C is the normal way to stop it


# ----------------------------------------------------------------------------- in a browser

@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    pw = sync_api.sync_playwright().start()
    b = None
    errors = []
    for kwargs in ({"executable_path": CHROMIUM} if os.path.exists(CHROMIUM) else None, {}):
        if kwargs is None:
            continue
        try:
            b = pw.chromium.launch(headless=True, args=CHROMIUM_ARGS, **kwargs)
            break
        except Exception as exc:              # noqa: BLE001 - any failure: try the next
            errors.append(str(exc).splitlines()[0])
    if b is None:
        pw.stop()
        pytest.skip(f"no browser can be had: {'; '.join(errors)}")
    yield b
    b.close()
    pw.stop()


def _png_region(png: bytes, box: tuple[int, int, int, int]) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB").crop(box), dtype=int)


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1120, "height": 860})
    problems, foreign = [], []
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    origin = url.rstrip("/")
    page.on("request", lambda r: None if r.url.startswith(origin) or r.url.startswith("data:")
            else foreign.append(r.url))
    page.on("websocket", lambda ws: None if ws.url.startswith(origin.replace("http", "ws"))
            else foreign.append(ws.url))
    page.goto(url)
    return page, problems, foreign


def _wait(page, expression: str, timeout: float = 10.0) -> None:
    """Poll ``expression`` in the page until true (wait_for_function evaluates strings, which
    the page's Content-Security-Policy forbids)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {expression}")
        time.sleep(0.05)


def _blue_columns(page, canvas: str = "chart") -> int:
    """Columns of the canvas holding a pixel of the angle line's blue (#1f5fa8)."""
    return page.evaluate("""(id) => {
        const c = document.getElementById(id);
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        const cols = new Set();
        for (let i = 0; i < d.length; i += 4)
            if (Math.abs(d[i] - 0x1f) < 40 && Math.abs(d[i+1] - 0x5f) < 40
                && Math.abs(d[i+2] - 0xa8) < 40) cols.add((i / 4) % c.width);
        return cols.size; }""", canvas)


def _next_draw(page) -> None:
    """Wait until the page has drawn once more (``pendulumView.draws`` counts its draws)."""
    n = page.evaluate("pendulumView.draws")
    _wait(page, f"pendulumView.draws > {n}", 5)


def test_page_in_the_browser(browser, swing, analysed):
    """At speed 1, the default (improved) method: the page loads, the arm moves, the chart
    fills, >= 25 updates a second, the panel's period is within 1 % of the batch analysis's
    while running (the provisional one) and the analysis's at the end, with its standard error
    and the period model."""
    rec = swing
    config, result = analysed("improved")
    d = result.to_dict()
    period = d["period_s"]["average"]
    hub = Hub()
    app = create_app(hub, Replay(rec, config, hub, speed=1.0))
    with running(app) as url:
        page, problems, foreign = _open(browser, url)
        try:
            assert page.title().startswith("pendulum-id")
            _wait(page, "window.pendulumView && pendulumView.connected", 5)
            _wait(page, "pendulumView.last && pendulumView.last.mode === 1", 10)
            canvas = page.locator("#pendulum")
            box = canvas.bounding_box()
            # the arm's region: below the pivot, above the text line at the bottom
            region = (0, 40, int(box["width"]), int(box["height"]) - 40)
            # near the bottom, then well out to a side: never the same place (a fixed delay
            # could straddle a turning point and find the arm where it was)
            # each shot after a draw of the angle waited for (a busy machine's browser can
            # be a frame behind the data it has: 487 pixels changed, the same frame twice)
            # (8 and 16 deg left 1497 pixels changed once on a busy CI machine, the threshold
            # 1500: the arm's sweep grows with the angle between the shots)
            _wait(page, "Math.abs(pendulumView.last.phi_deg) < 5", 5)
            _next_draw(page)
            shot1 = canvas.screenshot()
            _wait(page, "Math.abs(pendulumView.last.phi_deg) > 18", 5)
            _next_draw(page)
            shot2 = canvas.screenshot()
            a, b = _png_region(shot1, region), _png_region(shot2, region)
            changed = int((np.abs(a - b).max(axis=2) > 60).sum())
            assert changed > 1500, f"the arm did not move ({changed} pixels changed)"

            _wait(page, "pendulumView.last.t >= 6", 10)
            rate = page.evaluate("pendulumView.rate")
            assert rate >= 25, f"{rate} updates a second"
            points = page.evaluate("pendulumView.points.length")
            assert points >= 250                   # 5.5 s of course at ~50 rows/s
            filled = _blue_columns(page)
            assert filled > 150                    # ~3 s of a 12 s wide chart, at least
            shown = float(page.locator("#p-period").inner_text())
            assert shown == pytest.approx(period, rel=0.01)
            assert page.locator("#p-mode").inner_text().startswith("1")

            _wait(page, "pendulumView.final !== null", 10)
            page.wait_for_timeout(100)
            final = float(page.locator("#p-period").inner_text())
            assert final == pytest.approx(period, rel=1e-4)
            se = d["uncertainties"]["table2"]["period_s"]["average"]
            unit = page.locator("#u-period").inner_text()
            assert unit.startswith("± ") and unit.endswith(" s")
            assert float(unit.split()[1]) == pytest.approx(se, rel=0.05)
            assert page.locator("#p-T0").is_visible()
            assert float(page.locator("#p-T0").inner_text()) == pytest.approx(
                d["period_model"]["T0_s"], abs=1e-5)
            assert page.locator("#p-law").inner_text() == d["damping"]["law"]
            assert "improved" in page.locator("#p-note").inner_text()
            assert _blue_columns(page) > filled + 100  # the chart went on filling
            assert "finished" in page.locator("#status").inner_text()
            assert not problems, problems
            assert not foreign, f"requests to elsewhere: {foreign}"
        finally:
            page.close()


def test_the_page_redraws_the_settled_rows(browser):
    """Rows that settle (given again a period on, ``settled`` events) replace what the page
    drew over their times; the rows after them stay; a page that connects later draws them
    from the history."""
    hub = Hub()
    rows = np.column_stack([np.arange(200) * 0.02, np.full(200, math.radians(10.0)),
                            np.zeros(200), np.zeros(200), np.ones(200)])

    async def driver():
        await hub.wait_for_client()
        hub.start(source="test", kind="replay")
        hub.publish(course_messages(rows, STATE))
        await asyncio.sleep(0.3)
        hub.settle([[round(k * 0.02, 4), 5.0, 1] for k in range(50, 100)])
        await asyncio.sleep(60)

    with running(create_app(hub, driver)) as url:
        for _ in range(2):                  # the page that saw it, then one that comes later
            page, problems, foreign = _open(browser, url)
            try:
                _wait(page, "pendulumView.settledT !== null || (pendulumView.points.length"
                            " === 200 && pendulumView.points[60][1] === 5)", 10)
                pts = np.array(page.evaluate("pendulumView.points"), dtype=float)
                assert len(pts) == 200 and np.all(np.diff(pts[:, 0]) > 0)
                settled = (pts[:, 0] >= 1.0 - 1e-9) & (pts[:, 0] <= 1.98 + 1e-9)
                assert settled.sum() == 50
                assert_allclose(pts[settled, 1], 5.0)
                assert_allclose(pts[~settled, 1], 10.0)
                assert not problems, problems
            finally:
                page.close()


def test_page_on_the_demo_recording_fast(browser):
    """The demo recording at speed 80 (messages coalesced with trails): the chart still fills
    and the final period is the analysis's. (The paper's method: this is about the page.)"""
    rec, _ = simulate(paper_demo_config())
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS, method="paper")
    period = analyze(rec, config=config).to_dict()["period_s"]["average"]
    hub = Hub()
    with running(create_app(hub, Replay(rec, config, hub, speed=80.0))) as url:
        page, problems, foreign = _open(browser, url)
        try:
            _wait(page, "pendulumView.final !== null", 20)
            page.wait_for_timeout(100)
            assert float(page.locator("#p-period").inner_text()) == pytest.approx(period,
                                                                                  rel=1e-4)
            assert page.locator("#u-period").inner_text() == "s"   # no standard error
            assert not page.locator("#p-T0").is_visible()
            pts = page.evaluate("pendulumView.points")
            t = np.array([p[0] for p in pts])
            assert t[-1] - t[0] >= 10.0 and np.all(np.diff(t) > 0)
            assert np.median(np.diff(t)) < 0.03   # the trails filled in every row
            assert _blue_columns(page) > 400       # 10 s of swing in a 12 s wide chart
            assert not problems, problems
            assert not foreign, foreign
        finally:
            page.close()


# the layout check, in the page: what sticks out of the viewport or is cut
LAYOUT = """() => {
    const W = window.innerWidth, out = [];
    const name = (e) => e.tagName.toLowerCase() + (e.id ? '#' + e.id : '')
        + (e.className && typeof e.className === 'string' ? '.' + e.className : '');
    if (document.documentElement.scrollWidth > W)
        out.push(`document ${document.documentElement.scrollWidth} px wide`);
    for (const e of document.body.querySelectorAll('*')) {
        const r = e.getBoundingClientRect(), st = getComputedStyle(e);
        if (!r.width || !r.height || st.visibility === 'hidden') continue;
        if (r.left < -0.5 || r.right > W + 0.5)
            out.push(`${name(e)} spans ${r.left.toFixed(1)}..${r.right.toFixed(1)}`);
    }
    for (const e of document.querySelectorAll('header, header *'))
        if (e.scrollWidth > e.clientWidth)
            out.push(`${name(e)} cut: ${e.scrollWidth} > ${e.clientWidth} px`);
    const dpr = window.devicePixelRatio || 1;
    for (const c of document.querySelectorAll('canvas')) {
        const box = c.parentElement, ps = getComputedStyle(box);
        const inner = box.clientWidth - parseFloat(ps.paddingLeft) - parseFloat(ps.paddingRight);
        const want = c.id === 'pendulum' ? Math.min(440, inner) : inner;
        if (Math.abs(c.clientWidth - want) > 1)
            out.push(`canvas#${c.id} ${c.clientWidth} px in a ${inner} px container`);
        if (c.width !== Math.round(c.clientWidth * dpr)
                || c.height !== Math.round(c.clientHeight * dpr))
            out.push(`canvas#${c.id} drawn at ${c.width}x${c.height} for `
                     + `${c.clientWidth}x${c.clientHeight} css px`);
    }
    return out;
}"""

RED_NEAR = """([x, y]) => {
    const c = document.getElementById('chart'), dpr = window.devicePixelRatio || 1;
    const d = c.getContext('2d').getImageData(Math.round(x * dpr) - 2, Math.round(y * dpr) - 2,
                                              5, 5).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4)
        if (Math.abs(d[i] - 0xc0) < 30 && Math.abs(d[i+1] - 0x39) < 30
            && Math.abs(d[i+2] - 0x2b) < 30) n++;
    return n; }"""


def test_page_fits_a_phone_and_a_desktop(browser, fading_replayed):
    """Issue 16: at 390 px (a phone) and 1280 px nothing sticks out of the viewport, the
    header's text (a long source name) is not cut, the canvases take their containers' width
    with their pixels sized to it, also after a resize. The pages are shown an improved
    replay of ``fading`` as it was sent: at the end of the stream the chart's red mark is drawn
    where the course turned and the ghost starts where the course ends; then the fit's course
    and the final result (the widest panel), the mark on that course. Screenshots in /tmp
    (pendulum-id-390.png, pendulum-id-1280.png), for a look by eye."""
    replayed = fading_replayed("improved")
    _, course, after = split_frames(replayed["frames"])
    source = "/work/shared/data/real/harinlee_phone_string/l2LongTheta45.csv"
    hub = Hub()
    hub.start(**{**replayed["info"], "source": source})
    hub.publish(replayed["sent"])
    end_t = replayed["sent"][-1]["t"]
    with running(create_app(hub)) as url:
        pages = {}
        try:
            for width, height in ((390, 844), (1280, 900)):
                page, problems, foreign = _open(browser, url)
                page.set_viewport_size({"width": width, "height": height})
                pages[width] = page, problems, foreign
            for width, (page, problems, foreign) in pages.items():
                _wait(page, f"pendulumView.last && pendulumView.last.t === {end_t}", 10)
                page.wait_for_timeout(100)         # drawn since
                assert page.evaluate(LAYOUT) == [], width
                drawn = page.evaluate("pendulumView.drawn")
                assert page.evaluate("pendulumView.last.mode") == 2 and drawn["mark"]
                assert page.evaluate(RED_NEAR, drawn["mark"]) >= 3, width
                assert drawn["ghostStart"][0] == pytest.approx(drawn["courseEnd"][0], abs=0.01)
                assert drawn["ghostStart"][1] == pytest.approx(drawn["courseEnd"][1], abs=0.5)
            hub.call_threadsafe("replace_course", course, after[0])
            hub.call_threadsafe("finish", {k: v for k, v in replayed["done"].items()
                                           if k != "event"})
            for width, (page, problems, foreign) in pages.items():
                page.bring_to_front()              # (a page behind another draws no frames)
                _wait(page, "pendulumView.final !== null", 10)
                page.wait_for_timeout(100)
                assert source in page.locator("#source").inner_text()
                assert page.evaluate(LAYOUT) == [], width
                page.screenshot(path=f"/tmp/pendulum-id-{width}.png", full_page=True)
                drawn = page.evaluate("pendulumView.drawn")
                assert drawn["ghostStart"] is None          # nothing predicted past the end
                assert page.evaluate(RED_NEAR, drawn["mark"]) >= 3, width
                shown = float(page.locator("#p-amp").inner_text())
                assert shown == pytest.approx(after[0]["course_turn_deg"], abs=0.006)
                assert not problems, problems
                assert not foreign, foreign
            page = pages[1280][0]                  # a desktop window made narrow, and back
            page.bring_to_front()                  # (a page behind another draws no frames)
            for width in (390, 1280):
                draws = page.evaluate("pendulumView.draws")
                page.set_viewport_size({"width": width, "height": 900})
                _wait(page, f"pendulumView.draws > {draws}", 5)
                assert page.evaluate(LAYOUT) == [], f"resized to {width}"
            narrow = pages[390][0].locator("#chart").bounding_box()
            wide = page.locator("#chart").bounding_box()
            assert narrow["width"] < 390 < wide["width"]
        finally:
            for page, _, _ in pages.values():
                page.close()


def test_free_swing_replay_marks_its_last_amplitude_on_its_course():
    """A phone's gravity-free recording goes to the free-swing analysis, whose course comes at
    the end: the last message marks its last amplitude, a point of that course (0.1 deg,
    one row), and predicts nothing (no course model)."""
    from conftest import REAL

    from pendulum_id.api import load
    path = REAL / "harinlee_phone_string" / "l2LongTheta25.csv"
    if not path.exists():
        pytest.skip(f"no {path}")
    rec = load(path)
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=0.2585)
    hub, sent = Hub(), []
    publish = hub.publish
    hub.publish = lambda messages: publish(sent.extend(messages) or messages)
    replay = Replay(rec, config, hub, speed=1e4, wait_for_client=False, tick=0.001)
    # in a thread of its own: Playwright's sync API may hold this thread's event loop
    worker = threading.Thread(target=asyncio.run, args=(replay.run(),))
    worker.start()
    worker.join(60)
    assert replay.result.method == "freeswing"
    t = np.array([m["t"] for m in sent])
    phi = np.array([np.nan if m["phi_deg"] is None else m["phi_deg"] for m in sent])
    last = sent[-1]
    assert last["mode"] in (1, 2)
    assert last["course_turn_deg"] == pytest.approx(last["amplitude_deg"])
    te, pe = course_extreme(t, phi, last["course_turn_t"])
    assert last["course_turn_deg"] == pytest.approx(pe, abs=0.1)
    assert last["course_turn_t"] == pytest.approx(te, abs=0.03)
    assert last["course_omega1_rad_s"] is None     # the page draws no predicted course
