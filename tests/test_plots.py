"""Tests of the figures (``pendulum_id.io.plots`` and ``--plots``): every figure is written as a
valid PNG of a sensible size, readable on its own (title, axis labels with units, a legend), on
the demo recording and on a simulated one, with both methods; the improved method's figures
show its fitted model and standard errors; no output is left half-written; the core imports
without matplotlib. Every simulation is seeded.

Tests about the plumbing rather than the method use the paper's method (it is faster).
"""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from pendulum_id import analyze  # noqa: E402
from pendulum_id.cli import main  # noqa: E402
from pendulum_id.io.plots import (  # noqa: E402
    FIGURES,
    _png,
    fig_accelerations,
    fig_amplitudes,
    fig_angle,
    fig_parameters,
    fig_prediction_error,
    fig_relative_error,
    model_accelerations,
    model_curves,
    period_uncertainties,
    plot_result,
)
from pendulum_id.sim.simulate import SimulationConfig, save_truth, simulate, write_csv  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
METHODS = ("paper", "improved")
G = 9.80665


@pytest.fixture(scope="module")
def sim():
    """A simulated swing with noise (released at -30 deg, 30 s) and its truth."""
    return simulate(SimulationConfig(phi0_deg=-30.0, duration=30.0, noise=0.03, seed=7))


@pytest.fixture(scope="module")
def results(sim):
    """``results[method]``: the analysis of ``sim`` by that method (computed once)."""
    cache: dict = {}

    class Lazy(dict):
        def __missing__(self, method):
            cache[method] = analyze(sim[0], radius=0.42, method=method)
            self[method] = cache[method]
            return cache[method]
    return Lazy()


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height from the IHDR chunk of a PNG (asserting it is one)."""
    assert data[:8] == PNG_SIGNATURE, "not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    return struct.unpack(">II", data[16:24])


def check_pngs(folder: Path, names=FIGURES) -> None:
    for name in names:
        data = (folder / f"{name}.png").read_bytes()
        w, h = png_size(data)
        assert 800 <= w <= 3000 and 400 <= h <= 2000, (name, w, h)
        assert len(data) > 20_000, f"{name}: {len(data)} bytes, suspiciously empty"
    leftovers = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert not leftovers, leftovers


@pytest.mark.parametrize("method", METHODS)
def test_plot_result_writes_every_figure(sim, results, tmp_path, method):
    rec, truth = sim
    paths = plot_result(results[method], tmp_path / "figs", truth=truth, recording=rec)
    assert [p.stem for p in paths] == list(FIGURES)
    check_pngs(tmp_path / "figs")


def test_without_the_recording_there_is_no_accelerations_figure(results, tmp_path):
    paths = plot_result(results["paper"], tmp_path)
    assert [p.stem for p in paths] == [n for n in FIGURES if n != "fig6_accelerations"]


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


@pytest.mark.parametrize("method", METHODS)
def test_figures_are_readable_on_their_own(sim, results, method):
    """Each axes has a title or shares the figure's, axis labels with units, and a legend."""
    rec, truth = sim
    result = results[method]
    d = result.to_dict()
    figs = {"fig6": fig_accelerations(d, rec, G, result.course),
            "fig7": fig_angle(d, result.course, truth),
            "fig8": fig_amplitudes(d), "fig9": fig_prediction_error(d),
            "fig10": fig_relative_error(d), "parameters": fig_parameters(d)}
    for name, fig in figs.items():
        axes = fig.axes
        assert axes[0].get_title(), name
        for ax in axes:
            assert "[" in ax.get_ylabel() and "]" in ax.get_ylabel(), (name, ax.get_ylabel())
            legend = ax.get_legend()
            assert legend is not None and legend.get_texts(), name
        assert "t [s]" in axes[-1].get_xlabel(), name
        assert method in axes[0].get_title(), name
    legend7 = legend_texts(figs["fig7"].axes[0])
    assert "truth (simulator)" in legend7
    assert any(text.startswith("mode 1") for text in legend7)        # the modes are shaded
    legend8 = legend_texts(figs["fig8"].axes[0])
    assert any("predicted" in t for t in legend8) and any("measured" in t for t in legend8)
    legend6 = legend_texts(figs["fig6"].axes[1])
    assert any("bottom passages" in t for t in legend6)
    assert any("fitted model" in t for t in legend6) == (method == "improved")
    legend_p = legend_texts(figs["parameters"].axes[0])
    assert any("fitted model T(A)" in t for t in legend_p) == (method == "improved")
    assert any("mean of 5 periods" in t for t in legend_p) == (method == "paper")


