"""The coarse pass of the improved method: the paper's stages, tuned to the pendulum.

The coarse pass (:class:`~pendulum_id.methods.paper.stream.PaperMethod` with the settings of
:func:`coarse_config`) gives the joint fit its seeds: the release, the turning points (the
minima of a_n, their times to a fraction of a period, their amplitudes to a degree or so)
and the stop. Its Kalman filter is a first-order smoother; by default its cutoff is 8 Hz,
which suits a short pendulum but lets through vibration at 15-25 Hz that, on a long pendulum
or a small swing, outweighs the swing's own a_n (g (1 - cos A) (1 + 2 r/L_eq): 0.16 m/s^2 at
6 deg). :func:`swing_tuning` reads the swing's frequency and what the filter would let
through besides it from one spectrum of the samples, and :func:`coarse_config` sets the
cutoff a few times above the swing's frequency, the hysteresis of the turning points above
what is left of noise and vibration, and the stop's noise floor and window to match. Where
a_n's swing is lost even so (a long pendulum's small swing under vibration: a_n rises with
A^2, a_t swings with A), the coarse pass's periods disagree with the spectrum's
(:func:`periods_agree`), and :func:`tangential_turns` reads the turning points from a_t's
extremes instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from pendulum_id.core.config import AnalysisConfig, KalmanConfig
from pendulum_id.core.records import TurningPoint
from pendulum_id.methods.paper.events import robust_noise
from pendulum_id.methods.paper.identify import Identifier
from pendulum_id.methods.paper.kalman import steady_gain

#: The coarse pass's event detection runs at about this rate (Hz): the paper's 50 Hz.
COARSE_RATE = 50.0
#: The Kalman filter's measurement variance in the coarse pass (its process variance sets
#: the cutoff: q = r (2 pi f_c / f_s)^2).
COARSE_R = 0.022
#: The cutoff (Hz) without a tuning, and its upper limit.
CUTOFF_MAX = 8.0
#: The cutoff is the first of these many times the swing's frequency (a_n swings at twice
#: it; at 6 its second harmonic, four times, is still passed at 0.8) at which the hysteresis
#: is at most SWING_SHARE of a_n's swing through the filter (else the one with the best
#: ratio of the two), and at least CUTOFF_MIN Hz: a lower cutoff delays the turning points
#: (at 2, by a tenth of a period), so it is taken only where the noise calls for it.
CUTOFFS_PER_SWING, SWING_SHARE, CUTOFF_MIN = (6.0, 4.0, 3.0, 2.0), 0.25, 0.2
#: The hysteresis of the minima and maxima of a_n: this many standard deviations of what the
#: filter lets through besides the swing, and at least HYSTERESIS_FLOOR (m/s^2); the paper's
#: coarse pass used 0.05 whatever the sensor.
HYSTERESIS_SIGMAS, HYSTERESIS_FLOOR = 6.0, 0.004
#: The swing frequencies looked for (Hz): an L_eq of 280 m to 2.8 cm.
SWING_BAND = (0.03, 3.0)
#: A sample this many times the median deviation off its neighbours' median is a spike.
SPIKE_SPREADS = 20.0
#: At most this many seconds of samples enter the spectrum (:func:`_liveliest_start`).
SPECTRUM_SPAN = 600.0
#: :func:`_clear_line`: the swing's line stands this many times out of the median of its
#: spectrum from f / LINE_SPAN to f LINE_SPAN.
LINE_CONTRAST, LINE_SPAN = 20.0, 1.5
#: :func:`misalignment`: a_t's line this many times its spectrum's median, a standard
#: error of at most MISALIGNMENT_SE deg, at most MISALIGNMENT_MAX deg, in steps of
#: MISALIGNMENT_STEP (tunings of the raw and the cleaned samples agree).
MISALIGNMENT_SNR, MISALIGNMENT_SE, MISALIGNMENT_MAX, MISALIGNMENT_STEP = 100.0, 0.5, 15.0, 0.25


@dataclass(frozen=True)
class SwingTuning:
    """What one spectrum of the samples tells the coarse pass (:func:`swing_tuning`).

    Attributes
    ----------
    frequency : float
        The swing's frequency (Hz): the peak of a_t's spectrum at f and a_n's at 2 f.
    cutoff : float
        The coarse filter's cutoff (Hz) for it.
    residual : float
        The standard deviation (m/s^2) of a_n through that filter, the swing taken out: the
        noise and the vibration the event detection sees. (Not of a_t: a_t steps at the
        release, and a step's spectrum is no noise.)
    misalignment_deg : float
        The angle the sensor's axes are turned by in the swing plane (:func:`misalignment`),
        which the coarse pass turns back: a_t's line leaking into a_n would otherwise make
        every other minimum of a small swing's a_n too shallow to be seen.
    clear : bool
        Whether the swing's line stands LINE_CONTRAST times out of its neighbourhood
        (:func:`_clear_line`); else ``frequency`` is only the best score's, which may be
        noise's (a swing that fades within a minute).
    """

    frequency: float
    cutoff: float
    residual: float
    misalignment_deg: float = 0.0
    clear: bool = True


def _grid(x: float, steps: int = 4) -> float:
    """``x`` rounded to the nearest of 2**(k/steps): tunings from slightly different samples
    (the raw ones and the cleaned ones) give the same settings."""
    return float(2.0 ** (round(steps * math.log2(x)) / steps))


def process_variance(cutoff: float, sample_rate: float) -> float:
    """The coarse Kalman filter's process variance for ``cutoff`` Hz: q = r (2 pi f_c / f_s)^2
    (r = COARSE_R)."""
    return COARSE_R * (2.0 * math.pi * cutoff / sample_rate) ** 2


def smoother_gain(cutoff: float, sample_rate: float) -> float:
    """The steady gain k of the coarse Kalman filter (x += k (z - x)) for ``cutoff`` Hz
    (:func:`~pendulum_id.methods.paper.kalman.steady_gain` of :func:`process_variance`,
    docs/design.md §3 step 2)."""
    return steady_gain(process_variance(cutoff, sample_rate), COARSE_R)


def smoother_delay(q: float, r: float, sample_rate: float, omega: float) -> float:
    """The delay (s) of the coarse Kalman filter's steady recursion x += k (z - x), with k
    the steady gain of its variances ``q, r``, for a swing at ``omega`` (rad/s): its phase
    lag arctan((1 - k) sin w / (1 - (1 - k) cos w)) (w = omega / f_s) over omega. The minima
    of a_n come this late out of the filter."""
    k = steady_gain(q, r)
    w = omega / sample_rate
    c = 1.0 - k
    return math.atan2(c * math.sin(w), 1.0 - c * math.cos(w)) / omega


def swing_tuning(t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                 sample_rate: float) -> SwingTuning | None:
    """The swing's frequency and the coarse filter's residual, from the spectra of
    SPECTRUM_SPAN seconds of ``t, a_t, a_n`` (non-finite samples left out; the first, or
    in a longer recording those from where a_t varies most); None where the samples are too
    few or show no swing in SWING_BAND.

    The samples are put on a grid at ``sample_rate`` (linear interpolation over losses), a
    line taken out and a Hann window applied. The swing's frequency f maximises the share of
    a_t's power at f plus the share of a_n's at 2 f (eq. 3: a_t follows sin(phi), a_n
    cos(phi) and phi'^2), so a sensor at the centre of oscillation (a_t nearly flat) or a
    channel of noise alone still tells it. The residual is what the first-order filter of
    :func:`coarse_config` passes of the spectrum above 5 f (noise and vibration) and of the
    noise floor below it, for a_n.
    """
    ok = np.isfinite(t) & np.isfinite(a_t) & np.isfinite(a_n)
    if not ok.all():
        t, a_t, a_n = t[ok], a_t[ok], a_n[ok]
    if len(t) < 64 or not t[-1] > t[0]:
        return None
    block = 1 << 20             # the pieces' spreads a block at a time (a long recording)
    start = liveliest_start((t[i:i + block], a_t[i:i + block]) for i in range(0, len(t), block))
    keep = (t >= start) & (t <= start + SPECTRUM_SPAN)
    t, a_t, a_n = t[keep], a_t[keep], a_n[keep]
    n = int((t[-1] - t[0]) * sample_rate) + 1
    if n < 64:
        return None
    grid = t[0] + np.arange(n) / sample_rate
    w = np.hanning(n)
    nfft = 1 << int(math.ceil(math.log2(4 * n)))       # zero-padded: the peak to 1/4 bin
    freq = np.fft.rfftfreq(nfft, 1.0 / sample_rate)
    spectra = []
    for a in (a_t, a_n):
        x = gap_filled(grid, t, _despiked(a))
        x = x - np.polyval(np.polyfit(grid - grid[0], x, 1), grid - grid[0])
        spectra.append(np.fft.rfft(x * w, nfft))
    p_t, p_n = (np.abs(x) ** 2 * (2.0 / (nfft * float(w @ w))) for x in spectra)
    # the shares from the spectra of the first differences: a_t steps at the release (by
    # g sin(phi0) r/L_eq), and a step's 1/f^2 would outweigh the swing at the lowest
    # frequencies; a difference makes it flat
    whiten = (2.0 * np.sin(math.pi * freq / sample_rate)) ** 2
    lo, hi = SWING_BAND[0], min(SWING_BAND[1], 0.2 * sample_rate)
    band = (freq >= lo) & (freq <= hi)
    band2 = (freq >= 2 * lo) & (freq <= 2 * hi)
    if band.sum() < 3:
        return None
    f = freq[band]
    d_t, d_n = p_t * whiten, p_n * whiten
    share_t = d_t[band] / max(float(d_t[band].sum()), 1e-300)
    share_n = np.interp(2.0 * f, freq, d_n) / max(float(d_n[band2].sum()), 1e-300)
    score = share_t + share_n
    k, clear = _clear_line(score, f, freq, p_t, p_n)
    if score[k] <= 0.0:
        return None
    f_swing = float(f[k])
    above = freq >= 5.0 * f_swing
    floor = float(np.median(p_n[above])) if above.any() else 0.0
    line = (freq >= 1.5 * f_swing) & (freq <= 2.5 * f_swing)
    swing_n = 2.0 * math.sqrt(2.0 * float(p_n[line].sum()))   # a_n's swing, peak to peak
    best = None
    for per_swing in CUTOFFS_PER_SWING:
        cutoff = min(CUTOFF_MAX, max(CUTOFF_MIN, _grid(per_swing * f_swing)))
        h2 = smoother_response(freq, cutoff, sample_rate)
        residual = math.sqrt(max(float(h2[above] @ p_n[above]) + floor * float(h2[~above].sum()),
                                 0.0))
        passed = math.sqrt(float(np.interp(2.0 * f_swing, freq, h2))) * swing_n
        snr = passed / max(residual, 1e-12)
        if best is None or snr > best[0]:
            best = (snr, cutoff, residual)
        if HYSTERESIS_SIGMAS * residual <= SWING_SHARE * passed:
            best = (snr, cutoff, residual)
            break
    return SwingTuning(f_swing, best[1], best[2],
                       misalignment(freq, *spectra, f_swing, n / sample_rate, band), clear)


#: :func:`gap_filled`: an interval between samples longer than GAP_STEPS times their median
#: step is a gap; it is bridged between the means of the samples within GAP_EDGE seconds
#: before and after it.
GAP_STEPS, GAP_EDGE = 1.5, 0.05


def gap_filled(grid: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (at the increasing times ``t``) on ``grid``: linear interpolation between the
    samples, and across a gap (samples lost) a straight line between the means of the
    samples within GAP_EDGE s of either side.

    A straight line between the last sample before a gap and the first after it takes a
    vibration's two phases there for the signal: a 0.2 m/s^2 vibration at 39 Hz, 3 % of
    the samples lost in bursts of 15, put a line-like bump at 2.7 Hz into a_t's spectrum,
    whose first difference then outweighed a 0.34 Hz swing (bench_sweep --seed 2 #17: the
    swing refused, two turning points). The edges' means (over 50 ms, whatever vibration
    the sweep has, 15 Hz and faster, averages out to a fifth of itself or less) follow the
    swing, which changes little within them.
    """
    out = np.interp(grid, t, x)
    if len(t) < 3:
        return out
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > GAP_STEPS * float(np.median(dt)))
    if not len(gaps):
        return out
    c = np.concatenate([[0.0], np.cumsum(x)])

    def mean_between(lo, hi):          # the mean of x[i] for t[i] in [lo, hi]
        i, j = np.searchsorted(t, lo, "left"), np.searchsorted(t, hi, "right")
        return (c[j] - c[i]) / np.maximum(j - i, 1)

    t0, t1 = t[gaps], t[gaps + 1]
    left, right = mean_between(t0 - GAP_EDGE, t0), mean_between(t1, t1 + GAP_EDGE)
    k = np.searchsorted(t, grid, "right") - 1          # the sample at or before each point
    inside = np.isin(k, gaps) & (grid > t[np.clip(k, 0, len(t) - 1)])
    if inside.any():
        g = np.searchsorted(gaps, k[inside])
        frac = (grid[inside] - t0[g]) / (t1[g] - t0[g])
        out[inside] = left[g] + frac * (right[g] - left[g])
    return out


def line_contrast(freq: np.ndarray, power: np.ndarray, at: float) -> float:
    """``power`` at ``at`` Hz against its median from ``at``/LINE_SPAN to ``at`` LINE_SPAN:
    a line stands out of its neighbourhood, noise does not."""
    near = (freq >= at / LINE_SPAN) & (freq <= at * LINE_SPAN)
    return float(np.interp(at, freq, power)) / max(float(np.median(power[near])), 1e-300)


def _clear_line(score: np.ndarray, f: np.ndarray, freq: np.ndarray, p_t: np.ndarray,
                p_n: np.ndarray) -> tuple[int, bool]:
    """The index in ``f`` of the swing's frequency, and whether its line is clear: the best
    ``score`` among its local maxima whose a_t line at f, or a_n line at 2 f, stands
    LINE_CONTRAST times out of its neighbourhood (:func:`line_contrast`); the best score
    (not clear) where none does.

    The shares are of the spectra's first differences, which lift the noise by f^2: a slow
    swing that fades within a minute, in noise, lost to the top of the band (bench_sweep
    #70, #105, #124, #159, #181: 0.25-0.42 Hz read as 2.6-3.0 Hz, whose peaks stand 6-12
    times out of their neighbourhoods; every swing read right stands 46 times and more)."""
    peaks = np.flatnonzero((score >= np.r_[-np.inf, score[:-1]])
                           & (score >= np.r_[score[1:], -np.inf]))
    for k in peaks[np.argsort(score[peaks])[::-1]]:
        fk = float(f[k])
        if max(line_contrast(freq, p_t, fk), line_contrast(freq, p_n, 2.0 * fk)) \
                >= LINE_CONTRAST:
            return int(k), True
    return int(np.argmax(score)), False


def misalignment(freq: np.ndarray, x_t: np.ndarray, x_n: np.ndarray, f_swing: float,
                 span: float, band: np.ndarray) -> float:
    """The angle (deg) the sensor's axes are turned by in the swing plane, from the spectra
    ``x_t, x_n`` of a_t and a_n (``freq``, over ``span`` s) at the swing's frequency: a_n is
    even in phi (g cos(phi) + r phi'^2, eq. 2), so it has no line at f of its own, and a
    turn by alpha (a_n' = cos(alpha) a_n - sin(alpha) a_t, as the simulator's
    ``misalignment_deg``) puts -tan(alpha) of a_t's line there. 0 where a_t's line is not
    MISALIGNMENT_SNR times its spectrum's median in ``band`` (a sensor near the centre of
    oscillation), where the turn's standard error (from a_n beside the line: noise, a
    decay's smear of a_n's mean) is above MISALIGNMENT_SE deg or half the turn, or where the
    turn is beyond MISALIGNMENT_MAX; rounded to MISALIGNMENT_STEP. Over the sweep's 200
    scenarios (``benchmarks/bench_sweep.py``, turns of up to 5 deg) it is taken in 80,
    within 0.15 deg RMS of the simulated turn (0.5 deg the worst), else 0."""
    line = np.abs(freq - f_swing) <= 2.0 / span        # the Hann window's main lobe
    p_line = float(np.sum(np.abs(x_t[line]) ** 2))
    floor = float(np.median(np.abs(x_t[band]) ** 2))
    if not p_line > MISALIGNMENT_SNR * floor * int(line.sum()):
        return 0.0
    beta = float(np.real(np.vdot(x_t[line], x_n[line]))) / p_line
    # its standard error from a_n beside the line (noise, a decay's smear of a_n's mean),
    # which lies under the line as well
    near = (np.abs(freq - f_swing) > 2.0 / span) & (np.abs(freq - f_swing) <= 6.0 / span)
    se = math.sqrt(float(np.mean(np.abs(x_n[near]) ** 2)) * int(line.sum()) / p_line)
    if not (se <= math.radians(MISALIGNMENT_SE) and abs(beta) > 2.0 * se):
        return 0.0
    alpha = -math.degrees(math.atan(beta))
    if abs(alpha) > MISALIGNMENT_MAX:
        return 0.0
    return MISALIGNMENT_STEP * round(alpha / MISALIGNMENT_STEP)


def smoother_response(freq: np.ndarray, cutoff: float, sample_rate: float) -> np.ndarray:
    """|H(f)|^2 of the coarse Kalman filter's steady recursion x += k (z - x) at ``freq``
    (Hz): k^2 / (1 + (1 - k)^2 - 2 (1 - k) cos(2 pi f / f_s))."""
    gain = smoother_gain(cutoff, sample_rate)
    c = 1.0 - gain
    return gain ** 2 / (1.0 + c * c - 2.0 * c * np.cos(2.0 * math.pi * freq / sample_rate))


def _liveliest_start(t: np.ndarray, a_t: np.ndarray) -> float:
    """Where the SPECTRUM_SPAN seconds of the spectrum start: the recording's start, or, in
    a longer one, the start of the tenth of that span in which a_t varies most (its
    interquartile range): a log that rests for minutes before the release, or after a stop,
    still has its swing in the spectrum."""
    return liveliest_start([(t, a_t)])


def liveliest_start(blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> float:
    """:func:`_liveliest_start` of samples ``(t, a_t)`` given block by block (the same
    number; a piece's samples are held until it ends, never the recording)."""
    piece = SPECTRUM_SPAN / 10.0
    t_first = t_last = None
    best, best_k = -1.0, 0
    k_open, open_parts = None, []           # the piece still receiving samples

    def close() -> None:
        nonlocal best, best_k
        x = np.concatenate(open_parts) if len(open_parts) > 1 else open_parts[0]
        spread = float(np.subtract(*np.percentile(x, [75, 25]))) if len(x) > 4 else 0.0
        if spread > best:                   # the first of equal ones, as argmax
            best, best_k = spread, k_open
    for t, a_t in blocks:
        if not len(t):
            continue
        if t_first is None:
            t_first = float(t[0])
        t_last = float(t[-1])
        k = np.floor((t - t_first) / piece).astype(int)
        bounds = np.flatnonzero(np.diff(k)) + 1
        for i, x in zip(np.r_[0, bounds], np.split(a_t, bounds)):
            if k_open is not None and int(k[i]) != k_open:
                close()
                open_parts = []
            k_open = int(k[i])
            open_parts.append(x)
    if t_first is None:
        raise ValueError("no samples")
    if t_last - t_first <= SPECTRUM_SPAN:
        return t_first
    close()
    return float(t_first + best_k * piece)


def swing_tuning_blocks(blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray,
                                                            np.ndarray]]],
                        sample_rate: float) -> SwingTuning | None:
    """:func:`swing_tuning` of samples read block by block: ``blocks()`` gives the blocks
    (t, a_t, a_n) from the start at each call. Two reads: where the spectrum starts, then its
    SPECTRUM_SPAN seconds, the only samples held; the same result as over the arrays."""
    def finite(block):
        t, a_t, a_n = block
        ok = np.isfinite(t) & np.isfinite(a_t) & np.isfinite(a_n)
        return (t, a_t, a_n) if ok.all() else (t[ok], a_t[ok], a_n[ok])
    try:
        start = liveliest_start((b[0], b[1]) for b in map(finite, blocks()))
    except ValueError:
        return None
    parts = []
    for t, a_t, a_n in map(finite, blocks()):
        if len(t) and t[0] > start + SPECTRUM_SPAN:
            break
        keep = (t >= start) & (t <= start + SPECTRUM_SPAN)
        if keep.any():
            parts.append((t[keep], a_t[keep], a_n[keep]))
    if not parts:
        return None
    return swing_tuning(*(np.concatenate([p[i] for p in parts]) for i in range(3)),
                        sample_rate)


