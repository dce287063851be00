"""Find the free-swing segments of a recording.

A recording may hold several runs (phyphox START/PAUSE), a push at the start, a catch with
spikes at the end and handling between runs. A free swing is a run of half cycles whose
extrema alternate in sign, are spaced by about half the dominant period, decay slowly and
smoothly (no growth: a push; no sudden drop or jump: a catch or handling), carry no spikes and
stand clear of the noise. Each run of such half cycles with at least ``min_extrema`` extrema
is a :class:`Segment`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Segment", "dominant_period", "smooth", "noise_sigma", "find_extrema",
           "find_segments"]

#: Ratio of same-side extremum magnitudes (one period apart) accepted as free decay.
RATIO_MIN, RATIO_MAX = 0.55, 1.08
#: Half-cycle spacing accepted, as a fraction of the half period.
SPACING_TOL = 0.2
#: The swing must stand this far above the noise (sigmas) and above this fraction of the
#: segment's largest extremum.
NOISE_FACTOR, MIN_FRACTION = 8.0, 0.3


@dataclass
class Segment:
    """A free swing: sample range [start, stop), its extrema (indices into the recording)."""

    start: int
    stop: int
    t_start: float
    t_end: float
    extrema: np.ndarray
    end_reason: str = ""
    start_reason: str = ""
    info: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Time from the segment's first to its last sample (s)."""
        return self.t_end - self.t_start

    def to_dict(self) -> dict:
        """The segment as plain data (the JSON ``segments``)."""
        return {"t_start": self.t_start, "t_end": self.t_end, "extrema": int(len(self.extrema)),
                "start_reason": self.start_reason, "end_reason": self.end_reason}


def dominant_period(t: np.ndarray, s: np.ndarray, fmin: float = 0.1,
                    fmax: float = 5.0) -> float:
    """Period (s) of the FFT peak of ``s`` between fmin and fmax (uniform resampling).

    Over the longest stretch without a gap of more than 10 sample intervals: the work
    follows the samples, not the time a clock jump spans.
    """
    dt = float(np.median(np.diff(t)))
    if t[-1] - t[0] > 2.0 * dt * len(t):
        cut = np.flatnonzero(np.diff(t) > 10.0 * dt)
        bounds = np.concatenate([[0], cut + 1, [len(t)]])
        k = int(np.argmax(np.diff(bounds)))
        t, s = t[bounds[k]:bounds[k + 1]], s[bounds[k]:bounds[k + 1]]
    tu = np.arange(t[0], t[-1], dt)
    su = np.interp(tu, t, s)
    su = (su - su.mean()) * np.hanning(len(su))
    n = 1 << int(np.ceil(np.log2(len(su) * 4)))
    spec = np.abs(np.fft.rfft(su, n))
    f = np.fft.rfftfreq(n, dt)
    band = (f >= fmin) & (f <= fmax)
    k = int(np.flatnonzero(band)[np.argmax(spec[band])])
    if 0 < k < len(spec) - 1:
        a, b, c = np.log(spec[k - 1:k + 2] + 1e-300)
        k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return 1.0 / (k * (f[1] - f[0]))


