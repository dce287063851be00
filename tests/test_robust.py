"""The improved method on pendulums and sensors outside its scenario families (issue 12):
the radius from the data, a radius given wrong, strong sensor errors. Short recordings,
tolerances against the simulator's truth."""

import dataclasses
import json
import re

import pytest

from pendulum_id import analyze
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.simulate import paper_demo_config, simulate

_SIMS: dict = {}


def sim(duration: float = 30.0, **kw):
    """The paper's pendulum (0.03 m/s^2 noise, seed 2016), simulated once per session."""
    key = (duration, tuple(sorted(kw.items())))
    if key not in _SIMS:
        _SIMS[key] = simulate(dataclasses.replace(paper_demo_config(), duration=duration, **kw))
    return _SIMS[key]


@pytest.mark.parametrize("true_r,given", [(0.42, 0.46), (0.42, 0.35), (0.2, 0.25),
                                          (0.42, None)])
def test_radius_from_the_data(true_r, given):
    rec, truth = sim(radius=true_r)
    res = analyze(rec, radius=given)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.05
    assert s["angle"]["rms_deg"] < 0.05
    fig = res.details["radius"]
    assert fig["estimate_m"] == pytest.approx(true_r, rel=0.002)
    assert abs(fig["data_estimate_m"] - true_r) < 4 * fig["data_se_m"] + 1e-4
    warned = [w for w in res.warnings if "the data put the sensor at r =" in w]
    assert fig["contradicted"] == (given is not None) == bool(warned)
    if warned:
        assert f"not the {given:g} m given" in warned[0]


def test_given_radius_the_data_agree_with_is_kept():
    rec, truth = sim()
    res = analyze(rec, radius=0.42)
    fig = res.details["radius"]
    assert not fig["contradicted"] and not res.warnings
    assert fig["estimate_m"] == pytest.approx(0.42, abs=3 * fig["se_m"] + 1e-5)


def test_cli_warns_of_a_radius_the_data_contradict(tmp_path, capsys):
    from pendulum_id.cli import main
    rec = tmp_path / "rec.csv"
    assert main(["simulate", str(rec), "--duration", "20", "--noise", "0.03", "--seed", "4",
                 "-q"]) == 0
    capsys.readouterr()
    out = tmp_path / "o.json"
    assert main(["analyze", str(rec), "--radius", "0.3", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    found = re.search(r"pendulum-id: warning: the data put the sensor at r = ([0-9.]+) m", err)
    assert found and float(found.group(1)) == pytest.approx(0.42, rel=0.005)
    assert "not the 0.3 m given" in err
    doc = json.loads(out.read_text())
    assert any("not the 0.3 m given" in w for w in doc["warnings"])
    assert doc["radius"]["data_estimate_m"] == pytest.approx(0.42, rel=0.005)
