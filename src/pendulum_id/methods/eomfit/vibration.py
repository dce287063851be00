"""Structural vibration: a steady line in the spectrum of a_t or a_n away from the swing's
harmonics, taken out of the samples before the fit.

The fit weighs its residuals as white noise, and its bins (10 ms) average vibration well
above the swing away; a steady vibration at a few hertz (a crane's structure, a motor
nearby) is neither: 0.3 m/s^2 at 3 Hz on the paper's pendulum put the amplitudes 0.11 deg
off and lost a quarter of them, at 5 Hz 0.25 deg off. A sinusoid of constant amplitude and
frequency is one line in the spectrum; away from the swing's harmonics (whose frequency moves
with the amplitude) it is found there, its frequency refined by least squares on the samples
and the sinusoid taken out of them (0.006 and 0.010 deg then).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pendulum_id.methods.paper.events import robust_noise

#: A line is a peak of the power spectrum this many times the median power of the band
#: searched (a steady sinusoid of the noise's own amplitude stands 10^3-10^4 over it in
#: 130 s at 500 Hz; the largest of 10^5 bins of white noise about 12 times).
LINE_RATIO = 1e3
#: At most this many lines a channel.
MAX_LINES = 3
#: A line weaker than this many times the white noise of one sample is left to the fit's
#: noise: it barely moves the fit (0.3 m/s^2 at 5 Hz, ten times the noise, moved the
#: amplitudes by 0.25 deg), and the spectrum of a swing holds such "lines" of its own (after
#: that one, two at 1.78 Hz, 0.013 m/s^2 on a_n, whose removal left the amplitudes 0.087 deg
#: off where 0.010 without).
MIN_AMPLITUDE = 1.0
#: The swing's harmonics left alone: k = 1 .. HARMONICS times its frequencies, ...
HARMONICS = 8
#: ... widened by this share either way, and by SWING_BINS bins of the spectrum (a 5 %
#: margin left 3 Hz, 3.8 times the paper's pendulum's frequency, inside the 4th harmonic's
#: band of a 40 deg swing, where a_n's line is 2 g J4(A) = 0.01 m/s^2, spread over it).
SWING_MARGIN = 0.01
SWING_BINS = 4
#: No line is looked for below this many times the swing's highest frequency (slow drifts
#: of the offsets live there), ...
LOWEST = 1.5
#: ... nor above this many times: the windows of the fit, a period long, average a vibration
#: that fast away (0.3 m/s^2 at 25 times the paper's pendulum's frequency moved its
#: amplitudes by 0.003 deg; at 15 times by 0.07, at 6 by 0.25), and taking it out only
#: changes the coarse pass the fit starts from (bench_sweep --seed 2, vibration at 15 Hz and
#: more: 23 scenarios better by 0.005 deg and more, 15 worse, #105 0.016 -> 0.052).
HIGHEST = 20.0
#: The spectrum and the refinement look at the first this many samples (the subtraction
#: covers them all).
MAX_SAMPLES = 2 ** 19
#: A line is steady (:func:`_steady`) where in each of this many parts of the samples ...
STEADY_PARTS = 4
#: ... its phasor is within this share of its amplitude of the whole's.
STEADY_TOLERANCE = 0.25
#: Samples with a gap longer than GAP_STEPS sampling steps and GAP_S seconds are not searched
#: (a clock that jumped: the vibration's phase does not go on across it, and the spectrum's
#: grid would span the jump).
GAP_STEPS = 50
GAP_S = 0.5
#: The golden section looks at every k-th sample, about this many (the frequency is told by
#: the span, not the count: an hour's search took 1.4 s on 2^19 samples).
REFINE_SAMPLES = 2 ** 16
#: Steps of the golden-section search of a line's frequency over one bin.
REFINE_STEPS = 14


@dataclass(frozen=True)
class Line:
    """A steady vibration taken out of one channel: a cos(2 pi f t) + b sin(2 pi f t)."""

    channel: str            # "a_t" or "a_n"
    hz: float
    a: float                # m/s^2
    b: float                # m/s^2

    @property
    def amplitude(self) -> float:
        """The vibration's amplitude (m/s^2)."""
        return math.hypot(self.a, self.b)


