"""The Python API: ``pendulum_id.analyze`` on every kind of source, the Result a notebook
user sees, the one method interface, and options that are used or refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_main
from numpy.testing import assert_array_equal

import pendulum_id
from pendulum_id import AnalysisConfig, ParameterError, analyze
from pendulum_id.core.config import KalmanConfig
from pendulum_id.methods import (
    EomFitMethod,
    FreeSwingMethod,
    PaperMethod,
    Status,
    make_method,
    method_class,
)
from pendulum_id.sim.simulate import SimulationConfig, simulate

RADIUS = 0.42


@pytest.fixture(scope="module")
def short():
    """30 s of the paper's pendulum, simulated once."""
    return simulate(SimulationConfig(duration=30.0, seed=5, noise=0.03))


@pytest.fixture(scope="module")
def short_file(short, tmp_path_factory):
    from pendulum_id.io.sinks import StagedOutputs
    from pendulum_id.sim.simulate import csv_writer
    path = tmp_path_factory.mktemp("api") / "rec.csv"
    with StagedOutputs() as out:
        out.add(path, csv_writer(short[0]))
    return path


@pytest.fixture(scope="module")
def results(short):
    rec = short[0]
    return {m: analyze(rec, radius=RADIUS, method=m) for m in ("paper", "improved")}


def _same(a, b):
    da, db = a.to_dict(), b.to_dict()
    da.pop("source"), db.pop("source")
    assert json.dumps(da, sort_keys=True) == json.dumps(db, sort_keys=True)


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_every_kind_of_source_gives_the_same_result(short, short_file, results, method):
    pd = pytest.importorskip("pandas")
    rec = short[0]
    ref = results[method]
    frame = pd.DataFrame({"t": rec.t, "a_t": rec.a_t, "a_n": rec.a_n})
    from pendulum_id.io.readers import read_recording
    file_rec = read_recording(short_file)
    from_file = analyze(short_file, radius=RADIUS, method=method)
    _same(from_file, analyze(file_rec, radius=RADIUS, method=method))
    _same(from_file, analyze(pd.DataFrame({"t": file_rec.t, "a_t": file_rec.a_t,
                                           "a_n": file_rec.a_n}), radius=RADIUS, method=method))
    _same(from_file, analyze((file_rec.t, file_rec.a_t, file_rec.a_n), radius=RADIUS,
                             method=method))
    _same(ref, analyze(frame, radius=RADIUS, method=method, rate=rec.sample_rate))
    assert from_file.source == str(short_file)


def test_a_table_without_its_columns_is_refused():
    with pytest.raises(pendulum_id.InputError, match="no a_n column"):
        analyze({"t": [0.0, 0.1], "a_t": [0.0, 0.0]}, radius=RADIUS)
    with pytest.raises(pendulum_id.InputError, match="source must be a path"):
        analyze(42, radius=RADIUS)
    with pytest.raises(TypeError, match="unknown option.*decimations"):
        analyze((np.arange(3.0), np.zeros(3), np.zeros(3)), decimations=3)


def test_the_repr_is_a_few_lines(results):
    for res in results.values():
        text = repr(res)
        assert text.startswith(f"Result(method={res.method!r}")
        assert len(text.splitlines()) <= 5 and len(text) < 600
        assert f"{len(res.turning_points)} amplitudes" in text
        T = res.table2["period_s"]["average"]
        assert f"T = {T:.5f} s" in text


def test_to_dataframe_tables(results):
    pytest.importorskip("pandas")
    res = results["improved"]
    d = res.to_dict()
    amp = res.to_dataframe("amplitudes")
    assert list(amp.columns) == ["t", "angle_deg"]
    assert_array_equal(amp["angle_deg"].to_numpy(), [a["angle_deg"] for a in d["amplitudes"]])
    per = res.to_dataframe("periods")
    assert list(per.columns) == ["t", "side", "period_s", "delta_per_s"]
    assert len(per) == len(d["periods"])
    course = res.to_dataframe("course")
    assert list(course.columns) == ["t", "phi_deg", "omega_rad_s", "epsilon_rad_s2", "mode"]
    assert_array_equal(course["phi_deg"].to_numpy(), np.degrees(res.course.phi))
    assert len(res.to_dataframe("predictions")) == len(d["predictions"])
    with pytest.raises(ParameterError, match="table must be one of .*got 'amps'"):
        res.to_dataframe("amps")


