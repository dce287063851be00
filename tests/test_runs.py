"""Several releases in one recording (methods/eomfit/runs.py): the holds between them, each
run analysed on its own, the JSON's segments, the course through all of them."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from conftest import run_main, strict_json

from pendulum_id import analyze
from pendulum_id.core.records import REST, TurningPoint
from pendulum_id.core.recording import Recording
from pendulum_id.methods.eomfit.runs import HOLD_ANGLE, hold_spans, later_runs
from pendulum_id.sim.simulate import SimulationConfig, simulate

G = 9.80665
RUNS = [dict(phi0_deg=-30.0, viscous=0.05, hold=2.0, duration=40.0, seed=1),
        dict(phi0_deg=20.0, viscous=0.05, hold=4.0, duration=40.0, seed=2)]


def _runs() -> tuple[Recording, list[tuple[float, object]]]:
    """Two releases of one pendulum, one after the other in one recording (the arm caught
    and held at the second angle at once): the recording and each run's (offset, truth)."""
    t, a_t, a_n, truths, off = [], [], [], [], 0.0
    for kw in RUNS:
        rec, truth = simulate(SimulationConfig(length_eq=0.5, radius=0.55, rate=200.0,
                                               noise=0.02, **kw))
        t.append(rec.t + off)
        a_t.append(rec.a_t)
        a_n.append(rec.a_n)
        truths.append((off, truth))
        off = t[-1][-1] + 1.0 / 200.0
    return Recording(np.concatenate(t), np.concatenate(a_t), np.concatenate(a_n), 200.0, {}), \
        truths


def test_a_hold_at_an_angle_is_told_from_turning_points_and_a_rest_at_the_bottom():
    """A hold: steady at 10 deg for 4 s. Not holds: a slow swing's turning points (6 m, 30
    deg, a_t off its level by 2.5 m/s^2 there and steady for a fifth of its period), the arm at
    rest at the bottom after the swing, a hold shorter than 0.6 of the period (2 s of 4.9 s)
    or just under 3 deg from the bottom."""
    t = np.arange(0.0, 60.0, 0.01)
    w = math.sqrt(G / 6.0)
    period = 2 * math.pi / w
    swing = np.radians(30.0) * np.cos(w * t)
    a_t = G * 0.5 * np.sin(swing)                            # r/L_eq 0.5 (eq. 3)
    a_n = G * np.cos(swing) + 0.5 * G * 2 * (np.cos(swing) - math.cos(np.radians(30.0)))
    assert hold_spans(t, a_t, a_n, 0.0, 0.0, G, period) == []
    held = (t > 40.0) & (t < 44.0)
    a_t = np.where(t > 35.0, np.where(held, G * math.sin(np.radians(10.0)), 0.0), a_t)
    a_n = np.where(t > 35.0, np.where(held, G * math.cos(np.radians(10.0)), G), a_n)
    spans = hold_spans(t, a_t, a_n, 0.0, 0.0, G, period)
    assert len(spans) == 1
    assert spans[0][0] == pytest.approx(40.0, abs=0.11) and spans[0][1] == pytest.approx(44.0,
                                                                                        abs=0.11)
    short = (t > 40.0) & (t < 42.0)
    assert hold_spans(t, np.where(held & ~short, 0.0, a_t), np.where(held & ~short, G, a_n),
                      0.0, 0.0, G, period) == []
    # just under HOLD_ANGLE from the bottom: no hold
    a_t = np.where(held, 0.9 * G * math.sin(HOLD_ANGLE), a_t)
    assert hold_spans(t, a_t, a_n, 36.0, 0.0, G, period) == []


def test_a_single_release_has_no_later_run():
    rec, truth = simulate(SimulationConfig(phi0_deg=40.0, length_eq=4.0, radius=2.0,
                                           viscous=0.01, duration=60.0, rate=100.0, seed=4))
    tps = [TurningPoint(float(a), float(b)) for a, b in truth.turning_points]
    assert later_runs(rec.t, rec.a_t, rec.a_n, types.SimpleNamespace(turning_points=tps), G) == []


