"""Cleaning: gaps, spikes, out-of-range and saturated samples, time order, blocks."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from pendulum_id.core.errors import ParameterError, PendulumIdError
from pendulum_id.core.physics import STANDARD_GRAVITY as G
from pendulum_id.methods.paper.clean import (
    CleanConfig,
    Cleaner,
    clipped_levels,
    clipped_readings,
    isolated_spikes,
)


def _signal(n=2000, rate=500.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    a_t = 0.5 * np.sin(2 * np.pi * 0.8 * t) + rng.normal(0, 0.03, n)
    a_n = G + 2 * np.sin(2 * np.pi * 1.6 * t) + rng.normal(0, 0.03, n)
    return t, a_t, a_n


def _run(cleaner, t, a_t, a_n, cuts=()):
    parts = [cleaner.process(t[a:b], a_t[a:b], a_n[a:b])
             for a, b in zip((0, *cuts), (*cuts, len(t)))]
    parts.append(cleaner.finish())
    return [np.concatenate([p[k] for p in parts]) for k in range(3)]


def test_clean_signal_passes_untouched():
    t, a_t, a_n = _signal()
    c = Cleaner(CleanConfig(500.0))
    out = _run(c, t, a_t, a_n)
    assert_array_equal(out[0], t)
    assert_array_equal(out[1], a_t)
    assert c.report.samples_in == c.report.samples_out == 2000
    assert c.report.rejected == 0 and c.report.gap_count == 0


def test_spikes_rejected_and_counted():
    t, a_t, a_n = _signal()
    a_t[[100, 700]] += [8.0, -6.0]
    a_n[1500] += 5.0
    c = Cleaner(CleanConfig(500.0))
    out = _run(c, t, a_t, a_n, cuts=(700, 701, 1501))      # spikes on block edges too
    assert c.report.spikes == 3
    assert len(out[0]) == 1997
    assert not np.isin([t[100], t[700], t[1500]], out[0]).any()


def test_isolated_spikes_needs_agreeing_neighbours():
    x = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 5.0, 5.0, 0.0])
    assert_array_equal(isolated_spikes(x, 2.0), [0, 0, 1, 0, 0, 0, 0, 0])   # a step pair is kept


def test_gaps_reported_not_filled():
    t, a_t, a_n = _signal()
    keep = np.ones(len(t), bool)
    keep[300:320] = False            # 20 samples lost
    keep[1000:1005] = False          # 5 samples lost
    c = Cleaner(CleanConfig(500.0))
    out = _run(c, t[keep], a_t[keep], a_n[keep], cuts=(300, 900))
    rep = c.report
    assert rep.gap_count == 2
    assert rep.lost_samples == 25
    assert rep.gap_duration == pytest.approx(25 / 500.0, rel=1e-9)
    assert rep.gaps[0][0] == pytest.approx(t[299])
    assert len(out[0]) == keep.sum()                   # nothing invented


def test_out_of_range_not_finite_and_saturation():
    t, a_t, a_n = _signal()
    a_n[50] = 9 * G              # beyond the +-5 g range: cannot come from the sensor
    a_t[60] = np.nan
    a_t[400:404] = 5 * G         # saturated: kept, flagged
    c = Cleaner(CleanConfig(500.0))
    out = _run(c, t, a_t, a_n)
    rep = c.report
    assert rep.out_of_range == 1 and rep.not_finite == 1
    assert rep.saturated == 4
    assert rep.saturated_t[0] == pytest.approx(t[400])
    assert len(out[0]) == 1998
    d = rep.to_dict()
    assert d["rejected"] == {"spikes": 0, "out_of_range": 1, "not_finite": 1}


def test_time_must_increase_even_across_blocks():
    t, a_t, a_n = _signal(100)
    c = Cleaner(CleanConfig(500.0))
    c.process(t[:50], a_t[:50], a_n[:50])
    with pytest.raises(PendulumIdError, match="time does not increase: 0.096 after 0.098"):
        c.process(t[48:], a_t[48:], a_n[48:])


def test_clean_config_validation():
    with pytest.raises(ParameterError, match="sample_rate must be a positive number, got -5"):
        CleanConfig(-5)


def test_a_spike_on_a_fast_signal_is_still_a_spike():
    """a_n of a swing at 80 deg on a 73 Hz logger moves by 2 m/s^2 from sample to sample: a
    spike of 7 m/s^2 there is one (the neighbours' own difference no longer hides it); a
    step (a release) and the fast signal itself are not."""
    from pendulum_id.methods.paper.clean import isolated_spikes
    x = np.linspace(0.0, 20.0, 11)             # 2 m/s^2 a sample
    spiked = x.copy()
    spiked[5] += 7.0
    assert np.flatnonzero(isolated_spikes(spiked, 2.0)).tolist() == [5]
    assert not isolated_spikes(x, 2.0).any()
    step = np.r_[np.zeros(5), np.full(6, 6.0)]
    assert not isolated_spikes(step, 2.0).any()
    small = x.copy()
    small[5] += 3.0                            # within threshold + the neighbours' spread
    assert not isolated_spikes(small, 2.0).any()


def test_a_channel_clipped_at_its_range_is_told_from_a_quantised_swing():
    """A swing read through a sensor clipped at 2 g: exactly the readings at the clip are
    marked (both sides), with their level and count; a quantised decaying swing that reaches
    its top quantum in several swings, a rest, and a smooth signal are not clipped."""
    t = np.arange(0.0, 60.0, 0.005)
    swing = 12.0 * np.exp(-0.01 * t) * np.sin(2 * np.pi * 0.8 * t) + 9.0
    clip = 2.0 * G
    x = np.clip(swing, -1.0, clip)
    mask, levels = clipped_levels(x)
    assert_array_equal(mask, (swing >= clip) | (swing <= -1.0))
    assert levels == [(clip, int((swing >= clip).sum())), (-1.0, int((swing <= -1.0).sum()))]
    assert levels[1][1] > 100
    # quantised to 0.02 m/s^2, decaying slowly: the top quantum in many swings, no clip
    q = 0.02
    quantised = np.round((0.3 * np.exp(-0.002 * t) * np.sin(2 * np.pi * 0.8 * t)) / q) * q
    assert not clipped_levels(quantised)[0].any() and clipped_levels(quantised)[1] == []
    rng = np.random.default_rng(3)
    rest = np.round((G + 0.01 * rng.standard_normal(len(t))) / q) * q
    assert clipped_levels(rest)[1] == []
    assert clipped_levels(swing)[1] == [] and clipped_levels(swing[:5])[1] == []


def test_clipped_readings_name_the_channel_the_level_and_the_first_time():
    t = np.arange(0.0, 10.0, 0.01)
    a_n = np.minimum(G + 15.0 * np.sin(np.pi * t) ** 2, 2.0 * G)
    mask, notes = clipped_readings(t, np.zeros_like(t) + 0.1 * np.sin(t), a_n)
    assert_array_equal(mask, a_n == 2.0 * G)
    assert len(notes) == 1
    assert notes[0].startswith(f"a_n is clipped at 19.6133 m/s^2 (2 g, the sensor's range?) in "
                               f"{int(mask.sum())} samples from t = {t[mask][0]:.3f} s")


def test_isolated_spikes_is_its_rule_sample_by_sample():
    """The mask (candidates first, the rule on them) against the docstring's rule written
    out sample by sample, on noisy rows with spikes, NaN and steps, in 1-D and 2-D."""
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1.5, (2, 400))
    x[:, rng.integers(1, 399, 30)] += rng.choice([-8.0, 8.0], 30)
    x[0, rng.integers(0, 400, 5)] = np.nan
    x[1, 200:] += 6.0                       # a step

    def rule(row, thr):
        out = np.zeros(len(row), dtype=bool)
        for i in range(1, len(row) - 1):
            dl, dr = row[i] - row[i - 1], row[i] - row[i + 1]
            out[i] = (abs(dl) > thr and abs(dr) > thr and np.sign(dl) == np.sign(dr)
                      and abs(0.5 * (dl + dr)) > thr + abs(row[i + 1] - row[i - 1]))
        return out

    for thr in (0.5, 2.0, 5.0):
        mask = isolated_spikes(x, thr)
        assert mask.any()
        for r in range(2):
            assert_array_equal(mask[r], rule(x[r], thr))
            assert_array_equal(isolated_spikes(x[r], thr), rule(x[r], thr))