def test_to_json_is_the_json_summary(results):
    res = results["paper"]
    assert json.loads(res.to_json()) == json.loads(json.dumps(res.to_dict()).replace(
        "NaN", "null"))


def test_plot_returns_matplotlib_objects(results, short):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure
    res = results["improved"]
    fig = res.plot()
    assert isinstance(fig, Figure) and fig.axes
    fig2 = Figure()
    ax = fig2.subplots()
    assert res.plot("amplitudes", ax=ax) is ax
    line = ax.lines[0]
    assert len(line.get_xdata()) == len(res.turning_points)
    assert isinstance(res.plot("accelerations", recording=short[0]), Figure)
    with pytest.raises(ParameterError, match="which must be one of"):
        res.plot("angles")


# -- one method interface ----------------------------------------------------------------------

def test_routing_by_kind():
    assert method_class(None, "specific_force") is EomFitMethod
    assert method_class("improved", "specific_force") is EomFitMethod
    assert method_class("paper", "specific_force") is PaperMethod
    for kind in ("linear_acceleration", "angular_rate"):
        assert method_class(None, kind) is FreeSwingMethod
        assert method_class("improved", kind) is FreeSwingMethod
        with pytest.raises(ParameterError, match=f"method 'paper' cannot analyse {kind}"):
            method_class("paper", kind)
    with pytest.raises(ParameterError, match="method 'freeswing' cannot analyse specific_force"):
        method_class("freeswing", "specific_force")
    with pytest.raises(ParameterError, match="kind must be one of"):
        method_class(None, "magnetic")


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_blocks_or_one_block_the_same(short, results, method):
    """The same update code serves a whole recording and blocks of any size."""
    rec = short[0]
    m = make_method(AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS, method=method))
    rng = np.random.default_rng(3)
    i = 0
    while i < len(rec):
        j = min(len(rec), i + int(rng.integers(1, 700)))
        m.feed(rec.t[i:j], rec.a_t[i:j], rec.a_n[i:j])
        i = j
    _same(m.finish(), results[method])


def test_status_is_a_typed_snapshot(short):
    rec = short[0]
    m = make_method(AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS, method="paper"))
    assert m.status() == Status(state="waiting")
    n = int(12 * rec.sample_rate)
    m.feed(rec.t[:n], rec.a_t[:n], rec.a_n[:n])
    st = m.status()
    assert st.state == "swinging" and st.turning_points >= 10
    tp = m.identifier.turning_points[-1]
    assert st.amplitude_deg == pytest.approx(math.degrees(tp.angle))
    assert st.period_s == pytest.approx(1.2586, rel=0.03)
    assert st.released_t == pytest.approx(2.0, abs=0.05)     # the default hold: 2 s
    assert set(st.to_dict()) >= {"amplitude_deg", "period_s", "delta_per_s", "stop_t"}


def test_one_coarse_pass_and_one_cleaning_per_analysis(short, monkeypatch):
    from pendulum_id.methods.paper import clean, stream
    counts = {"paper": 0, "clean": 0}
    passes = set()                      # the coarse passes that processed samples
    run, process = stream.PaperMethod._process, clean.Cleaner.process

    def counted_run(self, *a, **k):
        passes.add(id(self))
        return run(self, *a, **k)

    def counted_process(self, *a, **k):
        counts["clean"] += 1
        return process(self, *a, **k)
    monkeypatch.setattr(stream.PaperMethod, "_process", counted_run)
    monkeypatch.setattr(clean.Cleaner, "process", counted_process)
    res = analyze(short[0], radius=RADIUS)
    counts["paper"] = len(passes)
    assert res.method == "improved" and len(res.turning_points) > 40
    assert counts == {"paper": 1, "clean": 1}