def _phasor(t: np.ndarray, y: np.ndarray, hz: float,
            t0: float) -> tuple[float, float, float]:
    """a, b of the least-squares a cos + b sin (+ a constant) at ``hz`` through ``y``, the
    phase counted from ``t0`` (the normal equations of the three columns, 3 x 3), and the
    energy of ``y`` the sinusoid takes up, a (cos . y) + b (sin . y) (what the frequency
    search maximises)."""
    w = 2.0 * math.pi * hz * (t - t0)
    c, s = np.cos(w), np.sin(w)
    n = float(len(t))
    cs, cc, ss = float(c.sum()), float(c @ c), float(s @ s)
    sc, sn = float(c @ s), float(s.sum())
    A = np.array([[cc, sc, cs], [sc, ss, sn], [cs, sn, n]])
    r = np.array([float(c @ y), float(s @ y), float(y.sum())])
    coef = np.linalg.solve(A, r)
    a, b = float(coef[0]), float(coef[1])
    return a, b, a * float(r[0]) + b * float(r[1])


def _refined(t: np.ndarray, y: np.ndarray, hz: float, width: float) -> float:
    """``hz`` refined within +-``width`` / 2 by the explained energy's golden section."""
    lo, hi = hz - 0.5 * width, hz + 0.5 * width
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    e1, e2 = _phasor(t, y, x1, t[0])[2], _phasor(t, y, x2, t[0])[2]
    for _ in range(REFINE_STEPS):
        if e1 > e2:
            hi, x2, e2 = x2, x1, e1
            x1 = hi - g * (hi - lo)
            e1 = _phasor(t, y, x1, t[0])[2]
        else:
            lo, x1, e1 = x1, x2, e2
            x2 = lo + g * (hi - lo)
            e2 = _phasor(t, y, x2, t[0])[2]
    return 0.5 * (lo + hi)


def _allowed(f: np.ndarray, swing_hz: tuple[float, float], bin_hz: float) -> np.ndarray:
    """The frequencies a line is looked for at: from LOWEST to HIGHEST times the swing's,
    off every harmonic's band."""
    lo, hi = swing_hz
    ok = (f >= LOWEST * hi) & (f <= HIGHEST * hi)
    pad = SWING_BINS * bin_hz
    for k in range(1, HARMONICS + 1):
        ok &= ~((f >= k * lo * (1.0 - SWING_MARGIN) - pad)
                & (f <= k * hi * (1.0 + SWING_MARGIN) + pad))
    return ok


