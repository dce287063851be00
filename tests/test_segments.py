"""Free-swing segments: several runs, a push, a catch with spikes, handling, pauses."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synth_phone import RADIUS, gravity_free, gyro, motion, true_period, write_phyphox

from pendulum_id.cli import main
from pendulum_id.io.readers import read_recording
from pendulum_id.methods.freeswing.analysis import analyze_freeswing
from pendulum_id.methods.freeswing.segments import (
    dominant_period,
    find_extrema,
    find_segments,
    smooth,
)

RATE = 100.0


def _runs():
    """Three gyroscope runs joined phyphox-style: time continuous, signal discontinuous."""
    rng = np.random.default_rng(5)
    parts, bounds, t0, truths = [], [], 0.0, []
    for k, (phi0, dur) in enumerate([(20.0, 14.0), (25.0, 12.0), (15.0, 13.0)]):
        tr = motion(phi0_deg=phi0, duration=dur, hold=0.5, viscous=0.08, seed=k)
        w = gyro(tr, seed=10 + k)
        len(tr.t)
        # push: the rate grows over the first 1.5 s (a hand pushing), then the release
        ramp = tr.t < tr.release_t + 1.5
        w[ramp] *= np.linspace(0.2, 1.0, ramp.sum())[:, None]
        # handling at the end of runs 0 and 1: large motion on all axes
        if k < 2:
            h = tr.t > tr.t[-1] - 1.0
            w[h] += 3.0 * rng.standard_normal((h.sum(), 3))
        parts.append(np.column_stack([t0 + tr.t, w]))
        truths.append((t0, tr))
        t0 += tr.t[-1] + 1.0 / RATE
        bounds.append(t0 - 0.5 / RATE)
    data = np.vstack(parts)
    return data[:, 0], data[:, 1:], bounds[:-1], truths


def test_three_runs_with_pushes_and_handling(tmp_path):
    t, w, bounds, truths = _runs()
    segs, info = find_segments(t, w[:, 2], boundaries=bounds,
                               off_axis=np.hypot(w[:, 0], w[:, 1]))
    assert len(segs) == 3
    for k, (seg, (t0, tr)) in enumerate(zip(segs, truths)):
        assert t0 + tr.release_t <= seg.t_start < t0 + tr.release_t + 3.0
        if k < 2:
            assert seg.t_end < t0 + tr.t[-1] - 0.9        # before the handling


def test_pause_boundary_splits(tmp_path):
    t, w, bounds, truths = _runs()
    p = tmp_path / "raw_data.csv"
    write_phyphox(p, t, w, "angular_rate")
    (tmp_path / "time.csv").write_text(
        '"event","experiment time","system time","system time text"\n'
        + "".join(f'"{e}",{v:.9E},0,"x"\n' for v in [0.0] + bounds for e in ("START",))
        + "".join(f'"PAUSE",{v:.9E},0,"x"\n' for v in bounds))
    rec = read_recording(p)
    assert rec.meta["pauses"] == pytest.approx(bounds)
    d = analyze_freeswing(rec).to_dict()
    assert len(d["segments"]) == 3
    for s, (t0, tr) in zip(d["segments"], truths):
        T = true_period(tr, s["t_start"] - t0, s["t_end"] - t0)
        assert s["period_s"]["average"] == pytest.approx(T, rel=2e-3)
        assert s["damping"]["delta_se_per_s"] > 0
    longest = max(d["segments"], key=lambda s: s["t_end"] - s["t_start"])
    assert d["t_start"] == longest["t_start"]


def test_catch_with_spikes_is_cut(tmp_path):
    tr = motion(phi0_deg=30.0, duration=25.0, hold=1.0, viscous=0.01)
    a = gravity_free(tr)
    rng = np.random.default_rng(3)
    catch = tr.t > 22.0
    a[catch] = rng.standard_normal((catch.sum(), 3)) * 4.0       # caught: spikes, then rest
    a[tr.t > 23.0] = 0.01 * rng.standard_normal(((tr.t > 23.0).sum(), 3))
    p = tmp_path / "caught.csv"
    write_phyphox(p, tr.t, a)
    out = tmp_path / "o.json"
    assert main(["analyze", str(p), "--radius", str(RADIUS), "--json", str(out), "-q"]) == 0
    d = json.loads(out.read_text())
    assert len(d["segments"]) == 1
    assert d["t_end"] < 22.1 and d["t_start"] < 2.5
    # the amplitudes decay monotonically: no spike taken for a turning point
    amps = [abs(x["angle_deg"]) for x in d["amplitudes"]]
    assert max(amps) < 31.0 and all(b < a + 0.3 for a, b in zip(amps, amps[1:]))


def test_helpers():
    t = np.arange(0, 20, 0.01)
    s = np.sin(2 * np.pi * t / 1.25)
    assert dominant_period(t, s) == pytest.approx(1.25, rel=1e-3)
    sm = smooth(s, 11)
    ext = find_extrema(sm, 30)
    assert len(ext) == 32 and np.all(np.sign(sm[ext][1:]) != np.sign(sm[ext][:-1]))


def test_no_swing_is_an_error(tmp_path, capsys):
    p = tmp_path / "still.csv"
    t = np.arange(0, 10, 0.01)
    write_phyphox(p, t, 0.01 * np.random.default_rng(0).standard_normal((len(t), 3)))
    assert main(["analyze", str(p), "--radius", "0.5", "-q"]) == 2
    assert "no swing" in capsys.readouterr().err