def test_the_coarse_configuration_is_the_users_with_the_coarse_filter():
    from pendulum_id.methods.eomfit.method import coarse_config
    cfg = AnalysisConfig(sample_rate=500.0, radius=RADIUS, tangential_sign=-1,
                         mode1_threshold_deg=7.0, spike_threshold=3.0)
    c = coarse_config(cfg)
    assert (c.method, c.side_rule, c.tangential_sign, c.mode1_threshold_deg,
            c.spike_threshold) == ("paper", "offset", -1, 7.0, 3.0)
    q = 0.022 * (2 * math.pi * 8.0 / 500.0) ** 2
    assert c.kalman == KalmanConfig(q_t=q, q_n=q, r_t=0.022, r_n=0.022)


# -- every analysis option is used or refused ----------------------------------------------------

PAPER_ONLY = {"--decimation": "5", "--decimation-mode": "pick", "--q-t": "0.1",
              "--q-n": "0.1", "--r": "0.5"}


def _json(argv, tmp_path, name):
    out = tmp_path / f"{name}.json"
    rc, _, err = run_main(["analyze", *argv, "--json", out, "-q"])
    return rc, (json.loads(out.read_text()) if rc == 0 else None), err


@pytest.fixture(scope="module")
def baseline(short_file, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("opt")
    return {m: _json([short_file, "--radius", RADIUS, "--method", m], tmp, m)[1]
            for m in ("paper", "improved")}


def _results(d):
    d = dict(d)
    d.pop("settings")
    return d


@pytest.mark.parametrize("flag,value", sorted(PAPER_ONLY.items()))
def test_paper_stage_options_change_the_paper_result(short_file, baseline, tmp_path, flag,
                                                     value):
    rc, d, err = _json([short_file, "--radius", RADIUS, "--method", "paper", flag, value],
                       tmp_path, "p")
    assert rc == 0, err
    assert _results(d) != _results(baseline["paper"])


@pytest.mark.parametrize("flag,value", sorted(PAPER_ONLY.items()))
def test_paper_stage_options_are_refused_by_the_improved_method(short_file, tmp_path, flag,
                                                                value):
    rc, d, err = _json([short_file, "--radius", RADIUS, flag, value], tmp_path, "i")
    assert rc == 2 and d is None
    assert f"{flag}: the improved method does not use this option" in err
    assert "paper method" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("method", ["paper", "improved"])
@pytest.mark.parametrize("flag,value", [("--radius", "0.40"), ("--mode1-threshold", "30"),
                                        ("--tangential-sign", "1")])
def test_shared_options_change_the_result(short_file, baseline, tmp_path, method, flag, value):
    argv = [short_file, "--method", method, flag, value]
    if flag != "--radius":
        argv += ["--radius", RADIUS]
    rc, d, err = _json(argv, tmp_path, "s")
    assert rc in (0, 2), err
    if rc == 0:
        assert _results(d) != _results(baseline[method])
    else:
        assert "no swing found" in err or "turning point" in err


def test_method_option_changes_the_result(baseline):
    assert baseline["paper"]["method"] == "paper" and baseline["improved"]["method"] == "improved"
    assert baseline["paper"]["amplitudes"] != baseline["improved"]["amplitudes"]


def test_api_refuses_what_the_method_cannot_honour(short):
    rec = short[0]
    with pytest.raises(ParameterError, match="decimation: the improved method does not use"):
        analyze(rec, radius=RADIUS, decimation=5)
    with pytest.raises(ParameterError, match="kalman: the improved method does not use"):
        analyze(rec, radius=RADIUS, config=None, kalman=KalmanConfig(q_t=0.1))
    cfg = AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS, decimation_mode="pick")
    with pytest.raises(ParameterError, match="decimation_mode: the improved method"):
        analyze(rec, config=cfg)


def test_the_example_notebook_tour_runs(tmp_path):
    pytest.importorskip("pandas")
    pytest.importorskip("matplotlib")
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "examples" / "notebook_tour.py"
    proc = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("Result(method='improved'")
    first = next(ln for ln in lines if "amplitudes; the first" in ln)
    measured, true = (float(x.split()[0]) for x in
                      (first.split("the first ")[1], first.split("true: ")[1]))
    assert measured == pytest.approx(true, abs=0.1)
    assert (tmp_path / "angle.png").stat().st_size > 10_000