def vibration_lines(t: np.ndarray, y: np.ndarray, swing_hz: tuple[float, float],
                    channel: str = "") -> list[Line]:
    """The steady vibration lines in the samples ``y`` at times ``t`` (s), strongest first,
    away from the harmonics of a swing whose frequency runs over ``swing_hz`` (Hz, lowest
    and highest): each a peak of the Hann-windowed power spectrum LINE_RATIO times the
    band's median and more, its frequency refined by least squares on the samples.

    Parameters
    ----------
    t, y : ndarray
        Sample times (s, increasing) and one channel's readings (m/s^2).
    swing_hz : (float, float)
        The swing's lowest and highest frequency (its period grows with the amplitude).
    channel : str
        The channel's name, copied into each :class:`Line`.
    """
    n = min(len(t), MAX_SAMPLES)
    if n < 1024:
        return []
    t, y = np.asarray(t[:n], float), np.asarray(y[:n], float)
    step = np.diff(t)
    dt = float(np.median(step))
    if not dt > 0 or float(step.max()) > max(GAP_STEPS * dt, GAP_S):
        return []
    grid = t[0] + dt * np.arange(int((t[-1] - t[0]) / dt) + 1)
    nfft = 1 << int(math.ceil(math.log2(2 * len(grid))))
    f = np.fft.rfftfreq(nfft, dt)
    bin_hz = 1.0 / (nfft * dt)
    ok = _allowed(f, swing_hz, bin_hz) & (f < 0.45 / dt)
    if ok.sum() < 16:
        return []
    window = np.hanning(len(grid))
    lines: list[Line] = []
    rest = y.copy()
    for _ in range(MAX_LINES):
        u = np.interp(grid, t, rest)
        u = u - np.polyval(np.polyfit(grid - grid[0], u, 1), grid - grid[0])
        power = np.abs(np.fft.rfft(u * window, nfft)) ** 2
        k = int(np.flatnonzero(ok)[np.argmax(power[ok])])
        if not power[k] > LINE_RATIO * float(np.median(power[ok])) or not 0 < k < len(f) - 1:
            break
        # the peak between bins (a parabola through the log power), then least squares
        lp = np.log(power[k - 1:k + 2])
        den = lp[0] - 2.0 * lp[1] + lp[2]
        hz = f[k] + (0.5 * (lp[0] - lp[2]) / den * bin_hz if den < 0 else 0.0)
        every = slice(None, None, max(1, len(t) // REFINE_SAMPLES))
        hz = _refined(t[every], rest[every], hz, 2.0 * bin_hz)
        a, b, _ = _phasor(t, rest, hz, t[0])
        if math.hypot(a, b) < MIN_AMPLITUDE * float(robust_noise(rest)) \
                or not _steady(t, rest, hz, a, b):
            break
        rest -= _wave(t, t[0], hz, a, b)
        lines.append(Line(channel, hz, a, b))
    return lines


def _steady(t: np.ndarray, y: np.ndarray, hz: float, a: float, b: float) -> bool:
    """Whether the sinusoid a cos + b sin at ``hz`` holds in each of STEADY_PARTS parts of the
    samples, within STEADY_TOLERANCE of its amplitude (as a phasor: amplitude and phase). A
    swing's own lines are not steady: their amplitude falls with the swing's, and their
    frequency moves with it (a 5 m pendulum's a_n line at twice its frequency, 1.4 m/s^2,
    read as a vibration where the swing's frequency was a few percent off, put the
    amplitudes 7 deg off)."""
    whole = complex(a, b)
    edges = np.linspace(t[0], t[-1], STEADY_PARTS + 1)
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (t >= lo) & (t <= hi)
        if m.sum() < 16:
            return False
        if abs(complex(*_phasor(t[m], y[m], hz, t[0])[:2]) - whole) > \
                STEADY_TOLERANCE * abs(whole):
            return False
    return True


def _wave(t: np.ndarray, t0: float, hz: float, a: float, b: float) -> np.ndarray:
    w = 2.0 * math.pi * hz * (t - t0)
    return a * np.cos(w) + b * np.sin(w)


def without_vibration(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                      swing_hz: tuple[float, float]) -> tuple[list[Line], list[str]]:
    """Take the steady vibration lines (:func:`vibration_lines`) out of ``a_t`` and ``a_n``
    in place; the lines and a note of them for the result (none where there are none).

    Parameters
    ----------
    t, a_t, a_n : ndarray
        The cleaned samples (s, m/s^2); ``a_t`` and ``a_n`` are changed in place.
    swing_hz : (float, float)
        The swing's lowest and highest frequency (Hz).
    """
    lines: list[Line] = []
    t0 = float(t[0]) if len(t) else 0.0
    for name, y in (("a_t", a_t), ("a_n", a_n)):
        found = vibration_lines(t, y, swing_hz, name)
        for line in found:
            for lo in range(0, len(t), MAX_SAMPLES):     # in chunks: an hour's samples
                sl = slice(lo, lo + MAX_SAMPLES)
                y[sl] -= _wave(t[sl], t0, line.hz, line.a, line.b)
        lines += found
    if not lines:
        return [], []
    told = ", ".join(f"{ln.hz:.2f} Hz on {ln.channel} ({ln.amplitude:.3g} m/s^2)"
                     for ln in lines)
    return lines, [f"a steady vibration was taken out of the samples before the fit: {told}"]