def test_improved_figures_show_the_model_and_the_standard_errors(sim, results):
    """The fitted model of the readings follows the measured accelerations to the noise; the
    error bars are the result's standard errors; the model curves are the method's own."""
    rec, _ = sim
    result = results["improved"]
    d = result.to_dict()
    unc = d["uncertainties"]
    # Fig. 6: the sensor model of the estimated motion reproduces the readings (noise 0.03)
    t, y_t, y_n = model_accelerations(d, result.course, G)
    for y, a in ((y_t, rec.a_t), (y_n, rec.a_n)):
        res = np.interp(t, rec.t, a) - y
        assert np.median(np.abs(res)) < 0.04
    # Fig. 7: the course is drawn at (nearly) every sample, without gaps
    fig7 = fig_angle(d, result.course)
    line = next(ln for ln in fig7.axes[0].get_lines() if ln.get_label().startswith("phi"))
    assert len(line.get_xdata()) >= min(len(result.course), 19_000)
    assert np.isfinite(line.get_ydata()).all()
    # Fig. 8: the lower panel is the amplitudes' standard errors
    fig8 = fig_amplitudes(d)
    assert len(fig8.axes) == 2 and fig8.axes[1].get_ylabel() == "SE [deg]"
    drawn = sorted(y for ln in fig8.axes[1].get_lines() for y in ln.get_ydata())
    assert drawn == pytest.approx(sorted(unc["amplitudes_se_deg"]))
    # parameters: every period with its standard error as the bar
    se_T, se_d = period_uncertainties(d)
    assert se_T == pytest.approx(unc["periods_se_s"])
    assert np.isfinite(se_d).all() and (se_d > 0).all()
    fig = fig_parameters(d)
    half = []
    for c in fig.axes[0].containers:
        for seg in c.lines[2][0].get_segments():
            half.append(0.5 * (seg[1][1] - seg[0][1]))
    assert sorted(half) == pytest.approx(sorted(unc["periods_se_s"]))
    # the model curves agree with the result's own tables of T(A) and delta(A)
    grid = d["period_model"]["period_at_amplitude"]
    T, _ = model_curves(d, [g["amplitude_deg"] for g in grid])
    assert T == pytest.approx([g["period_s"] for g in grid], rel=1e-9)
    grid = d["delta_at_amplitude"]
    _, delta = model_curves(d, [g["amplitude_deg"] for g in grid])
    assert delta == pytest.approx([g["delta_per_s"] for g in grid], rel=1e-6)


def test_the_truth_changes_the_angle_figure(sim, results):
    rec, truth = sim
    d = results["improved"].to_dict()
    with_truth = _png(fig_angle(d, results["improved"].course, truth))
    without = _png(fig_angle(d, results["improved"].course))
    assert png_size(with_truth) == png_size(without)
    assert with_truth != without


def test_demo_plots(tmp_path, capsys):
    code = main(["demo", "-q", "--method", "paper", "--plots", str(tmp_path / "demo")])
    assert code == 0 and capsys.readouterr().err == ""
    check_pngs(tmp_path / "demo")


def test_analyze_plots_with_truth(sim, tmp_path, capsys):
    rec, truth = sim
    write_csv(rec, tmp_path / "rec.csv")
    save_truth(truth, tmp_path / "truth.json")
    code = main(["analyze", str(tmp_path / "rec.csv"), "--radius", "0.42", "-q",
                 "--method", "paper",
                 "--truth", str(tmp_path / "truth.json"), "--plots", str(tmp_path / "out"),
                 "--json", str(tmp_path / "out.json")])
    assert code == 0, capsys.readouterr().err
    check_pngs(tmp_path / "out")
    assert (tmp_path / "out.json").exists()


def test_a_bad_truth_file_leaves_no_output(sim, tmp_path, capsys):
    write_csv(sim[0], tmp_path / "rec.csv")
    (tmp_path / "truth.json").write_text("{not json")
    code = main(["analyze", str(tmp_path / "rec.csv"), "--radius", "0.42", "-q",
                 "--method", "paper",
                 "--truth", str(tmp_path / "truth.json"), "--plots", str(tmp_path / "out"),
                 "--json", str(tmp_path / "out.json")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "truth.json" in err
    assert not (tmp_path / "out.json").exists()
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_plots_into_a_file_is_an_error(sim, tmp_path, capsys):
    write_csv(sim[0], tmp_path / "rec.csv")
    (tmp_path / "taken").write_text("x")
    code = main(["analyze", str(tmp_path / "rec.csv"), "--radius", "0.42", "-q",
                 "--method", "paper",
                 "--plots", str(tmp_path / "taken"), "--json", str(tmp_path / "out.json")])
    err = capsys.readouterr().err
    assert code == 2 and "taken" in err and err.count("\n") == 1
    assert not (tmp_path / "out.json").exists()


def test_the_core_needs_no_matplotlib(tmp_path):
    """With matplotlib unimportable the core and the CLI work, and --plots says what to do."""
    code = r"""
import sys
sys.modules["matplotlib"] = None        # import matplotlib -> ImportError
import pendulum_id, pendulum_id.cli, pendulum_id.io.plots, pendulum_id.io.report
from pendulum_id.sim.simulate import SimulationConfig, simulate
from pendulum_id.core.errors import PendulumIdError
rec, _ = simulate(SimulationConfig(duration=8.0, seed=1))
result = pendulum_id.analyze(rec, radius=0.42, method="paper")
try:
    pendulum_id.io.plots.plot_result(result, "unused")
except PendulumIdError as exc:
    print("error:", exc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "plots need matplotlib" in out.stdout


@pytest.mark.parametrize("method", METHODS)
def test_a_barely_analysable_recording_still_gives_every_figure(tmp_path, method):
    """About one period (the paper's method: three turning points, one period, no prediction;
    the improved: at most one period): every figure, no warning."""
    import warnings
    rec, truth = simulate(SimulationConfig(phi0_deg=-20.0, hold=0.5, duration=3.0, seed=1))
    result = analyze(rec, radius=0.42, method=method)
    assert len(result.periods) <= 1 and len(result.turning_points) <= 3
    if method == "paper":
        assert not result.predictions
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_result(result, tmp_path, truth=truth, recording=rec)
    check_pngs(tmp_path)