def _despiked(x: np.ndarray) -> np.ndarray:
    """``x`` with each sample far off the median of it and its two neighbours (more than
    SPIKE_SPREADS times the spread of those differences, by their median) replaced by that
    median: a spike of one sample (broadband, it would read as noise) is gone, and nothing
    else changes (a median of three everywhere would alias a vibration near a third of the
    sample rate to low frequencies)."""
    if len(x) < 3:
        return x
    mid = np.concatenate([x[:1], np.median(np.vstack([x[:-2], x[1:-1], x[2:]]), axis=0),
                          x[-1:]])
    dev = np.abs(x - mid)
    spread = float(np.median(dev))
    return np.where(dev > SPIKE_SPREADS * max(spread, 1e-12), mid, x)


def coarse_config(config: AnalysisConfig, tuning: SwingTuning | None = None) -> AnalysisConfig:
    """The paper's method as the coarse pass: the same settings, but smoothed harder so a noisy
    or vibrating sensor still gives clean turning points, decimated to about COARSE_RATE
    whatever the sample rate (the paper's 10 leaves 7.7 Hz of a 77 Hz logger, a few samples
    a period of a short pendulum), and the side of each turning point told from a_t less its
    offset (``side_rule="offset"``).

    Without ``tuning`` the filter's cutoff is CUTOFF_MAX (8 Hz) and the hysteresis the
    paper's 0.05 m/s^2; with one (:func:`swing_tuning`), the cutoff is the tuning's, the
    hysteresis HYSTERESIS_SIGMAS times the residual (at least HYSTERESIS_FLOOR), and the
    stop detector's noise floor the residual, its window at least a period, and the
    samples turned back by the tuning's misalignment.
    """
    cutoff = CUTOFF_MAX if tuning is None else tuning.cutoff
    q = process_variance(cutoff, config.sample_rate)
    decimation = max(1, int(round(config.sample_rate / COARSE_RATE)))
    out = replace(config, method="paper",
                  kalman=KalmanConfig(q_t=q, q_n=q, r_t=COARSE_R, r_n=COARSE_R),
                  side_rule="offset", decimation=decimation)
    if tuning is None:
        return out
    res = tuning.residual
    return replace(out, misalignment_deg=tuning.misalignment_deg,
                   hysteresis_min=_grid(max(HYSTERESIS_FLOOR, HYSTERESIS_SIGMAS * res)),
                   stop_noise_min=_grid(max(out.stop_noise_min, res)),
                   stop_window_min=max(out.stop_window_min, _grid(1.0 / tuning.frequency)))


