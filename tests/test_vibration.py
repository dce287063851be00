"""Steady vibration lines taken out of the samples before the fit (methods/eomfit/vibration.py)."""

import dataclasses
import math

import numpy as np
import pytest

from pendulum_id import analyze
from pendulum_id.methods.eomfit.vibration import (
    MIN_AMPLITUDE,
    vibration_lines,
    without_vibration,
)
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.simulate import paper_demo_config, simulate

RATE = 500.0
F0 = 0.8


def swing(duration: float = 60.0, seed: int = 1):
    """A decaying swing's a_t and a_n (their harmonics: f0, 3 f0 on a_t; 2 f0, 4 f0 on a_n,
    its frequency falling 3 % as the amplitude grows) and white noise of 0.03 m/s^2."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / RATE)
    amp = 0.7 * np.exp(-0.02 * t)
    phase = 2.0 * np.pi * np.cumsum(F0 * (1.0 - 0.03 * amp / 0.7)) / RATE
    phi = amp * np.cos(phase)
    a_t = 9.81 * 0.1 * np.sin(phi) + rng.normal(0.0, 0.03, t.size)
    a_n = 9.81 * np.cos(phi) + 3.0 * (amp * np.sin(phase)) ** 2 + rng.normal(0.0, 0.03, t.size)
    return t, a_t, a_n


def test_a_steady_vibration_is_found_to_its_frequency_and_amplitude():
    t, a_t, _ = swing()
    y = a_t + 0.3 * np.sin(2.0 * np.pi * 3.5 * t + 0.4)
    (line,) = vibration_lines(t, y, (0.77, F0), "a_t")
    assert line.channel == "a_t"
    assert line.hz == pytest.approx(3.5, abs=2e-4)
    assert line.amplitude == pytest.approx(0.3, rel=0.01)


def test_the_swing_and_its_harmonics_are_no_vibration():
    t, a_t, a_n = swing()
    assert vibration_lines(t, a_t, (0.77, F0)) == []
    assert vibration_lines(t, a_n, (0.77, F0)) == []


def test_a_line_weaker_than_the_noise_is_left():
    t, a_t, _ = swing()
    y = a_t + 0.5 * MIN_AMPLITUDE * 0.03 * np.sin(2.0 * np.pi * 7.0 * t)
    assert vibration_lines(t, y, (0.77, F0)) == []


def test_without_vibration_takes_the_lines_out_in_place_with_a_note():
    t, a_t, a_n = swing()
    clean_t, clean_n = a_t.copy(), a_n.copy()
    a_t += 0.2 * np.sin(2.0 * np.pi * 11.0 * t)
    a_n += 0.25 * np.cos(2.0 * np.pi * 11.0 * t + 1.0)
    lines, notes = without_vibration(t, a_t, a_n, (0.77, F0))
    assert [ln.channel for ln in lines] == ["a_t", "a_n"]
    np.testing.assert_allclose(a_t, clean_t, atol=0.01)
    np.testing.assert_allclose(a_n, clean_n, atol=0.01)
    (note,) = notes
    assert "11.00 Hz on a_t (0.2 m/s^2)" in note and "11.00 Hz on a_n (0.25" in note
    assert [ln.amplitude for ln in lines] == pytest.approx([0.2, 0.25], rel=0.01)
    assert without_vibration(t, clean_t, clean_n, (0.77, F0)) == ([], [])


def test_too_few_samples_tell_no_line():
    t = np.arange(0.0, 1.0, 1.0 / RATE)
    assert vibration_lines(t, np.sin(2.0 * np.pi * 20.0 * t), (0.77, F0)) == []


@pytest.mark.parametrize("hz", [3.0, 5.0])
def test_a_crane_like_vibration_of_a_few_hertz_no_longer_moves_the_amplitudes(hz):
    """0.3 m/s^2 at 3 and 5 Hz on the paper's pendulum (3.8 and 6.3 times its frequency, ten
    times the noise): the fit took the vibration for white noise, and its bins do not average
    it away: the amplitudes were 0.11 and 0.25 deg off, and at 3 Hz a quarter of them lost.
    Taken out before the fit, they are as without it (0.010 deg)."""
    cfg = dataclasses.replace(paper_demo_config(), noise=0.03, vibration=0.3,
                              vibration_hz=hz, seed=33)
    rec, truth = simulate(cfg)
    res = analyze(rec, radius=0.42)
    s = score(res, truth)
    assert s["amplitudes"]["found_fraction"] == 1.0
    assert s["amplitudes"]["rms_deg"] < 0.02 and s["angle"]["rms_deg"] < 0.02, s
    assert any(f"{hz:.2f} Hz on a_t" in w and f"{hz:.2f} Hz on a_n" in w
               for w in res.warnings)
    assert math.isfinite(res.final_params.period)


def test_samples_across_a_clock_jump_are_not_searched():
    """A clock that jumped by 10^9 s: the spectrum's grid would span the jump (7 TiB), and
    the vibration's phase does not go on across it; nothing is taken out."""
    t, a_t, _ = swing()
    t = t.copy()
    t[len(t) // 2:] += 1e9
    y = a_t + 0.3 * np.sin(2.0 * np.pi * 3.5 * t)
    assert vibration_lines(t, y, (0.77, F0)) == []
