"""Time stamps as loggers write them: repeated stamps spread, stamps that go back dropped.

A logger that stamps with a resolution coarser than its sample interval (ms stamps at 1 kHz,
or jitter rounded to the resolution) repeats a stamp: the samples are in order, only their
times are unknown within the resolution. Each run of equal stamps is spread evenly up to the
next stamp (:func:`repair_time`). A stamp earlier than the latest one so far is a sample out
of order (a glitch or a resent value): it is dropped and counted; when more than
:data:`MAX_BACK_FRACTION` of the rows do that, the file is not one time-ordered recording and
reading fails, naming the first such line.
"""

from __future__ import annotations

import numpy as np

from pendulum_id.core.errors import InputError

__all__ = ["MAX_BACK_FRACTION", "repair_time"]

#: Above this fraction of rows whose stamp goes back, the file is refused.
MAX_BACK_FRACTION = 0.01


def repair_time(t: np.ndarray, name: str,
                linenos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Times that strictly increase, from stamps as written.

    Parameters
    ----------
    t : ndarray
        The stamps (s), in file order.
    name : str
        The file, for the messages.
    linenos : ndarray, optional
        The file line of each stamp (default: the row number + 2, under a header line).

    Returns
    -------
    t : ndarray
        The times of the kept samples, strictly increasing.
    keep : ndarray of bool
        Which rows are kept (False: the stamp went back).
    counts : dict
        ``repeated_stamps`` (rows whose stamp repeats the previous one) and ``out_of_order``
        (rows dropped because their stamp went back).

    Raises
    ------
    InputError
        More than :data:`MAX_BACK_FRACTION` of the rows go back in time, or every stamp is
        the same.
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    lines = np.arange(n) + 2 if linenos is None else np.asarray(linenos)
    keep = np.ones(n, bool)
    if n > 1 and np.diff(t).min() > 0:          # the common case: nothing to repair
        return t, keep, {"repeated_stamps": 0, "out_of_order": 0}
    if n > 1:
        back = t < np.maximum.accumulate(t)
        if back.any():
            i = int(np.flatnonzero(back)[0])
            if back.sum() > max(1, MAX_BACK_FRACTION * n):
                raise InputError(f"{name}:{lines[i]}: time goes back ({float(t[i])!r} after "
                                 f"{float(np.max(t[:i]))!r}) in {int(back.sum())} of {n} rows: "
                                 "not one time-ordered recording")
            keep = ~back
    tk = t[keep]
    counts = {"repeated_stamps": 0, "out_of_order": int(n - keep.sum())}
    if len(tk) > 1:
        same = np.diff(tk) == 0
        if same.all():
            raise InputError(f"{name}: every time stamp is {float(tk[0])!r}")
        if same.any():
            counts["repeated_stamps"] = int(same.sum())
            first = np.concatenate([[True], ~same])         # the first row of each stamp
            idx = np.flatnonzero(first)
            # each run spread evenly up to the next stamp; the last run at the mean step
            steps = np.diff(tk[idx]) / np.diff(idx)
            ext_idx = np.append(idx, len(tk))
            ext_val = np.append(tk[idx], tk[idx[-1]] + (len(tk) - idx[-1])
                                * float(np.median(steps)))
            tk = np.interp(np.arange(len(tk)), ext_idx, ext_val)
    return tk, keep, counts