# -- the same routing by kind in every command ---------------------------------------------------

def test_kind_options_reach_compare_report_and_replay(short_file, tmp_path):
    """--kind / --gravity were accepted and ignored by compare, report and replay."""
    from pendulum_id.cli import build_parser
    from pendulum_id.cli.options import make_method as cli_method
    from pendulum_id.cli.options import read_input
    base = [short_file, "--radius", RADIUS, "--gravity", "removed"]
    rc, out, err = run_main(["compare", *base])
    assert rc == 0, err
    assert out.splitlines()[0].split() == ["freeswing"]
    rc, out, err = run_main(["compare", short_file, "--radius", RADIUS])
    assert rc == 0 and out.splitlines()[0].split() == ["paper", "improved"]
    html = tmp_path / "r.html"
    rc, _, err = run_main(["report", *base, "-o", html, "--no-figures", "-q"])
    assert rc == 0, err
    assert "<b>freeswing</b>" in html.read_text()
    args = build_parser().parse_args(["replay", *map(str, base)])
    assert isinstance(cli_method(read_input(args), args, "x"), FreeSwingMethod)
    args = build_parser().parse_args(["replay", str(short_file), "--radius", "0.42"])
    assert isinstance(cli_method(read_input(args), args, "x"), EomFitMethod)
    rc, _, err = run_main(["replay", *base, "--method", "paper", "--web", "127.0.0.1:0"])
    assert rc == 2 and "method 'paper' cannot analyse linear_acceleration data" in err


def test_the_demo_through_the_api_and_the_cli_gives_the_same_json(tmp_path):
    from pendulum_id.sim.simulate import paper_demo_config
    out = tmp_path / "demo.json"
    rc, _, err = run_main(["demo", "--json", out, "-q"])
    assert rc == 0, err
    cli = json.loads(out.read_text())
    cfg = paper_demo_config()
    api = json.loads(analyze(simulate(cfg)[0], radius=cfg.radius).to_json())
    assert api == cli
    assert len(api["amplitudes"]) == 202


# -- g from a length and the damping figures through the CLI (issue 16) ---------------------------

@pytest.mark.parametrize("method,rel", [("improved", 5e-4), ("paper", 5e-3)])
def test_g_from_the_simulators_length(tmp_path, method, rel):
    """The demo pendulum: L_eq = 0.388 m, g = 9.80665 m/s^2 in the simulator."""
    out = tmp_path / "g.json"
    rc, stdout, err = run_main(["demo", "--method", method, "--length", "0.388", "--json", out])
    assert rc == 0, err
    d = json.loads(out.read_text())
    assert d["g_m_s2"] == pytest.approx(9.80665, rel=rel)
    assert abs(d["g_m_s2"] - 9.80665) < 3 * d["g_se_m_s2"] + 1e-4
    assert d["length_m"] == 0.388 and "g = " in stdout
    fig = d["damping_figures"]
    # the simulator's viscous 0.019 1/s: zeta = b / omega0 for a viscous swing
    omega0 = math.sqrt(9.80665 / 0.388)
    assert fig["damping_ratio"] == pytest.approx(0.019 / omega0, rel=0.05 if method == "improved"
                                                 else 0.25)
    assert fig["quality_factor"] == pytest.approx(1 / (2 * fig["damping_ratio"]), rel=1e-12)
    rc, _, err = run_main(["demo", "--length", "-1", "-q"])
    assert rc == 2 and "length must be a positive number, got -1.0" in err


def test_dry_friction_figures():
    from pendulum_id.sim.scenarios import scenario
    cfg = scenario("dry", seed=21)          # 90 s: the swing sticks within it
    rec, _ = simulate(cfg)
    fig = analyze(rec, radius=cfg.radius).to_dict()["damping_figures"]
    assert fig["friction_rad_s2"] == pytest.approx(cfg.dry, rel=0.1)
    w02 = cfg.g / cfg.length_eq
    assert fig["loss_per_half_swing_deg"] == pytest.approx(math.degrees(2 * cfg.dry / w02),
                                                           rel=0.1)
