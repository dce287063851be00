"""The paper's scalar Kalman filter, one per axis (docs/design.md §3 step 2).

Random-walk model per channel::

    p += q;  k = p/(p + r);  x += k*(z - x);  p *= (1 - k)

The gain sequence k_n depends on q, r and p0 only, not on the data, and converges to its
steady state in a few dozen samples. The filter therefore runs the recurrence with its gain
while the gain still changes, then the steady first-order recursion ``x = k z + (1 - k) x``
(what ``scipy.signal.lfilter([k], [1, k - 1], z)`` computes, to the bit), run block-wise in
numpy (:func:`first_order_recursion`): the same numbers for any split into blocks, about
0.02 us a sample, and no import of :mod:`scipy.signal`, which costs more (0.6 s) than
filtering an hour of 500 Hz data.
"""

from __future__ import annotations

import math
from itertools import accumulate

import numpy as np

from pendulum_id.core.config import PAPER_Q_N, PAPER_Q_T, PAPER_R, KalmanConfig  # noqa: F401


def scalar_kalman(z: np.ndarray, q: float, r: float, x0: float | None = None,
                  p0: float | None = None) -> np.ndarray:
    """Reference implementation: the scalar random-walk Kalman filter over ``z``, sample by sample.

    Parameters
    ----------
    z : ndarray
        Measurements.
    q, r : float
        Process and measurement noise variances.
    x0, p0 : float, optional
        Initial state and its variance; default the first measurement and ``r``.

    Returns
    -------
    ndarray
        The filtered estimates, one per measurement.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    if len(z) == 0:
        return out
    x = float(z[0]) if x0 is None else float(x0)
    p = float(r) if p0 is None else float(p0)
    for i, zi in enumerate(z):
        p += q
        k = p / (p + r)
        x += k * (zi - x)
        p *= 1.0 - k
        out[i] = x
    return out


def steady_gain(q: float, r: float) -> float:
    """The gain k the random-walk filter converges to (``q``, ``r``: its process and
    measurement variances): the steady variance P solves P^2 + q P - q r = 0 (the recurrence
    p += q; p *= r / (p + r) at its fixed point), and k = (P + q) / (P + q + r)."""
    p = 0.5 * (-q + math.sqrt(q * q + 4.0 * q * r))
    return (p + q) / (p + q + r)


#: Samples per block of :func:`first_order_recursion` (at least), and the samples before a
#: block it starts from to meet the sequence of the block before, at least: as many as a
#: difference takes to shrink by (1 - k) a step below the last of 60 bits (WARM_BITS), so
#: the two runs meet bit for bit (64 met for the paper's gains; the coarse pass's k = 0.096
#: needs 430, and its blocks all ran sample by sample); a gain so small that this takes more
#: than WARM_MAX samples runs sample by sample.
BLOCK, WARM, WARM_BITS, WARM_MAX = 256, 64, 60, 8192


def _warm(k: float) -> int:
    """The samples a block of :func:`first_order_recursion` starts before its first."""
    if not 0.0 < k < 1.0:
        return WARM
    return max(WARM, int(math.ceil(WARM_BITS * math.log(2.0) / -math.log1p(-k))) + 8)


def first_order_recursion(z: np.ndarray, k: float, x: float) -> np.ndarray:
    """x_n = k z_n + (1 - k) x_{n-1} from x_{-1} = ``x``: the steady Kalman update.

    The numbers of the sample-by-sample recursion, bit for bit, for a long ``z`` without a
    Python step per sample: every block of :data:`BLOCK` samples (or more) runs the
    recursion at once (one numpy step per sample of a block, over all blocks), each block
    from a guess ``_warm(k)`` samples before its start. Two runs of the recursion over the
    same samples that once hold the same value hold the same values from there on; so where
    a block's run meets the block before it bit for bit within those samples, it is that
    sequence's continuation. A block that does not meet it (it never happened in the tests; the
    difference shrinks by 1 - k a step) is run again from the block before's last value.
    """
    z = np.asarray(z, dtype=float)
    n = len(z)
    warm = _warm(k)
    block = max(BLOCK, 2 * warm)
    nb = n // block
    if nb < 4 or warm > WARM_MAX or not np.isfinite(z).all():
        return _sequential(z, k, x)
    c = 1.0 - k
    kz = k * z                              # k * z_n, rounded as the recursion rounds it
    steps = np.empty((warm + block, nb))    # row j: sample b*block - warm + j of block b
    steps[warm:] = kz[:nb * block].reshape(nb, block).T
    head = (np.arange(1, nb) * block)[None, :] + np.arange(-warm, 0)[:, None]
    steps[:warm, 1:] = kz[head]
    steps[:warm, 0] = 0.0                   # block 0 starts from x exactly: 0, ..., 0, x
    steps[warm - 1, 0] = x
    y = np.empty_like(steps)
    prev = z[np.arange(nb) * block - warm - 1]     # a guess: the filter follows z
    prev[0] = 0.0
    for j in range(warm + block):
        prev = y[j] = steps[j] + c * prev
    bits = y.view(np.int64)
    for b in range(1, nb):                  # does block b meet the (exact) block before?
        if not (bits[:warm, b] == bits[block:, b - 1]).any():
            y[warm:, b] = _sequential(z[b * block:(b + 1) * block], k, float(y[-1, b - 1]))
    out = np.empty(n)
    out[:nb * block] = y[warm:].T.ravel()
    if n > nb * block:
        out[nb * block:] = _sequential(z[nb * block:], k, float(out[nb * block - 1]))
    return out


def _sequential(z: np.ndarray, k: float, x: float) -> np.ndarray:
    """The recursion one sample at a time (through :func:`itertools.accumulate`)."""
    c = 1.0 - k
    out = np.fromiter(accumulate(z.tolist(), lambda xp, zi: k * zi + c * xp, initial=x),
                      dtype=float, count=len(z) + 1)
    return out[1:]


class _Channel:
    """One axis: the recurrence while the gain converges, then a steady first-order IIR."""

    def __init__(self, q: float, r: float, p0: float | None) -> None:
        self.q, self.r = q, r
        self.p = r if p0 is None else p0
        self.x: float | None = None
        self.steady_gain: float | None = None
        self.n_recursive = 0

    def process(self, z: np.ndarray) -> np.ndarray:
        out = np.empty_like(z)
        i = 0
        if self.x is None and len(z):
            self.x = float(z[0])
        while self.steady_gain is None and i < len(z):
            p = self.p + self.q
            k = p / (p + self.r)
            p_next = p * (1.0 - k)
            self.x += k * (z[i] - self.x)
            out[i] = self.x
            i += 1
            self.n_recursive += 1
            # the gain no longer changes (or has converged to rounding): steady state
            if p_next == self.p or self.n_recursive >= 10_000:
                self.steady_gain = k
            self.p = p_next
        if i < len(z):
            out[i:] = first_order_recursion(z[i:], self.steady_gain, self.x)
            self.x = float(out[-1])
        return out


class KalmanFilter:
    """Stage: the paper's scalar Kalman filter on a_t and a_n, fed blocks.

    Examples
    --------
    >>> kf = KalmanFilter()
    >>> xt, xn = kf.process(a_t_block, a_n_block)   # doctest: +SKIP
    """

    def __init__(self, config: KalmanConfig | None = None) -> None:
        self.config = config or KalmanConfig()
        c = self.config
        self._t = _Channel(c.q_t, c.r_t, c.p0)
        self._n = _Channel(c.q_n, c.r_n, c.p0)

    def process(self, a_t: np.ndarray, a_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one block of both channels; the state carries over to the next block."""
        return (self._t.process(np.asarray(a_t, dtype=float)),
                self._n.process(np.asarray(a_n, dtype=float)))