#: :func:`periods_agree`: the coarse pass's median period and the spectrum's agree within
#: this factor (a swing of 85 deg is 1.16 times slower than a small one; a turning point
#: missed every other half swing makes a period twice too long).
PERIOD_AGREE = 1.5
#: :func:`tangential_turns`: a_t is averaged over bins of a period / TURN_BINS, smoothed
#: over half a period (a Hann window of TURN_BINS / 2 bins), its offset the mean over a
#: period, and an extreme between two of its zero crossings is a turning point where it
#: stands TURN_SIGMAS times the noise left out of it.
TURN_BINS, TURN_SIGMAS = 40, 4.0
#: ... and those turning points are taken where there are at least TURN_MIN of them, each
#: 0.35-0.65 of a period after the one before.
TURN_MIN = 4


def periods_agree(coarse, frequency: float) -> bool:
    """Whether the coarse result's periods (``coarse.periods``, the median) agree with the
    swing's ``frequency`` (Hz) from the spectrum (:func:`swing_tuning`) to PERIOD_AGREE;
    False without a period."""
    if not coarse.periods:
        return False
    ratio = float(np.median([p.period for p in coarse.periods])) * frequency
    return 1.0 / PERIOD_AGREE <= ratio <= PERIOD_AGREE


def without_rest(config: AnalysisConfig) -> AnalysisConfig:
    """``config`` with no rest looked for (a rest tolerance of 0: no samples are that
    still), so the pass follows a swing from the first sample: for data that start in it."""
    return replace(config, rest_tolerance=0.0)


