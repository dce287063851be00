"""The paper's identification and prediction stages on their own, with exact values:
eq. 4 and eq. 5 per same-side pair, Table 2's left/right/average, the modes and eq. 6."""

from __future__ import annotations

import math

import pytest

from pendulum_id.core.records import MODE0, MODE1, MODE2, Parameters, TurningPoint
from pendulum_id.methods.paper.identify import Identifier
from pendulum_id.methods.paper.predict import Predictor

T, DELTA = 1.25, -0.02


def swing(n: int, a0_deg: float = 30.0, t0: float = 1.0) -> list[TurningPoint]:
    """Turning points of an exact exponential decay, half a period apart, left first."""
    return [TurningPoint(t0 + k * T / 2, (-1) ** k * math.radians(a0_deg)
                         * math.exp(DELTA * k * T / 2)) for k in range(n)]


def test_periods_from_same_side_pairs():
    ident = Identifier(damping="paper")
    out = [ident.add(tp) for tp in swing(6)]
    assert out[:2] == [None, None] and all(p is not None for p in out[2:])
    p = ident.periods[0]
    assert (p.t, p.side, p.period) == (1.0, "left", pytest.approx(T, abs=1e-12))
    assert p.omega1 == pytest.approx(2 * math.pi / T, rel=1e-12)                  # eq. 4
    r = math.exp(DELTA * T)                    # phi2 = phi1 * r
    assert p.delta == pytest.approx(math.log(1 - (1 - r) / r) / T, rel=1e-12)    # eq. 5
    assert ident.periods[1].side == "right"


def test_the_exact_decrement_gives_delta_back():
    ident = Identifier(damping="exact")
    for tp in swing(8):
        ident.add(tp)
    assert all(p.delta == pytest.approx(DELTA, rel=1e-9) for p in ident.periods)
    t2 = ident.table2()
    for side in ("left", "right", "average"):
        assert t2["period_s"][side] == pytest.approx(T, abs=1e-12)
        assert t2["delta_per_s"][side] == pytest.approx(DELTA, rel=1e-9)
    assert t2["count"] == {"left": 3, "right": 3, "average": 6}
    ma = ident.moving_average()
    assert ma == Parameters(pytest.approx(T), pytest.approx(2 * math.pi / T),
                            pytest.approx(DELTA))


def test_a_missed_turning_point_forms_no_period_across_it():
    tps = swing(8)
    ident = Identifier(damping="exact")
    for tp in tps[:4] + tps[6:]:            # two lost in the noise: a gap of 1.5 periods
        ident.add(tp)
    assert [p.t for p in ident.periods] == [tps[0].t, tps[1].t]


def test_predictor_modes_and_eq6():
    pred = Predictor(threshold=math.radians(29.0))
    params = Parameters(T, 2 * math.pi / T, DELTA)
    tps = swing(6)
    pred.turning_point(tps[0], None)
    assert pred.mode == MODE0 and pred.course([2.0])[0][0] != pred.course([2.0])[0][0]  # nan
    pred.turning_point(tps[1], params)
    assert pred.mode == MODE1
    # the course from the anchor: phi_m exp(delta tau) cos(omega1 tau)
    tau = 0.3
    phi = pred.course([tps[1].t + tau])[0][0]
    assert phi == pytest.approx(tps[1].angle * math.exp(DELTA * tau)
                                * math.cos(2 * math.pi / T * tau), rel=1e-12)
    pred.turning_point(tps[2], params)
    p = pred.predictions[0]
    assert p.predicted == pytest.approx(-tps[1].angle * math.exp(DELTA * T / 2), rel=1e-12)
    assert p.error == pytest.approx(p.predicted - tps[2].angle, abs=1e-15)        # eq. 6
    assert abs(p.error) < 1e-12                 # an exact exponential decay: no error
    # below the threshold: mode 2, Table 1 frozen at the switch
    pred.turning_point(tps[3], params)
    assert pred.mode == MODE2 and pred.table1.t == tps[3].t
    pred.turning_point(tps[4], Parameters(2.0, math.pi, -1.0))     # ignored in mode 2
    assert pred.params == params
    assert abs(pred.predictions[-1].error) < 1e-12


def test_a_block_of_pieces_is_the_course_piece_by_piece():
    """piecewise_course (the stream's course, a block at once) gives each piece the damped
    course from its own turning point, to the bit, NaN in mode 0, and leaves the rows
    outside the pieces as they were."""
    import numpy as np
    from numpy.testing import assert_array_equal

    from pendulum_id.core.physics import damped_course
    from pendulum_id.methods.paper.predict import piecewise_course

    t = np.arange(40) * 0.02 + 5.0
    models = [(4.9, 0.5, 5.0, -0.01), None, (5.3, -0.4, 5.1, -0.02)]
    pieces = [(2, 12, models[0]), (12, 15, models[1]), (15, 30, models[2])]
    out = np.full((3, len(t)), 7.0)
    piecewise_course(t, pieces, out=out)
    for i, j, m in pieces:
        if m is None:
            assert np.isnan(out[:, i:j]).all()
            continue
        want = damped_course(t[i:j] - m[0], m[1], m[2], m[3])
        assert_array_equal(out[:, i:j], np.array(want))
    assert (out[:, :2] == 7.0).all() and (out[:, 30:] == 7.0).all()
    phi, _, _ = piecewise_course(t, pieces)                 # a new array: NaN outside
    assert np.isnan(phi[:2]).all() and phi[5] == out[0, 5]
