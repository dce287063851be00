#!/usr/bin/env python3
"""Real-time figures of ``pendulum-id live`` (issue 5), run by hand::

    .venv/bin/python benchmarks/bench_live.py            # everything (~3-4 min)
    .venv/bin/python benchmarks/bench_live.py --quick    # shorter runs (~1 min)
    .venv/bin/python benchmarks/bench_live.py --parts memory   # 10 sensor hours (~30 min)
    .venv/bin/python benchmarks/bench_live.py --parts steady   # a half hour, 3 feeds (~1 min)

What it measures (the paper's method; the improved one where it says so):

1. **Latency at 500 Hz, one sensor, real time.** A sender process plays a simulated 500 Hz
   recording as XBee frames (20 samples, one every 40 ms) over TCP on 127.0.0.1 at speed 1,
   logging the ``time.perf_counter()`` of every write (CLOCK_MONOTONIC, the same clock in
   both processes). This process runs the live driver (``Link`` on ``socket://``,
   ``LiveSession`` writing the angle file, flushed after every batch, i.e. the CLI's
   default) and records, for each frame,

   - *arrival -> written*: from the moment ``Link.read`` returned the frame's bytes to the
     moment its angle rows were written and flushed (the update hook runs right after the
     flush) -- the issue's "latency from a frame's arrival to its angle being written";
   - *sent -> written*: from the sender's write, so loopback TCP and the wake-up are in;
   - *sample age*: from the instant the newest sample of the rows was taken to its row being
     written (includes the frame's own 40 ms, the decimation and the one sample the
     spike check holds back: the algorithmic delay, not a processing cost).

   The CPU share of one core is this process's CPU time (user + system) over the run.
2. **How many 500 Hz sensors one core can follow** (offline, as fast as it goes): N sensors
   (the emulator's ``--sensors N``: same recording, own addresses) interleaved on one link;
   the byte stream is cut into the reads a real-time link gives every 10 ms and fed to one
   ``LiveSession`` writing N angle files; capacity = N x recording seconds / CPU seconds.
   With ``--batch`` 0 (every read analysed at once: one 20-sample frame per sensor and
   call, lowest latency) and with 0.2 s and 1 s batches (fewer, larger Analyzer calls).
   The recording (paper pendulum, released at -40 deg after 0.5 s, light damping
   0.005 1/s so it swings all along) keeps the analysis on its costly swinging path.
3. **Follow in real time**: N sensors sent at speed 1 over TCP by the sender process,
   analysed live by this process for the run's duration: CPU share, latency, and whether the
   analysis keeps up (the newest sample's age stays bounded).

4. **Running accuracy of the improved method** (``--parts running``, issue 13): the rows
   ``feed`` returns (the angle tracker's, parameterised by provisional identifications) fed
   frame by frame (40 ms), against the simulator's truth, for the paper's pendulum (130 s,
   501 Hz) and the crane (scenario ``crane``, 240 s, 200 Hz): the rows as written (each in
   the call that delivers its last sample), the rows from one period after the first
   identification on, the amplitudes ``status()`` reports (error, and how long after the
   turning point), the CPU of each identification, and the tracker's own cost per sample
   (sensors per core at 500 Hz). The identifications are applied at once here
   (``background = False``: the same figures on every run); live they land from the worker
   process their CPU time later.
5. **The cost of a long stream** (``--parts steady``, issue 13): the improved method fed a
   half hour of the paper's pendulum swinging all along, in 40 ms frames and in the 0.2 s
   and 1 s batches of ``live --batch``, its identifications made in this process so their
   CPU counts: sensors per core at 500 Hz (a 10 s capacity run above sees only the first
   identifications, which come each time the turning points double).
6. **A live session's memory over hours** (``--parts memory``, not in the default parts;
   issue 13): ``emulate --serve --speed 0`` plays a simulated recording that swings all
   along (10 h at 500 Hz; ``--memory-hours``) into ``live --port socket://`` with the
   improved method; the live process's VmRSS against the sensor time its angle file
   reached (after 1 h and after 10 h should be the same), then the peak of the end-of-run
   fit over the whole run; and the live JSON against ``analyze`` of the raw file the
   session kept (``--raw-out``).
7. **The running course through the real parts** (``--parts link``, issue 13): a
   paper-like and a crane-like recording no test tunes to, through ``emulate --serve`` +
   ``live --port socket://`` (the angle file as written) and through ``replay --web`` read
   on ``/ws``, against the simulator's truth, and the jump where the final course replaces
   the running one at the end; the settled rows too (``OUT.settled.csv`` and the ``/ws``
   ``settled`` events: each row again once it is a period old), over the whole swing.

Results: a Markdown table, printed and written to ``benchmarks/out/live_results.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import cpu_model   # benchmarks/common.py (run from this folder's scripts)

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"
RATE = 500.0
RADIUS = 0.42
FRAME = 20


def _recording(duration: float, seed: int = 1):
    from pendulum_id.sim.simulate import SimulationConfig, simulate
    rec, _ = simulate(SimulationConfig(rate=RATE, duration=duration, noise=0.03, seed=seed,
                                       phi0_deg=-40.0, viscous=0.005, hold=0.5))
    return rec


def _configure(method: str):
    from pendulum_id import AnalysisConfig

    def make(rate):
        return AnalysisConfig(sample_rate=rate, radius=RADIUS, method=method)
    return make


_config = _configure("paper")


def _pct(x, q):
    return float(np.percentile(np.asarray(x), q)) if len(x) else float("nan")


# ----------------------------------------------------------------------------- sender process

def sender_main(port_file: str, log_file: str, sensors: int, duration: float) -> None:
    """Child process: serve one client the stream of ``sensors`` sensors in real time, log
    (perf_counter, bytes) per write and the playback's start."""
    from pendulum_id.live.emulate import EmulatorOptions, Playback, play
    rec = _recording(duration)
    pb = Playback(rec, EmulatorOptions(speed=1.0, sensors=sensors, frame_samples=FRAME))
    srv = socket.create_server(("127.0.0.1", 0))
    Path(port_file).write_text(str(srv.getsockname()[1]))
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    time.sleep(0.2)                     # pyserial discards the input while it opens
    log = []

    def write(data: bytes) -> None:
        log.append((time.perf_counter(), len(data)))
        conn.sendall(data)
    start = time.perf_counter()
    play(pb, write, 1.0)
    conn.close()
    srv.close()
    Path(log_file).write_text(json.dumps({"start": start, "t0": float(rec.t[0]),
                                          "writes": log}))


