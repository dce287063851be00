"""Tests of the HTML report (``pendulum_id.io.report`` and ``pendulum-id report``): one
self-contained file with the figures embedded, the tables' values, the events, the cleaning and
the settings, nothing referenced from the network; on the demo recording and on a simulated
one, with both methods (the improved one's period model, damping law, sensor model and
uncertainties have their sections); fields the report does not know are still shown. Every
simulation is seeded.
"""

from __future__ import annotations

import base64
import json
import math
import re
from html.parser import HTMLParser

import pytest

pytest.importorskip("matplotlib")

from pendulum_id import analyze  # noqa: E402
from pendulum_id.cli import main  # noqa: E402
from pendulum_id.io.plots import FIGURES  # noqa: E402
from pendulum_id.io.report import render_report, write_report  # noqa: E402
from pendulum_id.sim.simulate import (  # noqa: E402
    SimulationConfig,
    paper_demo_config,
    save_truth,
    simulate,
    write_csv,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
METHODS = ("paper", "improved")
IMPROVED_SECTIONS = ["period-model", "damping", "sensor", "uncertainties"]


class Refs(HTMLParser):
    """Every URL-valued attribute, every tag name, and the text of the cells of each table."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.tags: set[str] = set()
        self.tables: dict[str, list[list[str]]] = {}
        self.captions: dict[str, str] = {}      # table id -> its <caption>
        self._table: str | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        a = dict(attrs)
        for key in ("src", "href", "action", "data", "poster", "srcset"):
            if key in a:
                self.urls.append(a[key])
        if tag == "table":
            self._table = a.get("id", f"table{len(self.tables)}")
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table:
            self._cell = []
        elif tag == "caption" and self._table:
            self._caption: list[str] | None = []

    def handle_endtag(self, tag):
        if tag == "caption" and self._table and getattr(self, "_caption", None) is not None:
            self.captions[self._table] = "".join(self._caption).strip()
            self._caption = None
        elif tag in ("td", "th") and self._cell is not None and self._table:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if getattr(self, "_caption", None) is not None:
            self._caption.append(data)
        if self._cell is not None:
            self._cell.append(data)


def parse(html: str) -> Refs:
    p = Refs()
    p.feed(html)
    return p


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A simulated recording with noise, spikes and lost samples, written as a file."""
    folder = tmp_path_factory.mktemp("sim")
    rec, truth = simulate(SimulationConfig(phi0_deg=-30.0, duration=30.0, noise=0.03,
                                           spikes=2e-4, loss=0.002, seed=11))
    write_csv(rec, folder / "rec.csv")
    save_truth(truth, folder / "truth.json")
    return folder, rec, truth


@pytest.fixture(scope="module")
def results(sim):
    """``results(method)``: the analysis of the recording's file by that method, as the
    report command reads it (computed once; the samples as written, so the standard errors
    agree to their last printed digit)."""
    cache: dict = {}

    def get(method: str):
        if method not in cache:
            cache[method] = analyze(str(sim[0] / "rec.csv"), radius=0.42, method=method)
        return cache[method]
    return get


def h2_ids(html: str) -> list[str]:
    return re.findall(r'<h2 id="s-([\w-]+)"', html)


def kv(refs: Refs, table: str) -> dict[str, list[str]]:
    """A key/value table as {first cell: the other cells}."""
    return {row[0]: row[1:] for row in refs.tables[table]}


def number(cell: str) -> tuple[float, float | None]:
    """'1.25 ± 3e-05' -> (1.25, 3e-05); '1.25' -> (1.25, None)."""
    value, _, se = cell.partition(" ± ")
    return float(value), (float(se) if se else None)


def check_self_contained(html: str) -> Refs:
    refs = parse(html)
    assert "http://" not in html and "https://" not in html
    assert all(u.startswith("data:") or u.startswith("#") for u in refs.urls), refs.urls
    assert not refs.tags & {"script", "link", "iframe", "object", "embed"}
    return refs


def embedded_pngs(refs: Refs) -> list[bytes]:
    out = []
    for u in refs.urls:
        if u.startswith("data:image/png;base64,"):
            data = base64.b64decode(u.split(",", 1)[1], validate=True)
            assert data[:8] == PNG_SIGNATURE and len(data) > 20_000
            out.append(data)
    return out


@pytest.mark.parametrize("method", METHODS)
def test_report_command_on_a_simulated_recording(sim, results, capsys, method):
    folder, rec, truth = sim
    out = folder / f"report-{method}.html"
    code = main(["report", str(folder / "rec.csv"), "--radius", "0.42", "-o", str(out),
                 "--truth", str(folder / "truth.json"), "--method", method])
    assert code == 0, capsys.readouterr().err
    html = out.read_text(encoding="utf-8")
    refs = check_self_contained(html)
    assert len(embedded_pngs(refs)) == len(FIGURES)

    result = results(method)
    d = result.to_dict()
    assert d["method"] == method
    t2 = {row[0]: row[1:] for row in refs.tables["table2"][1:]}
    for key, label, spec in (("period_s", "T [s]", ".5f"),
                             ("omega1_rad_s", "omega1 [rad/s]", ".5f"),
                             ("delta_per_s", "delta [1/s]", ".6f")):
        assert t2[label] == [format(d[key][s], spec) for s in ("left", "right", "average")]
    assert t2["periods used"] == [str(d["table2_count"][s]) for s in ("left", "right", "average")]
    t1 = refs.tables["table1"][1]
    assert t1 == [format(d["table1"]["t"], ".3f"),
                  format(d["table1"]["last_amplitude_deg"], ".3f"),
                  format(d["table1"]["period_s"], ".5f"),
                  format(d["table1"]["omega1_rad_s"], ".5f"),
                  format(d["table1"]["delta_per_s"], ".6f")]
    events = [row[:2] for row in refs.tables["events"][1:]]
    assert [format(d["release_t"], ".3f"), "release"] in events
    assert len(events) == len(d["events"])
    cleaning = {row[0]: row[1] for row in refs.tables["cleaning"]}
    c = d["cleaning"]
    assert cleaning["samples in"] == str(c["samples_in"])
    assert cleaning["rejected: spikes"] == str(c["rejected"]["spikes"])
    assert c["rejected"]["spikes"] > 0 and c["gaps"]["count"] > 0     # something was found
    assert cleaning["gaps"] == str(c["gaps"]["count"])
    settings = {row[0]: row[1] for row in refs.tables["settings"]}
    assert settings["radius"] == "0.42" and settings["method"] == method
    if method == "paper":
        assert settings["kalman.q_t"] == format(d["settings"]["kalman"]["q_t"], ".6g")
    else:
        assert not [k for k in settings if k.startswith("kalman") or k.startswith("decim")]
    assert len(refs.tables["data-amplitudes"]) == len(d["amplitudes"]) + 1
    assert "Against the simulator" in html
    assert "Further results" not in html       # every key of the result has its section
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]   # no temp file left
    if method == "paper":
        assert not set(IMPROVED_SECTIONS) & set(h2_ids(html))
        assert len(refs.tables["data-bottom_passages"]) == len(d["bottom_passages"]) + 1
        return

    # the improved method's sections, with the values of the result
    assert h2_ids(html)[3:8] == ["figures-quoted", *IMPROVED_SECTIONS]
    se2 = d["uncertainties"]["table2"]
    for key, label in (("period_s", "SE of T [s]"), ("delta_per_s", "SE of delta [1/s]")):
        assert t2[label] == [format(se2[key][s], ".2e") for s in ("left", "right", "average")]
    pm, law, sensor = d["period_model"], d["damping"], d["sensor"]
    model = kv(refs, "period-model")
    value, se = number(model["small-swing period T0"][0])     # the SE to 2 digits
    assert value == pytest.approx(pm["T0_s"], rel=1e-6)
    assert se == pytest.approx(pm["T0_se_s"], rel=0.05)
    assert number(model["equivalent length L_eq = g/omega0²"][0])[0] == pytest.approx(
        pm["L_eq_m"], abs=1e-5)
    assert len(refs.tables["period-at-amplitude"]) == len(pm["period_at_amplitude"]) + 1
    damping = kv(refs, "damping")
    assert damping["law (lowest BIC)"][0] == law["law"]
    value, se = number(damping["viscous b"][0])
    assert value == pytest.approx(law["viscous_per_s"], rel=1e-5)
    assert law["viscous_per_s"] == pytest.approx(0.019, rel=0.05)        # the simulator's
    if "viscous" in law["se"]:
        assert se == pytest.approx(law["se"]["viscous"], rel=0.05)
    candidates = {row[0]: row for row in refs.tables["damping-candidates"][1:]}
    assert set(candidates) == set(law["bic"]) and candidates[law["law"]][-1] == "yes"
    assert len(refs.tables["delta-at-amplitude"]) == len(d["delta_at_amplitude"]) + 1
    sens = kv(refs, "sensor")
    assert number(sens["gain, tangential"][0])[0] == pytest.approx(sensor["gain_t"], abs=1e-5)
    assert number(sens["bias drift over the recording, normal"][0])[1] == pytest.approx(
        sensor["se"]["bias_drift_n_m_s2"], rel=0.05)              # the SE, to 2 digits
    assert number(sens["noise per sample, normal"][0])[0] == pytest.approx(
        sensor["noise_n_m_s2"], abs=1e-4)
    assert sensor["noise_n_m_s2"] == pytest.approx(0.03, rel=0.2)       # the simulator's
    unc = kv(refs, "uncertainties")
    amp_se = d["uncertainties"]["amplitudes_se_deg"]
    key = f"amplitude: median SE (max) over {len(amp_se)}"
    assert float(unc[key][0].split()[0]) == pytest.approx(sorted(amp_se)[len(amp_se) // 2],
                                                          rel=0.3)
    fit = kv(refs, "fit")
    assert fit["windows (one per turning point)"][0] == str(d["fit"]["windows"])
    amplitudes = refs.tables["data-amplitudes"]
    assert amplitudes[0][2:] == ["SE [deg]", "SE of t [s]"]
    assert [row[2] for row in amplitudes[1:]] == [format(x, ".3g") for x in amp_se]
    assert "data-bottom_passages" not in refs.tables      # the improved method has none


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demo")
    rec, truth = simulate(paper_demo_config())
    write_csv(rec, folder / "demo.csv")
    return folder, truth


@pytest.mark.parametrize("method", METHODS)
def test_report_on_the_demo_recording(demo, capsys, method):
    folder, truth = demo
    out = folder / f"demo-{method}.html"
    code = main(["report", str(folder / "demo.csv"), "--radius", "0.42", "-q",
                 "--method", method, "-o", str(out)])
    assert code == 0 and capsys.readouterr().out == ""
    refs = check_self_contained(out.read_text(encoding="utf-8"))
    assert len(embedded_pngs(refs)) == len(FIGURES)
    t1 = refs.tables["table1"][1]
    if method == "paper":
        assert float(t1[2]) == pytest.approx(1.2624, abs=0.005)    # T near the paper's
        return
    # the improved method's T at the first amplitude below 10 deg is the true one there
    amp = abs(float(t1[1]))
    tp_t = [t for t, _ in truth.turning_points]
    tp_a = [abs(a) for _, a in truth.turning_points]
    k = min(range(len(tp_a) - 2), key=lambda i: abs(math.degrees(tp_a[i]) - amp))
    assert float(t1[2]) == pytest.approx(tp_t[k + 2] - tp_t[k], abs=0.002)
    cfg = paper_demo_config()
    T0 = 2 * math.pi * math.sqrt(cfg.length_eq / cfg.g)
    model = kv(refs, "period-model")
    assert number(model["small-swing period T0"][0])[0] == pytest.approx(T0, rel=5e-4)
    assert kv(refs, "damping")["law (lowest BIC)"][0] == "viscous"     # as simulated


def test_unknown_result_fields_are_shown(results):
    """A field added by another method (here "segments") appears in the report."""
    result = results("improved")
    base = result.to_dict

    def extended():
        d = base()
        d["segments"] = [{"t_start": 0.5, "t_end": 31.25, "kind": "free swing"}]
        d["link"] = {"rssi_dbm": -61.5, "lost_packets": 3}
        return d
    result.to_dict = extended
    try:
        html = render_report(result, figures=False)
    finally:
        del result.to_dict                     # the shared result is left as it was
    check_self_contained(html)
    assert "Further results" in html
    assert "segments" in html and "31.25" in html and "free swing" in html
    assert "rssi_dbm" in html and "-61.5" in html


@pytest.mark.parametrize("method", METHODS)
def test_report_escapes_what_it_shows(results, method):
    result = results(method)
    source, result.source = result.source, "<script>alert(1)</script>.csv"
    try:
        html = render_report(result, figures=False)
    finally:
        result.source = source
    assert "<script>" not in html and "&lt;script&gt;" in html


def test_report_bad_input_leaves_no_file(tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("t,a_t,a_n\n0,1,x\n")
    out = tmp_path / "r.html"
    code = main(["report", str(tmp_path / "bad.csv"), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("pendulum-id: error: ") and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "bad.csv"]


@pytest.mark.parametrize("method", METHODS)
def test_write_report_is_atomic(results, tmp_path, method):
    path = write_report(results(method), tmp_path / "r.html", figures=False)
    html = path.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    extra = IMPROVED_SECTIONS if method == "improved" else []
    assert h2_ids(html)[:7 + len(extra)] == \
        ["summary", "table1", "table2", "figures-quoted", *extra, "prediction", "events",
         "cleaning"]
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]


def test_report_quotes_the_damping_figures_and_g(tmp_path):
    from conftest import run_main
    rec, _ = simulate(SimulationConfig(duration=30.0, seed=4, noise=0.03))
    path = tmp_path / "rec.csv"
    write_csv(rec, path)
    html, js = tmp_path / "r.html", tmp_path / "r.json"
    rc, _, err = run_main(["report", path, "--radius", "0.42", "--length", "0.388", "-o", html,
                           "--no-figures", "-q"])
    assert rc == 0, err
    assert run_main(["analyze", path, "--radius", "0.42", "--length", "0.388", "--json", js,
                     "-q"])[0] == 0
    d = json.loads(js.read_text())
    text = html.read_text(encoding="utf-8")
    section = text[text.index('id="s-figures-quoted"'):text.index('id="s-period-model"')]
    for label in ("logarithmic decrement", "damping ratio", "quality factor", "decay time",
                  "g from the length 0.388 m"):
        assert label in section, label
    assert f"{d['damping_figures']['quality_factor']:.5g}" in section
    assert f"{d['g_m_s2']:.6g}" in section


# ----------------------------------------------------------------------------- issue 16


@pytest.fixture(scope="module")
def near_centre():
    """A sensor close to the centre of oscillation (r = 0.5 m, L_eq = 0.52 m): released at
    -30 deg, the rest reads a_t = g sin(-30 deg) = -4.9 m/s^2 while the swing spans only
    g sin(phi) (1 - r/L_eq), about +-0.2 m/s^2. Short and still swinging at its end."""
    cfg = SimulationConfig(phi0_deg=-30.0, radius=0.5, length_eq=0.52, duration=14.0,
                           hold=2.0, noise=0.02, seed=4)
    rec, _ = simulate(cfg)
    return rec, {m: analyze(rec, radius=0.5, method=m) for m in METHODS}


@pytest.mark.parametrize("method", METHODS)
def test_fig6_scales_a_t_on_the_swing_not_the_rest(near_centre, method):
    from pendulum_id.io.plots import fig_accelerations, tangential_limits
    rec, res = near_centre
    d = res[method].to_dict()
    fig = fig_accelerations(d, rec, 9.80665, res[method].course)
    lo, hi = fig.axes[0].get_ylim()
    after = rec.a_t[rec.t > d["release_t"]]
    before = rec.a_t[rec.t < d["release_t"] - 0.1]
    assert before.mean() == pytest.approx(-4.9, abs=0.1)          # the rest is far below
    assert after.min() > -1.0 and after.max() < 1.0
    assert -1.2 < lo < after.min() + 0.1 and after.max() - 0.1 < hi < 1.2   # the swing fills it
    assert hi - lo < 0.35 * (after.max() - before.mean())
    assert tangential_limits(d, rec) == (pytest.approx(lo), pytest.approx(hi), True)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert any("off the scale" in t and "-4.9" in t for t in texts), texts
    html = render_report(res[method], recording=rec)
    assert "the rest before the release lies beyond it and is clipped" in html


def test_fig6_unclipped_when_the_rest_is_within_the_swing():
    from pendulum_id.io.plots import fig_accelerations, tangential_limits
    # far outside the centre of oscillation (r = 0.9 m, L_eq = 0.35 m) a turning point reads
    # a_t = g sin(phi) (1 - r/L_eq), 1.6 times the rest's g sin(phi)
    rec, _ = simulate(SimulationConfig(phi0_deg=-20.0, radius=0.9, length_eq=0.35,
                                       duration=12.0, noise=0.02, seed=5))
    res = analyze(rec, radius=0.9, method="paper")
    d = res.to_dict()
    lo, hi, clipped = tangential_limits(d, rec)
    rest = rec.a_t[rec.t < d["release_t"]]
    assert not clipped and lo < rest.min() and rest.max() < hi
    fig = fig_accelerations(d, rec, 9.80665)
    assert fig.axes[0].get_ylim() == (pytest.approx(lo), pytest.approx(hi))
    assert not fig.axes[0].texts
    assert "is clipped" not in render_report(res, recording=rec)


@pytest.mark.parametrize("method", METHODS)
def test_tables_have_captions_units_and_only_the_methods_settings(near_centre, method):
    res = near_centre[1][method]
    d = res.to_dict()
    assert d["stop_t"] is None                                    # still swinging at the end
    html = render_report(res, figures=False)
    refs = parse(html)
    assert "not reached s" not in html
    summary = kv(refs, "summary")
    assert summary["stop"] == ["not reached", ""]
    assert summary["resting angle after the stop"] == ["–", ""]     # no unit without a value
    head = d["headline"]                    # the headline figures with their standard errors
    assert summary["period T"] == [f"{head['period_s']:.6f} ± {head['period_se_s']:.2g}", "s"]
    assert summary["damping delta"] == [
        f"{head['delta_per_s']:.6f} ± {head['delta_se_per_s']:.2g}", "1/s"]
    if method == "improved":
        rad = d["radius"]
        assert summary["radius from the data"] == [
            f"{rad['data_estimate_m']:.5f} ± {rad['data_se_m']:.2g}", "m"]
        assert summary["radius used"] == [f"{rad['used_m']:.5f}", "m"]
        assert refs.captions["period-at-amplitude"].startswith("The period T(A)")
        assert refs.captions["delta-at-amplitude"].startswith("The damping delta(A)")
    settings = kv(refs, "settings")
    units = {k: v[1] for k, v in settings.items()}
    assert units["sample_rate"] == "Hz" and units["radius"] == "m" and units["g"] == "m/s²"
    assert units["mode1_threshold_deg"] == "deg" and units["spike_threshold"] == "m/s²"
    assert units["range_g"] == "g"
    from pendulum_id.io.report import SETTING_UNITS
    choices = {"method", "tangential_sign", "decimation_mode", "side_rule"}
    for key, unit in units.items():          # every numeric setting has its unit
        assert key in SETTING_UNITS, key
        assert unit or key in choices or settings[key][0] == "–", key
    kalman = [k for k in settings if k.startswith("kalman.")]
    paper_only = {"decimation", "decimation_mode", "hysteresis_min", "rest_tolerance",
                  "stop_factor", "side_rule"}
    if method == "paper":
        assert len(kalman) == 5 and units["kalman.q_t"] == "(m/s²)² per sample"
        assert paper_only <= set(settings) and units["decimation"] == "samples"
    else:
        assert kalman == [] and not paper_only & set(settings)
        assert "Kalman filter and decimation are the paper method" in html