#: :func:`release_is_a_turn`: a_t either side of the release over STEP_SPAN of a period,
#: a quadratic each, steps by STEP_SIGMAS standard errors at least at a release; a rest has
#: no trend (a quadratic through it) of more than REST_SIGMAS standard errors or half its
#: noise (at least REST_NOISE_MIN m/s^2); a "rest" of TURN_REST of a period or more is one,
#: unless the swing after it is larger than its angle allows (:func:`swing_beyond_release`).
STEP_SPAN, STEP_SIGMAS, REST_SIGMAS, REST_NOISE_MIN, TURN_REST = 0.1, 4.0, 6.0, 0.01, 0.6
#: :func:`swing_beyond_release`: the median of the first SWING_TURNS coarse amplitudes
#: after the release is more than SWING_FACTOR times the angle held and SWING_MARGIN (rad)
#: besides (a coarse amplitude from a_n's minimum reads a swing of a few degrees several
#: degrees too large under noise).
SWING_TURNS, SWING_FACTOR, SWING_MARGIN = 3, 2.0, math.radians(2.0)


def swing_beyond_release(coarse, period: float) -> bool:
    """Whether the swing after the coarse pass's release is larger than an arm let go at its
    angle can swing: an arm let go at phi0 turns at most at |phi0| (the damping only takes
    energy), so where the first turning points after it are well beyond |phi0| the "rest"
    before was none (a small swing of a long pendulum that stays within the rest's
    tolerance for most of a period: 5 deg on 4 m moves a_t by 0.4 m/s^2 and a_n by 0.09)."""
    rel = coarse.release
    if rel is None:
        return False
    amps = [abs(tp.angle) for tp in coarse.turning_points if tp.t > rel.t + 0.25 * period]
    if not amps:
        return False
    swing = float(np.median(amps[:SWING_TURNS]))
    return swing > SWING_FACTOR * abs(rel.static_angle) + SWING_MARGIN