def _start_sender(tmp: Path, sensors: int, duration: float):
    port_file, log_file = tmp / f"port{sensors}", tmp / f"log{sensors}.json"
    for f in (port_file, log_file):
        if f.exists():
            f.unlink()
    p = subprocess.Popen([sys.executable, __file__, "--_sender", str(port_file), str(log_file),
                          str(sensors), str(duration)])
    deadline = time.monotonic() + 60
    while not port_file.exists() or not port_file.read_text():
        if time.monotonic() > deadline or p.poll() is not None:
            p.kill()
            raise RuntimeError("sender did not start")
        time.sleep(0.02)
    return p, int(port_file.read_text()), log_file


# ----------------------------------------------------------------------------- real-time runs

def realtime(tmp: Path, sensors: int, duration: float, method: str = "paper",
             batch: float | str = "auto") -> dict:
    """Live analysis of ``sensors`` real-time sensors over TCP (the CLI's default batch,
    "auto": one sensor frame by frame); latency, CPU share, lag."""
    from pendulum_id.live.link import Link
    from pendulum_id.live.session import LiveSession, run_session
    p, port, log_file = _start_sender(tmp, sensors, duration)
    try:
        folder = tmp / f"rt{sensors}{method}"
        folder.mkdir(exist_ok=True)
        session = LiveSession(_configure(method), angle_out=str(folder / "angle.csv"),
                              batch=batch)
        link = Link(f"socket://127.0.0.1:{port}", reconnect_timeout=5.0)
        link.open()
        arrival = {"t": None}
        lat_arrival, ages, cb_seq = [], [], []
        raw_read = link.read
        dec = session.decoder

        def read(timeout):
            data = raw_read(timeout)
            if data:
                arrival["t"] = time.perf_counter()
            return data
        link.read = read
        newest = {}

        def hook(source, rows, status):
            now = time.perf_counter()
            if arrival["t"] is not None:
                lat_arrival.append(now - arrival["t"])
            ages.append((now, float(rows[-1, 0])))
            if sensors == 1:
                cb_seq.append((now, dec.sources[source].last_seq))
            newest[source] = float(rows[-1, 0])
        session.on_update.append(hook)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        reason = run_session(session, link, duration=duration + 30)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        link.close()
        c1 = time.process_time()
        doc = session.finish(reason)
        cpu_finish = time.process_time() - c1
    finally:
        p.wait(30)
    log = json.loads(log_file.read_text())
    start, t0 = log["start"], log["t0"]
    # sample age: written minus the instant the row's newest sample was taken
    age = [now - (start + (t_row - t0)) for now, t_row in ages]
    e2e = []
    if sensors == 1:
        sends = [w[0] for w in log["writes"]]          # one write per frame at 1 sensor
        for now, seq in cb_seq:
            if seq is not None and seq < len(sends):
                e2e.append(now - sends[seq])
    n = len(age)
    q2 = float(np.mean(age[n // 4:n // 2])) if n >= 8 else float("nan")
    q4 = float(np.mean(age[3 * n // 4:])) if n >= 8 else float("nan")
    return {"sensors": sensors, "duration": duration, "reason": reason, "cpu_s": cpu,
            "batch": batch, "batch_s": session.batch_s,
            "method": method, "cpu_finish_s": cpu_finish, "age_q2": q2, "age_q4": q4,
            "wall_s": wall, "cpu_share": cpu / wall,
            "lat_p50": _pct(lat_arrival, 50), "lat_p99": _pct(lat_arrival, 99),
            "lat_max": max(lat_arrival) if lat_arrival else float("nan"),
            "e2e_p50": _pct(e2e, 50), "e2e_p99": _pct(e2e, 99),
            "age_p50": _pct(age, 50), "age_p99": _pct(age, 99),
            "age_last": age[-1] if age else float("nan"), "batches": len(lat_arrival),
            "frames": doc["link"]["frames"], "samples": doc["link"]["samples"],
            "lost": doc["link"]["lost_frames"], "bad": doc["link"]["bad_checksum"],
            "amplitudes": len(doc.get("amplitudes", []))}


# ----------------------------------------------------------------------------- offline capacity

def _chunks(items, read_interval):
    """The (time, bytes) reads a real-time link would deliver every ``read_interval`` s."""
    out, cur, edge = [], [], read_interval
    for due, data in items:
        while due >= edge:
            if cur:
                out.append((edge, b"".join(cur)))
                cur = []
            edge += read_interval
        cur.append(data)
    if cur:
        out.append((edge, b"".join(cur)))
    return out


def capacity(tmp: Path, sensors: int, duration: float, batch: float | str,
             read_interval: float = 0.01, files: bool = True, method: str = "paper") -> dict:
    from pendulum_id.live.emulate import EmulatorOptions, Playback
    from pendulum_id.live.session import LiveSession
    rec = _recording(duration)
    items = list(Playback(rec, EmulatorOptions(speed=0, sensors=sensors, frame_samples=FRAME)))
    reads = _chunks(items, read_interval)
    del items
    folder = tmp / f"cap{sensors}_{batch}_{method}"
    folder.mkdir(exist_ok=True)
    now = [0.0]
    session = LiveSession(_configure(method),
                          angle_out=str(folder / "angle.csv") if files else None,
                          batch=batch, clock=lambda: now[0])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for t, data in reads:
        now[0] = t
        session.feed_bytes(data, now=t)
    now[0] += 2.0
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    c1 = time.process_time()
    doc = session.finish()
    cpu_finish = time.process_time() - c1
    n_amp = [len(s["result"]["amplitudes"]) for s in doc["sources"][1:] if s.get("result")]
    return {"sensors": sensors, "batch": batch, "batch_s": session.batch_s,
            "duration": duration, "cpu_s": cpu,
            "method": method, "cpu_finish_s": cpu_finish,
            "finish_per_sensor_s": cpu_finish / sensors,
            "wall_s": wall, "sensors_per_core": sensors * rec.duration / cpu,
            "us_per_sample": cpu / doc["link"]["samples"] * 1e6,
            "reads": len(reads), "samples": doc["link"]["samples"],
            "amplitudes_first": len(doc.get("amplitudes", [])),
            "amplitudes_others_min": min(n_amp) if n_amp else None}


def breakdown(duration: float, sensors: int = 100) -> dict:
    """CPU per sample of the decoder alone and of the Analyzer alone, 20-sample frames."""
    from pendulum_id.core import physics
    from pendulum_id.live.emulate import EmulatorOptions, Playback
    from pendulum_id.methods import make_method
    from pendulum_id.live.protocol import Decoder
    rec = _recording(duration)
    data = b"".join(d for _, d in Playback(rec, EmulatorOptions(speed=0, sensors=sensors)))
    reads = [data[i:i + 8192] for i in range(0, len(data), 8192)]
    dec = Decoder()
    c0 = time.process_time()
    n = 0
    for r in reads:
        n += sum(len(b) for b in dec.feed(r))
    t_dec = time.process_time() - c0
    a_t = physics.counts_to_acceleration(physics.acceleration_to_counts(rec.a_t))
    a_n = physics.counts_to_acceleration(physics.acceleration_to_counts(rec.a_n))
    an = make_method(_config(RATE))
    c0 = time.process_time()
    for i in range(0, len(rec), FRAME):
        an.feed(rec.t[i:i + FRAME], a_t[i:i + FRAME], a_n[i:i + FRAME])
    an.finish()                         # swings all along: hold 0.5 s, light damping
    t_an = time.process_time() - c0
    return {"decoder_us_per_sample": t_dec / n * 1e6,
            "analyzer_us_per_sample": t_an / len(rec) * 1e6,
            "analyzer_us_per_frame": t_an / (len(rec) / FRAME) * 1e6}


# ----------------------------------------------------------------------------- running accuracy

def running(name: str) -> dict:
    """The improved method's running course on scenario ``name`` ("paper": the paper's
    pendulum, 130 s; "crane") fed in 40 ms frames, against the truth (see the docstring)."""
    from pendulum_id import AnalysisConfig
    from pendulum_id.methods.eomfit.method import EomFitMethod
    from pendulum_id.methods.eomfit.track import AngleTracker
    from pendulum_id.sim.scenarios import scenario
    from pendulum_id.sim.simulate import paper_demo_config, simulate
    cfg = paper_demo_config() if name == "paper" else scenario(name, rate=200.0)
    rec, truth = simulate(cfg)
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    m.background = False
    frame = max(1, int(round(0.04 * rec.sample_rate)))
    rows, seen, walls = [], {}, []
    c0 = time.process_time()
    for i in range(0, len(rec), frame):
        w0 = time.perf_counter()
        rows.append(m.feed(rec.t[i:i + frame], rec.a_t[i:i + frame], rec.a_n[i:i + frame]).rows)
        st = m.status()
        walls.append(time.perf_counter() - w0)
        if st.amplitude_t is not None:
            seen.setdefault(round(st.amplitude_t, 9),
                            (st.amplitude_deg, float(rec.t[min(i + frame, len(rec)) - 1])))
    cpu = time.process_time() - c0
    rows = np.concatenate(rows)
    period = 2 * np.pi / np.sqrt(cfg.g / cfg.length_eq)
    t_track = m.provisionals[0].span[1] if m.provisionals else np.inf
    t_rows = float(rows[np.isin(rows[:, 4], (1, 2)) & ~np.isnan(rows[:, 1])
                        & (rows[:, 0] > cfg.hold + 2.2 * period), 0][0])
    err = np.degrees(rows[:, 1] - np.interp(rows[:, 0], truth.t, truth.phi))
    swinging = np.isin(rows[:, 4], (1, 2)) & np.isfinite(err)

    def rms(sel):
        return float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else float("nan")
    ref = truth.turning_points
    amp = {k: v for k, v in seen.items() if k > t_track}
    at = np.array(list(amp))
    k = np.abs(ref[:, 0][None, :] - at[:, None]).argmin(axis=1) if len(at) else []
    a_err = (np.array([v[0] for v in amp.values()]) - np.degrees(ref[k, 1])) if len(at) else []
    delay = (np.array([v[1] for v in amp.values()]) - ref[k, 0]) if len(at) else []
    # the tracker alone over the recording (its cost per sample)
    prov = m.provisionals[-1]
    tr = AngleTracker(prov.state, prov.t_start, prov.phi_start, 0.0)
    c1 = time.process_time()
    tr.update(rec.t, rec.a_t, rec.a_n)
    us = (time.process_time() - c1) / len(rec) * 1e6
    ident = [p.cpu_s for p in m.provisionals]
    return {"name": name, "duration": float(rec.t[-1] - rec.t[0]), "rate": rec.sample_rate,
            "first_identified_t": t_track, "release_t": cfg.hold, "period_s": float(period),
            "rms_all_deg": rms(swinging),
            "rms_coarse_deg": rms(swinging & (rows[:, 0] <= t_track)),
            "rms_after_mode0_deg": rms(swinging & (rows[:, 0] >= t_rows)),
            "rms_written_deg": rms(swinging & (rows[:, 0] > t_track)),
            "rms_period_on_deg": rms(swinging & (rows[:, 0] > t_track + period)),
            "max_written_deg": float(np.abs(err[swinging & (rows[:, 0] > t_track)]).max()),
            "amplitudes": len(at), "true_amplitudes": int(np.sum(ref[:, 0] > t_track)),
            "amp_rms_deg": float(np.sqrt(np.mean(np.square(a_err)))) if len(at) else None,
            "amp_delay_max_s": float(np.max(delay)) if len(at) else None,
            "identifications": len(ident), "ident_cpu_s": ident, "failures": m.failures,
            "feed_cpu_s": cpu, "feed_wall_max_s": max(walls),
            "feed_us_per_sample_wo_ident": (cpu - sum(ident)) / len(rec) * 1e6,
            "tracker_us_per_sample": us, "tracker_sensors_per_core_500hz": 1e6 / (us * 500)}


#: ``--parts steady``: the swinging half hour and the blocks it is fed in (samples: a 40 ms
#: frame, and the 0.2 s and 1 s batches of ``live --batch``).
STEADY_S, STEADY_BLOCKS = 1800.0, (20, 100, 500)


def steady(duration: float, block: int) -> dict:
    """The improved method's cost over a long stream, identifications included
    (``--parts steady``): the paper's pendulum at 500 Hz swinging all along (released at
    -30 deg, viscous 0.0008 1/s), fed ``block`` samples at a time with the identifications
    made in this process (``background = False``), so their CPU is counted; sensors per core
    = seconds of data / CPU seconds of the feeds (the end-of-run fit apart)."""
    import dataclasses
    from pendulum_id import AnalysisConfig
    from pendulum_id.methods.eomfit.method import EomFitMethod
    from pendulum_id.sim.simulate import paper_demo_config, simulate
    cfg = dataclasses.replace(paper_demo_config(), duration=duration, rate=500.0,
                              viscous=0.0008, phi0_deg=-30.0, noise=0.03, seed=11)
    rec, _ = simulate(cfg)
    m = EomFitMethod(AnalysisConfig(sample_rate=rec.sample_rate, radius=cfg.radius))
    m.background = False
    c0 = time.process_time()
    for i in range(0, len(rec), block):
        m.feed(rec.t[i:i + block], rec.a_t[i:i + block], rec.a_n[i:i + block])
    cpu = time.process_time() - c0
    ident = [p.cpu_s for p in m.provisionals]
    return {"duration": duration, "block": block, "cpu_s": cpu,
            "identifications": m.provisionals_taken, "ident_cpu_mean_s": float(np.mean(ident)),
            "ident_cpu_last_s": float(np.mean(ident[-5:])),
            "us_per_sample": cpu / len(rec) * 1e6, "sensors_per_core": duration / cpu}


def _steady_lines(rows: list[dict]) -> list[str]:
    lines = ["## The improved method over a long stream, identifications included (one core)",
             "", "| stream | fed in | CPU s | identifications (CPU s each: mean, last five) | "
             "µs per sample | sensors per core at 500 Hz |", "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['duration']:.0f} s, 500 Hz | {r['block']} samples "
                     f"({r['block'] / 500:g} s) | {r['cpu_s']:.1f} | {r['identifications']} "
                     f"({r['ident_cpu_mean_s']:.2f}, {r['ident_cpu_last_s']:.2f}) | "
                     f"{r['us_per_sample']:.1f} | {r['sensors_per_core']:.0f} |")
    return lines + [""]


def _running_lines(runs: list[dict]) -> list[str]:
    lines = ["## Running accuracy of the improved method (angle tracker, issue 13)", "",
             "| recording | first identified s | rows RMS before it deg | all rows after mode 0 "
             "RMS deg | rows as "
             "written RMS / max deg | from a period on RMS deg | amplitudes: count / RMS deg "
             "/ latest report after turn s | identifications: count, CPU s each | tracker "
             "µs/sample (sensors per core at 500 Hz) |",
             "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in runs:
        lines.append(
            f"| {r['name']} ({r['duration']:.0f} s, {r['rate']:.0f} Hz) | "
            f"{r['first_identified_t']:.1f} | {r['rms_coarse_deg']:.2f} | "
            f"{r['rms_after_mode0_deg']:.3f} | "
            f"{r['rms_written_deg']:.3f} / {r['max_written_deg']:.2f} | "
            f"{r['rms_period_on_deg']:.3f} | {r['amplitudes']} of {r['true_amplitudes']} / "
            f"{r['amp_rms_deg']:.3f} / {r['amp_delay_max_s']:.3f} | {r['identifications']}, "
            f"{', '.join(f'{x:.2f}' for x in r['ident_cpu_s'])} | "
            f"{r['tracker_us_per_sample']:.2f} ({r['tracker_sensors_per_core_500hz']:.0f}) |")
    return lines + [""]


# ----------------------------------------------------------------------------- the real link

#: Recordings for ``--parts link``: seeds and settings no test tunes to (simulate options).
LINK_CASES = {
    "paper-like": ["--phi0-deg", "-35", "--length-eq", "0.388", "--radius", "0.42",
                   "--viscous", "0.015", "--noise", "0.03", "--rate", "501", "--duration",
                   "130", "--seed", "77"],
    "crane-like": ["--phi0-deg", "12", "--length-eq", "2.4", "--radius", "2.3", "--viscous",
                   "0.006", "--noise", "0.03", "--rate", "200", "--duration", "240",
                   "--seed", "78"],
}


CLI = [sys.executable, "-m", "pendulum_id"]


def _serve(rec: Path, speed: float) -> tuple[subprocess.Popen, str]:
    """``pendulum-id emulate REC --serve 127.0.0.1:0 --speed X`` for one client, and its port."""
    emu = subprocess.Popen(CLI + ["emulate", str(rec), "--serve", "127.0.0.1:0", "--speed",
                                  str(speed), "--clients", "1"], stdout=subprocess.PIPE,
                           text=True)
    port = next(line.rsplit(":", 1)[1].strip() for line in emu.stdout if "listening on" in line)
    return emu, port


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else float("nan")


def _course_errors(t, phi_deg, mode, truth: dict, t_id: float, period: float) -> dict:
    """Errors (deg) of course points against the truth: every swinging point, those after
    ``t_id`` and those a period after it."""
    t, phi, mode = (np.asarray(x, dtype=float) for x in (t, phi_deg, mode))
    err = phi - np.interp(t, truth["samples"]["t"], truth["samples"]["phi_deg"])
    swing = np.isin(mode, (1, 2)) & np.isfinite(err)
    return {"points": int(swing.sum()), "rms_all_deg": _rms(err[swing]),
            "rms_after_id_deg": _rms(err[swing & (t > t_id)]),
            "rms_period_on_deg": _rms(err[swing & (t > t_id + period)]),
            "max_after_id_deg": float(np.abs(err[swing & (t > t_id)]).max())
            if (swing & (t > t_id)).any() else float("nan"),
            "max_all_deg": float(np.abs(err[swing]).max()) if swing.any() else float("nan")}


def link(tmp: Path, name: str, speed: float) -> dict:
    """The improved method's running course through the real parts (``--parts link``,
    issue 13), on a recording no test tunes to (:data:`LINK_CASES`): ``emulate --serve
    --speed X`` into ``live --port socket://`` (its angle file: the rows as written), and
    ``replay --web --speed X`` read by a WebSocket client on ``/ws`` (the data messages, and
    the jump where the final course replaces the running one), both against the truth.
    "After identification" counts from three periods after the release (the sixth coarse
    turning point: the first provisional identification)."""
    from websockets.sync.client import connect
    rec, truth_path = tmp / f"link_{name}.csv", tmp / f"link_{name}_truth.json"
    subprocess.run(CLI + ["simulate", str(rec), "--truth", str(truth_path), *LINK_CASES[name]],
                   check=True, stdout=subprocess.DEVNULL)
    truth = json.loads(truth_path.read_text())
    opts = dict(zip(LINK_CASES[name][::2], LINK_CASES[name][1::2]))
    radius, L = float(opts["--radius"]), float(opts["--length-eq"])
    period = 2 * np.pi * np.sqrt(L / 9.80665)
    release = float(truth.get("release_t") or 0.0)
    t_id = release + 3.0 * period
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    # 1. emulate + live
    emu, port = _serve(rec, speed)
    angle, out = tmp / f"link_{name}_angle.csv", tmp / f"link_{name}_live.json"
    subprocess.run(CLI + ["live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                          str(radius), "--angle-out", str(angle), "--json", str(out), "-q"],
                   check=True, env=env, stdout=subprocess.DEVNULL)
    emu.wait()
    rows = np.loadtxt(angle, delimiter=",", skiprows=1, ndmin=2)
    live = _course_errors(rows[:, 0], rows[:, 1], rows[:, 4], truth, t_id, period)
    # the settled file: each row again once a period old (the first periods too)
    again = np.loadtxt(angle.with_name(angle.stem + ".settled.csv"), delimiter=",",
                       skiprows=1, ndmin=2)
    live["settled"] = _course_errors(again[:, 0], again[:, 1], again[:, 4], truth, t_id,
                                     period)
    doc = json.loads(out.read_text())
    amp = np.array([[a["t"], a["angle_deg"]] for a in doc["amplitudes"]])
    ref = np.array([[x["t"], x["angle_deg"]] for x in truth["turning_points"]])
    k = np.abs(ref[:, 0][None, :] - amp[:, 0][:, None]).argmin(axis=1)
    live["final_amp_rms_deg"] = _rms(amp[:, 1] - ref[k, 1])
    # 2. replay --web, read on /ws
    web = subprocess.Popen(CLI + ["replay", str(rec), "--radius", str(radius), "--speed",
                                  str(speed), "--web", "127.0.0.1:0", "-q"], env=env,
                           stdout=subprocess.PIPE, text=True)
    url = web.stdout.readline().strip()
    data, final, settled = [], None, {}
    with connect(url.replace("http://", "ws://").rstrip("/") + "/ws", open_timeout=10) as ws:
        while True:
            m = json.loads(ws.recv(timeout=120))
            if m.get("event") == "course":
                final = m
            elif m.get("event") == "settled":
                settled.update({p[0]: p for p in m["points"]})
            elif m.get("event") == "done":
                break
            elif "event" not in m and final is None:
                data += [[x[0], x[1], x[2]] for x in m.get("trail", [])]
                data.append([m["t"], m["phi_deg"], m["mode"]])
    web.terminate()
    web.wait(timeout=10)
    d = np.array([[np.nan if v is None else v for v in x] for x in data], dtype=float)
    ws_err = _course_errors(d[:, 0], d[:, 1], d[:, 2], truth, t_id, period)
    s = np.array([[np.nan if v is None else v for v in settled[k]] for k in sorted(settled)],
                 dtype=float).reshape(-1, 3)
    ws_err["settled"] = _course_errors(s[:, 0], s[:, 1], s[:, 2], truth, t_id, period)
    jump = None
    if final is not None and final["points"]:
        p = np.array([[np.nan if v is None else v for v in x] for x in final["points"]],
                     dtype=float)
        last = d[np.isfinite(d[:, 1])][-1]
        jump = float(abs(np.interp(last[0], p[:, 0], p[:, 1]) - last[1]))
    return {"name": name, "speed": speed, "period_s": period, "t_id": t_id, "live": live,
            "ws": ws_err, "end_jump_deg": jump}


def _link_lines(links: list[dict]) -> list[str]:
    lines = ["## The running course through the real parts (improved method)", "",
             "`emulate --serve --speed X` into `live --port socket://` (the angle file as "
             "written), and `replay --web --speed X` read on `/ws` (the data messages), "
             "against the truth; after identification = from three periods after the "
             "release.", "",
             "| recording | speed | path | points | RMS all deg | RMS after identification "
             "deg (max) | RMS a period on deg | settled rows: RMS all deg (max) | final "
             "amplitudes RMS deg | jump at the end deg |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in links:
        for path, e in (("live angle file", r["live"]), ("/ws messages", r["ws"])):
            fin = f"{r['live']['final_amp_rms_deg']:.3f}" if path.startswith("live") else ""
            jump = f"{r['end_jump_deg']:.3f}" if path.startswith("/ws") and \
                r["end_jump_deg"] is not None else ""
            lines.append(f"| {r['name']} | {r['speed']:g} | {path} | {e['points']} | "
                         f"{e['rms_all_deg']:.3f} | {e['rms_after_id_deg']:.3f} "
                         f"({e['max_after_id_deg']:.2f}) | {e['rms_period_on_deg']:.3f} | "
                         f"{e['settled']['rms_all_deg']:.3f} "
                         f"({e['settled']['max_all_deg']:.2f}) | {fin} | {jump} |")
    return lines + [""]


# ----------------------------------------------------------------------------- memory

def _status_kb(pid: int, field: str) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _children_rss_kb(pid: int) -> int:
    """VmRSS (kB) of the processes ``pid`` started (the provisional fits' worker, the
    multiprocessing resource tracker), read from /proc."""
    total = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            total += _status_kb(int(stat.parent.name), "VmRSS") or 0
    return total


def _last_row_t(path: Path) -> float | None:
    """The time of the last whole row of an angle file being written."""
    try:
        with open(path, "rb") as f:
            f.seek(max(0, f.seek(0, 2) - 400))
            lines = f.read().split(b"\n")[:-1]
        return float(lines[-1].split(b",")[0]) if lines else None
    except (OSError, ValueError, IndexError):
        return None


def memory(tmp: Path, hours: float, stream_only: bool = False) -> dict:
    """A live session's memory over ``hours`` of sensor time (``--parts memory``, issue 13):
    ``pendulum-id emulate REC --serve --speed 0`` plays a simulated 500 Hz recording that
    swings all along (``simulate --viscous 0.00008``, 30 deg) as fast as the link takes it to
    ``pendulum-id live --port socket://...`` (the improved method, angle file written),
    whose resident memory (VmRSS) is read every second against the sensor time its angle
    file reached; then the end-of-run fit over the whole run (its peak, VmHWM)."""
    rec = tmp / f"mem{hours:g}h.csv"
    print(f"memory: simulating {hours:g} h ...", flush=True)
    subprocess.run(CLI + ["simulate", str(rec), "--duration", str(3600 * hours), "--rate",
                          str(RATE), "--viscous", "0.00008", "--phi0-deg", "-30",
                          "--noise", "0.03", "--seed", "11"], check=True,
                   stdout=subprocess.DEVNULL)
    emu, port = _serve(rec, 0.0)
    angle = tmp / "mem_angle.csv"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()
    live = subprocess.Popen(CLI + ["live", "--port", f"socket://127.0.0.1:{port}", "--radius",
                                   str(RADIUS), "--json", str(tmp / "mem.json"),
                                   "--angle-out", str(angle), "--raw-out",
                                   str(tmp / "mem_raw.csv"), "-q"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    marks = []
    while live.poll() is None:
        rss, hwm, t = _status_kb(live.pid, "VmRSS"), _status_kb(live.pid, "VmHWM"), \
            _last_row_t(angle)
        if rss is not None and t is not None:
            marks.append((time.perf_counter() - t0, t, rss / 1e3, (hwm or 0) / 1e3,
                          _children_rss_kb(live.pid) / 1e3))
            if stream_only and emu.poll() is not None and len(marks) > 3 \
                    and marks[-3][1] == t:
                live.kill()             # the stream is in: no end-of-run fit
        time.sleep(1.0)
    err = live.stderr.read()
    emu.wait()
    end = next(i for i, m in enumerate(marks) if m[1] == marks[-1][1])
    at, workers = {}, {}
    for h in [0.1, 0.5] + list(range(1, int(hours) + 1)):
        sel = [m for m in marks[:end] if m[1] >= 3600 * h - 60.0]
        if sel:
            at[h], workers[h] = sel[0][2], sel[0][4]
    out = {"hours": hours, "rss_mb_at_hours": at, "worker_rss_mb_at_hours": workers,
           "marks": marks, "stream_s": marks[end][0],
           "hwm_stream_mb": marks[max(end - 1, 0)][3]}
    if stream_only:
        return out
    if live.returncode != 0:
        raise RuntimeError(f"live failed ({live.returncode}): {err[-500:]}")
    doc = json.loads((tmp / "mem.json").read_text())
    # the end: the live JSON against analyze of the raw file it kept
    print("memory: analyze of the raw file ...", flush=True)
    subprocess.run(CLI + ["analyze", str(tmp / "mem_raw.csv"), "--radius", str(RADIUS),
                          "--json", str(tmp / "mem_analyze.json"), "-q"], check=True, env=env)
    ref = json.loads((tmp / "mem_analyze.json").read_text())
    amp_live = np.array([a["angle_deg"] for a in doc.get("amplitudes", [])])
    amp_ref = np.array([a["angle_deg"] for a in ref.get("amplitudes", [])])
    same_count = len(amp_live) == len(amp_ref)
    T_live, T_ref = doc["period_s"]["average"], ref["period_s"]["average"]
    return {**out, "total_s": time.perf_counter() - t0, "hwm_mb": max(m[3] for m in marks),
            "amplitudes": len(amp_live), "amplitudes_analyze": len(amp_ref),
            "amp_max_diff_deg": float(np.max(np.abs(amp_live - amp_ref)))
            if same_count and len(amp_ref) else None,
            "T_rel_diff": abs(T_live - T_ref) / T_ref}


def _memory_lines(mems: list[dict]) -> list[str]:
    lines = ["## A live session's memory (improved method, one 500 Hz sensor, as fast as it "
             "goes)", "",
             "| sensor hours | RSS MB at sensor time (h: MB; the last a minute before) | "
             "its worker processes' RSS MB | "
             "peak while streaming MB | "
             "stream in s | peak with the end-of-run fit MB | total s | amplitudes (live / "
             "analyze of the raw file) | largest amplitude difference deg | T difference |",
             "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for m in mems:
        at = ", ".join(f"{h:g}: {v:.0f}" for h, v in m["rss_mb_at_hours"].items())
        at += " | " + ", ".join(f"{h:g}: {v:.0f}" for h, v in
                                m.get("worker_rss_mb_at_hours", {}).items())
        if "total_s" not in m:          # --memory-stream-only
            lines.append(f"| {m['hours']:g} | {at} | {m['hwm_stream_mb']:.0f} | "
                         f"{m['stream_s']:.0f} | (not run) | | | | |")
            continue
        diff = "-" if m["amp_max_diff_deg"] is None else f"{m['amp_max_diff_deg']:.2g}"
        lines.append(f"| {m['hours']:g} | {at} | {m['hwm_stream_mb']:.0f} | "
                     f"{m['stream_s']:.0f} | {m['hwm_mb']:.0f} | "
                     f"{m['total_s']:.0f} | {m['amplitudes']} / {m['amplitudes_analyze']} | "
                     f"{diff} | {m['T_rel_diff']:.2e} |")
    return lines + [""]


# ----------------------------------------------------------------------------- report

def _env() -> str:
    import numpy
    import scipy
    try:
        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = "?"
    cpu = cpu_model()
    return (f"{time.strftime('%Y-%m-%d %H:%M')}, commit {commit}, Python "
            f"{platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, "
            f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs ({cpu})")


def report(lats: list[dict], caps: list[dict], follows: list[dict], br: dict | None,
           runs: list[dict] = (), mems: list[dict] = (), links: list[dict] = (),
           steadies: list[dict] = ()) -> str:
    lines = ["# pendulum-id live: real-time figures", "", _env(), "",
             "20 samples per frame (one frame every 40 ms per sensor), 500 Hz, angle file "
             "flushed after every batch (the CLI default). `paper`: the paper's method, its "
             "course final as it is written. `improved`: streams its running course (the angle "
             "tracker on provisional identifications, the paper's method smoothed before the "
             "first) and fits the whole run at the end; its end-of-run fit is shown apart "
             "(CPU s per sensor).", ""]
    if lats:
        lines += _latency_lines(lats)
    if caps:
        lines += _capacity_lines(caps, br)
    if runs:
        lines += _running_lines(runs)
    if steadies:
        lines += _steady_lines(steadies)
    if links:
        lines += _link_lines(links)
    if mems:
        lines += _memory_lines(mems)
    return "\n".join(lines + _follow_lines(follows))


def _latency_lines(lats: list[dict]) -> list[str]:
    ms = 1e3
    lines = ["## Latency and CPU, one 500 Hz sensor in real time over TCP", "",
             "| method | run | frames | arrival -> written p50 / p99 / max ms | sent -> "
             "written p50 / p99 ms | sample age p50 / p99 ms | CPU share of one core | "
             "end-of-run fit CPU s |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for lat in lats:
        lines.append(
            f"| {lat['method']} | {lat['duration']:g} s, {lat['reason']} | {lat['frames']} | "
            f"{lat['lat_p50'] * ms:.2f} / {lat['lat_p99'] * ms:.2f} / {lat['lat_max'] * ms:.2f} | "
            f"{lat['e2e_p50'] * ms:.2f} / {lat['e2e_p99'] * ms:.2f} | "
            f"{lat['age_p50'] * ms:.1f} / {lat['age_p99'] * ms:.1f} | "
            f"{lat['cpu_share'] * 100:.2f} % | {lat['cpu_finish_s']:.2f} |")
    return lines + [""]


def _capacity_lines(caps: list[dict], br: dict) -> list[str]:
    lines = ["## How many 500 Hz sensors one core can follow (offline, as fast as it goes)", "",
             "| method | sensors | batch | recording s | CPU s (streaming) | µs per sample | "
             "sensors per core | end-of-run fit CPU s per sensor |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in caps:
        batch = ("every read" if c["batch"] == 0 else f"auto ({c['batch_s']:g} s)"
                 if c["batch"] == "auto" else f"{c['batch']:g} s")
        fit = f"{c['finish_per_sensor_s']:.3f}" if c["method"] == "improved" else "-"
        lines.append(f"| {c['method']} | {c['sensors']} | {batch} "
                     f"| {c['duration']:g} | {c['cpu_s']:.2f} | {c['us_per_sample']:.2f} | "
                     f"**{c['sensors_per_core']:.0f}** | {fit} |")
    lines += ["", f"Breakdown (100 sensors, 20-sample frames): decoder "
              f"{br['decoder_us_per_sample']:.3f} µs/sample, Analyzer alone "
              f"{br['analyzer_us_per_sample']:.2f} µs/sample "
              f"({br['analyzer_us_per_frame']:.0f} µs per 20-sample feed); the rest is the "
              "session (grouping, counts -> m/s^2, formatting and writing the angle rows).", ""]
    return lines


def _follow_lines(follows: list[dict]) -> list[str]:
    ms = 1e3
    lines = []
    if follows:
        lines += ["## Following N sensors in real time over TCP (sender in another process)", "",
                  "| sensors | batch | s | CPU share | arrival -> written p50 / p99 ms | sample "
                  "age p50 / p99 / at end ms | mean age 2nd / 4th quarter ms | kept up |",
                  "|---:|---:|---:|---:|---:|---:|---:|---|"]
        for f in follows:
            # kept up: the newest sample's age does not grow (last quarter of the run vs
            # the second) and stays bounded: 0.5 s beyond the batch (twice: it may wait a
            # batch for the first sample of the next)
            bound = 0.5 + 2 * f["batch_s"]
            ok = f["age_last"] < bound and f["age_q4"] < 1.5 * f["age_q2"] + f["batch_s"]
            batch = f"auto ({f['batch_s']:g} s)" if f["batch"] == "auto" else f"{f['batch']:g} s"
            lines.append(f"| {f['sensors']} | {batch} | {f['duration']:g} | "
                         f"{f['cpu_share'] * 100:.1f} % | "
                         f"{f['lat_p50'] * ms:.2f} / {f['lat_p99'] * ms:.2f} | "
                         f"{f['age_p50'] * ms:.0f} / {f['age_p99'] * ms:.0f} / "
                         f"{f['age_last'] * ms:.0f} | {f['age_q2'] * ms:.0f} / "
                         f"{f['age_q4'] * ms:.0f} | {'yes' if ok else 'no'} |")
        lines.append("")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--follow", default=None, metavar="N,N",
                    help="sensor counts for the real-time follow runs (default 50,200,1000)")
    ap.add_argument("--parts", default="latency,capacity,follow,running,steady",
                    help="which parts to run (default: %(default)s)")
    ap.add_argument("--memory-hours", type=float, default=None, metavar="H",
                    help="sensor hours of the memory part (--parts memory; default 10, "
                         "--quick 1)")
    ap.add_argument("--memory-stream-only", action="store_true",
                    help="memory part: stop the session once the stream is in (no "
                         "end-of-run fit, no comparison with analyze)")
    ap.add_argument("--link-speed", type=float, default=20.0, metavar="X",
                    help="playback speed of the link part (--parts link; default 20)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--_sender", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._sender:
        sender_main(args._sender[0], args._sender[1], int(args._sender[2]),
                    float(args._sender[3]))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    lat_s = 10.0 if args.quick else 30.0
    cap_s = 4.0 if args.quick else 10.0
    follow = [int(x) for x in
              (args.follow or ("50" if args.quick else "50,200,1000")).split(",")]
    with tempfile.TemporaryDirectory(dir=args.out) as tmpd:
        tmp = Path(tmpd)
        parts = set(args.parts.split(","))
        caps, br, follows = [], None, []
        lats = []
        if "latency" in parts:
            for method in ("paper", "improved"):
                print(f"latency: one sensor, {method}, {lat_s:g} s real time ...", flush=True)
                lats.append(realtime(tmp, 1, lat_s, method))
        for n, batch, method in ((1, 0.0, "paper"), (10, 0.0, "paper"), (100, 0.0, "paper"),
                                 (1000, 0.0, "paper"), (100, 0.2, "paper"),
                                 (1000, 0.2, "paper"), (1000, 0.5, "paper"),
                                 (1000, 1.0, "paper"), (100, "auto", "paper"),
                                 (1000, "auto", "paper"), (10, 0.0, "improved"),
                                 (100, 0.0, "improved"), (100, "auto", "improved"),
                                 (1000, "auto", "improved")):
            if "capacity" not in parts or (args.quick and n == 1000 and batch in (0.2, 0.5)):
                continue
            if args.quick and method == "improved" and n >= 100:
                continue
            print(f"capacity: {n} sensors, batch {batch} s, {method} ...", flush=True)
            caps.append(capacity(tmp, n, cap_s, batch, method=method))
        if "capacity" in parts:
            br = breakdown(cap_s)
        runs = []
        for name in ("paper", "crane") if "running" in parts else ():
            print(f"running accuracy: {name} ...", flush=True)
            runs.append(running(name))
        for n in follow if "follow" in parts else ():
            print(f"follow: {n} sensors, {cap_s:g} s real time ...", flush=True)
            follows.append(realtime(tmp, n, cap_s))
        steadies = []
        for block in STEADY_BLOCKS if "steady" in parts else ():
            minutes = (300.0 if args.quick else STEADY_S) / 60
            print(f"steady: {minutes:g} min, {block}-sample blocks ...", flush=True)
            steadies.append(steady(60 * minutes, block))
        links = []
        for name in LINK_CASES if "link" in parts else ():
            print(f"link: {name}, speed {args.link_speed:g} ...", flush=True)
            links.append(link(tmp, name, args.link_speed))
        mems = []
        if "memory" in parts:
            mems.append(memory(tmp, args.memory_hours or (1.0 if args.quick else 10.0),
                               args.memory_stream_only))
    text = report(lats, caps, follows, br, runs, mems, links, steadies)
    print()
    print(text)
    (args.out / "live_results.md").write_text(text + "\n")
    (args.out / "live_results.json").write_text(json.dumps(
        {"latency": lats, "capacity": caps, "follow": follows, "breakdown": br,
         "running": runs, "memory": mems, "link": links, "steady": steadies}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