def smooth(s: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples (odd), edges shrink."""
    width = max(1, int(width) | 1)
    if width == 1:
        return np.asarray(s, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(s)])
    n, h = len(s), width // 2
    lo = np.clip(np.arange(n) - h, 0, n)
    hi = np.clip(np.arange(n) + h + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def noise_sigma(s: np.ndarray, sm: np.ndarray) -> float:
    """Robust standard deviation of the sample noise (MAD of s - smooth(s))."""
    r = s - sm
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) or 1e-12


def find_extrema(sm: np.ndarray, spacing: int) -> np.ndarray:
    """Indices of alternating-sign extrema of ``sm`` at least ``spacing`` samples apart."""
    # scipy.signal takes 0.6 s to import: only gravity-free and gyroscope data pay for it
    from scipy.signal import find_peaks
    hi, _ = find_peaks(sm, distance=spacing)
    lo, _ = find_peaks(-sm, distance=spacing)
    idx = np.sort(np.concatenate([hi[sm[hi] > 0], lo[sm[lo] < 0]]))
    out: list[int] = []
    for i in idx:
        if out and np.sign(sm[i]) == np.sign(sm[out[-1]]):
            if abs(sm[i]) > abs(sm[out[-1]]):
                out[-1] = i
        else:
            out.append(int(i))
    return np.asarray(out, dtype=int)


def find_segments(t: np.ndarray, s: np.ndarray, *, period: float | None = None,
                  boundaries: list[float] | None = None, off_axis: np.ndarray | None = None,
                  min_extrema: int = 7) -> tuple[list[Segment], dict]:
    """The free-swing segments of signal ``s`` (tangential acceleration or angular rate).

    Parameters
    ----------
    t, s : ndarray
        Times (s) and the swing signal.
    period : float, optional
        The swing period; None takes the FFT peak.
    boundaries : list of float, optional
        Times where the record is discontinuous (phyphox pauses); no segment spans one.
    off_axis : ndarray, optional
        Magnitude of the motion not in ``s`` (e.g. the other gyroscope axes): half cycles
        where it is large compared with the swing are handling, not free swing.
    min_extrema : int
        Fewest extrema in a segment (7 = 3 periods).

    Returns
    -------
    segments, info
        ``info`` holds ``period_s`` (the dominant period used), ``noise`` (sigma).
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float)
    T = period or dominant_period(t, s)
    dt = float(np.median(np.diff(t)))
    sm = smooth(s, round(T / 12 / dt))
    sigma = noise_sigma(s, sm)
    sigma_sm = sigma / np.sqrt(max(1, round(T / 12 / dt)))
    ext = find_extrema(sm, max(1, int(0.3 * T / dt)))
    info = {"period_s": T, "noise": sigma, "extrema": int(len(ext))}
    if len(ext) < 2:
        return [], info
    bounds = np.asarray(sorted(boundaries or []), dtype=float)
    amp = np.abs(sm[ext])
    # raw excursion in each half cycle around an extremum (spikes, catch)
    ok_link = np.ones(len(ext) - 1, dtype=bool)
    reason = [""] * (len(ext) - 1)
    for k in range(len(ext) - 1):
        i, j = ext[k], ext[k + 1]
        gap = t[j] - t[i]
        ratio = amp[k + 1] / amp[k - 1] if k >= 1 else 1.0     # same side: one period
        raw = np.max(np.abs(s[i:j + 1]))
        if abs(gap / (T / 2) - 1) > SPACING_TOL:
            ok_link[k], reason[k] = False, "irregular spacing"
        elif not RATIO_MIN <= ratio <= RATIO_MAX:
            ok_link[k], reason[k] = False, "growth (push)" if ratio > 1 else "sudden drop (catch)"
        elif raw > 1.5 * max(amp[k], amp[k + 1]) + 6 * sigma:
            ok_link[k], reason[k] = False, "spikes"
        elif bounds.size and np.any((bounds > t[i]) & (bounds < t[j])):
            ok_link[k], reason[k] = False, "pause boundary"
        elif min(amp[k], amp[k + 1]) < NOISE_FACTOR * max(sigma_sm, sigma / 3):
            ok_link[k], reason[k] = False, "noise"
        elif off_axis is not None and np.max(off_axis[i:j + 1]) > 0.5 * max(amp[k], amp[k + 1]):
            ok_link[k], reason[k] = False, "off-axis motion (handling)"
    segments: list[Segment] = []
    k = 0
    n = len(ok_link)
    while k < n:
        if not ok_link[k]:
            k += 1
            continue
        m = k
        while m < n and ok_link[m]:
            m += 1
        # extrema k..m; an extremum next to a broken link (push, catch, handling) is suspect:
        # drop it; trim the decayed tail below MIN_FRACTION of the largest
        first, last = (k + 1 if k > 0 else k), (m - 1 if m < n else m)
        k0, k = k, first
        if last - k + 1 < min_extrema:
            k = m + 1
            continue
        top = amp[k:last + 1].max()
        m_end = last
        while last > k and amp[last] < MIN_FRACTION * top:
            last -= 1
        if last - k + 1 >= min_extrema:
            idx = ext[k:last + 1]
            seg = Segment(int(idx[0]), int(idx[-1]) + 1, float(t[idx[0]]), float(t[idx[-1]]),
                          idx, end_reason=("decayed into the noise" if last < m_end
                                           else (reason[m] if m < n else "end of record")),
                          start_reason=(reason[k0 - 1] if k0 > 0 else "start of record"))
            segments.append(seg)
        k = m + 1
    return segments, info