def release_step(t: np.ndarray, a_t: np.ndarray, t_release: float,
                 span: float) -> tuple[float, float] | None:
    """The step of a_t at ``t_release`` and its standard error (m/s^2): a quadratic in time
    through the samples within ``span`` s before it, another through those after, each at
    ``t_release``. None with fewer than 5 samples on a side."""
    before = (t >= t_release - span) & (t < t_release)
    after = (t >= t_release) & (t <= t_release + span)
    ends, variances = [], []
    for sel in (before, after):
        n = int(np.count_nonzero(sel))
        if n < 5:
            return None
        x = (t[sel] - t_release) / span
        basis = np.stack([np.ones(n), x, x * x], axis=1)
        coef, res, rank, _ = np.linalg.lstsq(basis, a_t[sel], rcond=None)
        if rank < 3:
            return None
        s2 = float(res[0]) / (n - 3) if len(res) else 0.0
        ends.append(float(coef[0]))
        variances.append(s2 * float(np.linalg.inv(basis.T @ basis)[0, 0]))   # of coef[0]
    return ends[1] - ends[0], math.sqrt(variances[0] + variances[1])


def release_is_a_turn(coarse, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray,
                      period: float) -> bool:
    """Whether the coarse pass's release is a turning point of a swing the data start in.

    Held at phi0, a_t = g sin(phi0) (eq. 1); let go, the arm is still at phi0 but a_t is
    (1 - r/L_eq) g sin(phi0) (eq. 3): a_t steps at a release, and the arm held before it
    is still. A long pendulum's turning point, or a small swing's half swing, keeps a_t and
    a_n within the rest's tolerance for 0.4 s and more, and reads as a rest left: a_t does
    not step where it ends, and it is no rest (its samples move beyond their noise). A
    "rest" that short (TURN_REST) with both is taken for a turn, and a longer one with both
    where the swing after it is larger than its angle allows (:func:`swing_beyond_release`)."""
    rel = coarse.release
    if rel is None or not period > 0.0:
        return False
    short = rel.t - rel.rest_start < TURN_REST * period
    if not short and not swing_beyond_release(coarse, period):
        return False
    # the pass sees the release late (its filter, and a_t leaving the rest's tolerance): the
    # step is looked for between the rest's start and it, where a_t's means over span / 4
    # either side of a sample differ most
    span = STEP_SPAN * period
    lo, hi = np.searchsorted(t, [rel.rest_start, rel.t + 0.25 * span])
    m = max(3, int(np.searchsorted(t, t[0] + 0.25 * span)))
    if hi - lo < 2 * m + 1:
        return False
    c = np.concatenate([[0.0], np.cumsum(a_t[lo:hi])])
    k = np.arange(m, hi - lo - m)
    diff = (c[k + m] - c[k]) - (c[k] - c[k - m])
    at = lo + int(k[np.argmax(np.abs(diff))])
    step = release_step(t, a_t, float(t[at]), span)
    if step is None or abs(step[0]) > STEP_SIGMAS * step[1]:
        return False                    # a step: a release
    # the rest's trend: a quadratic through its samples (up to the step looked for; a long
    # one's, all of them), beyond what noise puts in one
    end = at if short else int(np.searchsorted(t, rel.t))
    n = end - lo
    if n < 10:
        return False
    x = (t[lo:end] - t[lo]) / max(float(t[end - 1] - t[lo]), 1e-12)
    basis = np.stack([np.ones(n), x, x * x], axis=1)
    for y in (a_t[lo:end], a_n[lo:end]):
        noise = max(robust_noise(y), REST_NOISE_MIN)
        trend = basis @ np.linalg.lstsq(basis, y, rcond=None)[0]
        if float(np.std(trend)) > max(REST_SIGMAS * noise * math.sqrt(2.0 / n), 0.5 * noise):
            return True
    return False