def test_each_run_of_a_recording_is_analysed_on_its_own():
    """Two releases in one file: both runs in the JSON's segments, each release to the sample
    and its amplitudes within 0.03 deg RMS of the truth; the first run's own figures at the
    top level (not cut short by the second, as the first run alone); the course at every
    sample; a warning names the runs."""
    rec, truths = _runs()
    res = analyze(rec, radius=0.55)
    d = res.to_dict()
    assert len(d["segments"]) == 2
    assert d["segments"][0]["amplitudes"] == d["amplitudes"]
    for seg, (off, truth) in zip(d["segments"], truths):
        assert seg["release_t"] == pytest.approx(off + truth.release_t, abs=0.01)
        assert seg["static_angle_deg"] == pytest.approx(math.degrees(truth.phi[0]), abs=0.1)
        tt = truth.turning_points[:, 0] + off
        ta = np.degrees(truth.turning_points[:, 1])
        amps = seg["amplitudes"]
        assert len(tt) - 1 <= len(amps) <= len(tt)      # the last one at the cut, perhaps
        err = [a["angle_deg"] - ta[np.argmin(np.abs(tt - a["t"]))] for a in amps]
        assert float(np.sqrt(np.mean(np.square(err)))) < 0.03
    assert len(res.course) == len(rec.t)
    np.testing.assert_array_equal(res.course.t, rec.t)
    assert any(w.startswith("the recording holds 2 runs, released at 2.00, 44.01 s")
               for w in res.warnings)
    alone = analyze(Recording(rec.t[rec.t < 40.0], rec.a_t[rec.t < 40.0],
                              rec.a_n[rec.t < 40.0], 200.0, {}), radius=0.55)
    assert len(alone.turning_points) == len(res.turning_points)


def test_the_cli_prints_the_runs_and_writes_them(tmp_path):
    rec, _ = _runs()
    path = tmp_path / "runs.csv"
    np.savetxt(path, np.column_stack([rec.t, rec.a_t, rec.a_n]), delimiter=",",
               header="t,a_t,a_n", comments="", fmt="%.6f")
    rc, out, err = run_main(["analyze", path, "--radius", "0.55", "--json",
                             tmp_path / "r.json"])
    assert rc == 0, err
    assert "runs: 2 (the tables above are the first's; each in the JSON's segments)" in out
    lines = out.splitlines()
    k = next(i for i, s in enumerate(lines) if s.startswith("runs: 2"))
    assert lines[k + 2].split()[:2] == ["1", "2.000"] and lines[k + 3].split()[:2] == \
        ["2", "44.005"]
    assert "the recording holds 2 runs" in err
    d = strict_json(tmp_path / "r.json")
    assert [s["release_t"] for s in d["segments"]] == pytest.approx([2.0, 44.005], abs=0.01)


def test_a_batch_writes_a_row_per_run(tmp_path):
    """``batch`` of the recording of two releases: the recording's row (the first run's
    figures) and one per run, each run's release and amplitudes those of the JSON's
    segments."""
    pq = pytest.importorskip("pyarrow.parquet")
    rec, _ = _runs()
    (tmp_path / "data").mkdir()
    path = tmp_path / "data" / "runs.csv"
    np.savetxt(path, np.column_stack([rec.t, rec.a_t, rec.a_n]), delimiter=",",
               header="t,a_t,a_n", comments="", fmt="%.6f")
    out = tmp_path / "res"
    rc, _, err = run_main(["batch", tmp_path / "data", "--out", out, "--workers", "1", "-q",
                           "--radius", "0.55"])
    assert rc == 0, err
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["segment"] for r in rows] == [None, 1, 2]
    assert all(r["status"] == "ok" and r["method"] == "improved" for r in rows)
    d = strict_json(out / rows[0]["json"])
    for row, seg in zip(rows[1:], d["segments"]):
        assert row["release_t"] == seg["release_t"]
        assert row["n_amplitudes"] == len(seg["amplitudes"])
        assert row["period_s"] == pytest.approx(seg["headline"]["period_s"], rel=1e-12)
    assert rows[0]["release_t"] == rows[1]["release_t"]


def test_an_arm_held_at_the_end_and_not_let_go_is_no_run():
    """The first run, then the arm caught and held at 20 deg to the end of the recording: no
    segments and no runs counted; a warning says it is held and nothing follows; the course
    there is the static angle (eq. 1), in the mode of the rest."""
    rec, truth = simulate(SimulationConfig(phi0_deg=-30.0, length_eq=0.5, radius=0.55,
                                           viscous=0.05, hold=2.0, duration=40.0, rate=200.0,
                                           noise=0.02, seed=1))
    t_hold = np.arange(1, 1001) / 200.0 + rec.t[-1]
    rng = np.random.default_rng(5)
    held = np.radians(20.0)
    a_t = np.r_[rec.a_t, G * math.sin(held) + 0.02 * rng.standard_normal(len(t_hold))]
    a_n = np.r_[rec.a_n, G * math.cos(held) + 0.02 * rng.standard_normal(len(t_hold))]
    both = Recording(np.r_[rec.t, t_hold], a_t, a_n, 200.0, {})
    res = analyze(both, radius=0.55)
    assert "segments" not in res.to_dict()
    assert not any("runs, released" in w for w in res.warnings)
    assert any(w.startswith("the arm is held at 40.0") and "no swing follows" in w
               for w in res.warnings)
    rows = res.course.rows
    assert len(rows) == len(both.t)
    tail = rows[both.t > t_hold[0] + 0.5]
    np.testing.assert_allclose(np.degrees(tail[:, 1]), 20.0, atol=0.5)
    assert set(tail[:, 4]) == {float(REST)}
