"""Decimation: every ``factor``-th filtered sample enters the algorithm (docs/design.md §3 step 3),
or, with ``mode="mean"``, the mean of each run of ``factor`` samples (an anti-alias filter)."""

from __future__ import annotations

import numpy as np

from pendulum_id.core.validation import check_int, check_option

MODES = ("pick", "mean")


class Decimator:
    """Stage: reduces the stream by ``factor``, across blocks.

    ``mode="pick"`` keeps samples 0, factor, 2*factor, ... (the paper). ``mode="mean"``
    replaces each run of ``factor`` consecutive samples by its mean (time included); a run
    cut by the end of a block is completed by the next block.
    """

    def __init__(self, factor: int = 10, mode: str = "pick") -> None:
        self.factor = check_int("decimation", factor)
        self.mode = check_option("decimation mode", mode, MODES)
        self._count = 0                     # samples seen so far
        self._partial = np.empty((3, 0))    # mean mode: the unfinished run

    def process(self, t: np.ndarray, xt: np.ndarray,
                xn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decimate one block; returns the decimated (t, xt, xn)."""
        n = len(t)
        if self.mode == "pick":
            first = (-self._count) % self.factor
            self._count += n
            keep = np.arange(first, n, self.factor)
            return t[keep], xt[keep], xn[keep]
        data = np.hstack([self._partial, np.vstack([t, xt, xn])])
        runs = data.shape[1] // self.factor
        cut = runs * self.factor
        self._partial = data[:, cut:]
        self._count += n
        means = data[:, :cut].reshape(3, runs, self.factor).mean(axis=2)
        return means[0], means[1], means[2]