def tangential_extremes(t: np.ndarray, a_t: np.ndarray, frequency: float,
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The extremes of a_t about its offset, one between each two of its zero crossings:
    their times (s) and values (m/s^2, the offset taken out, the smoothing's loss at
    ``frequency`` put back).

    At a turning point a_t = g (1 - r/L_eq) sin(A) (eq. 3 with phi'' = -omega0^2 sin(phi)),
    extreme there and zero at the bottom: a_t swings with A where a_n rises only with A^2
    (g (1 - cos A)(1 + 2 r/L_eq)), and so still shows a small swing of a long pendulum
    under vibration that a_n does not. The samples are averaged over bins of 1/(TURN_BINS
    ``frequency``) (losses and jitter are no matter), smoothed over half a period (no
    delay: the window is symmetric), the mean over a period taken out (the offset, a bias
    drifting), and each extreme placed by a parabola through its bin and the two beside;
    those within TURN_SIGMAS times the noise left in the smoothed values of zero, or at a bin
    without samples, are left out."""
    empty = np.empty(0)
    if len(t) < 8 or not frequency > 0:
        return empty, empty
    w = 1.0 / (TURN_BINS * frequency)
    k = np.floor((t - t[0]) / w).astype(np.int64)
    n = int(k[-1]) + 1
    if n < 2 * TURN_BINS:
        return empty, empty
    count = np.bincount(k, minlength=n)
    have = count > 0
    tb = t[0] + (np.arange(n) + 0.5) * w
    x = np.interp(tb, tb[have], np.bincount(k, a_t, minlength=n)[have] / count[have])
    win = np.hanning(TURN_BINS // 2 + 3)[1:-1]          # an odd count: centred on its bin
    win /= win.sum()
    smooth = np.convolve(x, win, mode="same") / np.convolve(np.ones(n), win, mode="same")
    # the mean over a period about each bin: the means of the TURN_BINS bins from half of
    # them before it and from one later, averaged (at the record's ends, what there is)
    c = np.concatenate([[0.0], np.cumsum(smooth)])
    i = np.arange(n)
    offset = np.zeros(n)
    for lo in (i - TURN_BINS // 2, i - TURN_BINS // 2 + 1):
        lo = np.clip(lo, 0, n)
        hi = np.clip(lo + TURN_BINS, 0, n)
        offset += 0.5 * (c[hi] - c[lo]) / np.maximum(hi - lo, 1)
    z = smooth - offset
    # the window's response at the swing (the bins' own, sinc(1/TURN_BINS), is 0.999), and
    # the noise it leaves: what it passes of the bins' spectrum above 2.5 times the swing's
    # frequency (Parseval; a vibration the bins alias to a few Hz is cut far more than
    # white noise would be)
    gain = abs(complex(np.sum(win * np.exp(2j * np.pi * np.arange(len(win)) / TURN_BINS))))
    spectrum = np.abs(np.fft.rfft(x - x.mean()) * np.fft.rfft(win, n)) ** 2
    above = np.fft.rfftfreq(n, w) > 2.5 * frequency
    floor = TURN_SIGMAS * math.sqrt(2.0 * float(spectrum[above].sum())) / n
    edges = np.r_[0, np.flatnonzero(np.signbit(z[1:]) != np.signbit(z[:-1])) + 1, n]
    times, values = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        j = a + int(np.argmax(np.abs(z[a:b])))
        if j in (0, n - 1) or not have[j] or abs(z[j]) < floor:
            continue
        y0, y1, y2 = z[j - 1], z[j], z[j + 1]
        curve = y0 - 2.0 * y1 + y2
        shift = 0.5 * (y0 - y2) / curve if curve else 0.0
        times.append(tb[j] + max(-1.0, min(1.0, shift)) * w)
        values.append(y1 / gain)
    return np.array(times), np.array(values)


def tangential_turns(t: np.ndarray, a_t: np.ndarray, frequency: float, coarse):
    """The coarse result ``coarse`` with its turning points and periods taken from a_t's
    extremes (:func:`tangential_extremes`) instead of a_n's minima, or None where a_t does
    not tell them.

    For a coarse pass whose periods disagree with the spectrum's ``frequency``
    (:func:`periods_agree`): a_n's swing lost in vibration (a long pendulum's small swing:
    bench_sweep --seed 3 #172, 6 deg of 3.9 m under 0.28 m/s^2 at 35 Hz, a_n rising 0.11
    m/s^2, read as one period of 15.9 s for 3.97). The side and the scale of the angle come
    from the release where the coarse pass saw one, with an extreme within a period and a
    quarter after it: the arm let go at the static angle phi0 (eq. 1, gravity alone) turns
    k half swings later on the side (-1)^k phi0, by about as much, so sin(A) = |a_t|
    sin(|phi0|) / |a_t there| (the largest of those extremes: the first, unless a_t's step
    at the release moved it, 0.2 period after the release; k counted for a release seen up
    to 3/8 of a period late); else from the coarse turning points within a tenth of a
    period of an extreme (the median of sin(A)/a_t there, the larger angles deciding the
    side); else from a radius given, a_t = g (1 - r/L_eq) sin(A) (eq. 3, L_eq = g / (2 pi
    f)^2; not within 5 % of the centre of oscillation, where a_t tells no side). Taken
    where the longest run of them after the release, each 0.35-0.65 of a period after the
    one before and on the other side, has TURN_MIN and more; the times are put as late as
    the coarse filter would give them (:func:`smoother_delay`), which the fit's start takes
    out again."""
    times, values = tangential_extremes(t, a_t, frequency)
    period = 1.0 / frequency
    if coarse.release is not None:
        keep = times > coarse.release.t + 0.25 * period
        times, values = times[keep], values[keep]
    if len(times) < TURN_MIN:
        return None
    scale = None                                    # sin(angle) / a_t, signed
    if coarse.release is not None and abs(coarse.release.static_angle) > math.radians(1.0):
        # the largest of the extremes within a period and a quarter of the release (the
        # first is the largest, but where a_t's step at the release falls within the
        # smoothing, its extreme is moved and dropped), the k-th half swing after it; the
        # coarse pass sees the release late (its filter's delay; a quarter of a period
        # under 0.5 m/s^2 of vibration), by up to 3/8 of a period here
        near = np.flatnonzero(times - coarse.release.t < 1.25 * period)
        if len(near):
            j = near[int(np.argmax(np.abs(values[near])))]
            k = max(1, math.ceil(2.0 * (times[j] - coarse.release.t) / period - 0.25))
            scale = (-1.0) ** k * math.sin(coarse.release.static_angle) / values[j]
    if scale is None:
        ratios, weights = [], []
        for tp in coarse.turning_points:
            j = int(np.argmin(np.abs(times - tp.t)))
            if abs(times[j] - tp.t) < 0.1 * period:
                ratios.append(math.sin(abs(tp.angle)) / abs(values[j]))
                weights.append(math.copysign(abs(tp.angle), tp.angle * values[j]))
        if ratios:
            scale = math.copysign(float(np.median(ratios)), sum(weights))
    if scale is None and coarse.config.radius is not None:
        # a_t = g (1 - r/L_eq) sin(A) at a turning point (eq. 3), L_eq from the frequency:
        # the radius given sets the scale, and the side is the sign of (1 - r/L_eq) a_t
        ratio = coarse.config.radius * (2.0 * math.pi * frequency) ** 2 / coarse.config.g
        if abs(1.0 - ratio) > 0.05:
            scale = 1.0 / (coarse.config.g * (1.0 - ratio))
    if scale is None:
        return None
    # the longest run of alternating extremes half a period apart (the first of equal
    # ones): a bump of the smoothing at the release, a misplaced turn, end the others
    step = np.diff(times) / period
    ok = np.r_[False, (step > 0.35) & (step < 0.65) & (values[1:] * values[:-1] < 0), False]
    edges = np.flatnonzero(np.diff(ok.astype(np.int8)))      # starts and ends of the runs
    if not len(edges):
        return None
    starts, ends = edges[::2], edges[1::2]
    r = int(np.argmax(ends - starts))
    times, values = times[starts[r]:ends[r] + 1], values[starts[r]:ends[r] + 1]
    if len(times) < TURN_MIN:
        return None
    lag = smoother_delay(coarse.config.kalman.q_n, coarse.config.kalman.r_n,
                         coarse.config.sample_rate, 4.0 * math.pi * frequency)
    angles = np.arcsin(np.clip(values * scale, -1.0, 1.0))
    tps = [TurningPoint(float(ti + lag), float(ai)) for ti, ai in zip(times, angles)]
    periods = Identifier(damping="paper")           # eq. 4 and 5, as the coarse pass's
    for tp in tps:
        periods.add(tp)
    return replace(coarse, turning_points=tps, periods=periods.periods)
