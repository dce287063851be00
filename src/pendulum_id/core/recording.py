"""The one small data object for a recording: samples, sample rate and metadata."""

from __future__ import annotations

import itertools
import math
import tempfile
from collections import deque
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from pendulum_id.core.errors import InputError


@dataclass
class Recording:
    """Tangential and normal specific force of a swinging arm, sampled in time.

    Parameters
    ----------
    t : ndarray
        Sample times (s), strictly increasing.
    a_t : ndarray
        Tangential specific force (m/s^2), positive towards increasing phi.
    a_n : ndarray
        Normal specific force (m/s^2), positive along the arm towards the pivot
        (+g at rest).
    sample_rate : float
        Nominal sample rate (Hz).
    meta : dict
        Free metadata: ``source`` (file name), ``format``, what cleaning found, ...
    """

    t: np.ndarray
    a_t: np.ndarray
    a_n: np.ndarray
    sample_rate: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.a_t = np.asarray(self.a_t, dtype=float)
        self.a_n = np.asarray(self.a_n, dtype=float)
        if not (self.t.ndim == self.a_t.ndim == self.a_n.ndim == 1):
            raise InputError("recording arrays t, a_t, a_n must be one-dimensional")
        if not (len(self.t) == len(self.a_t) == len(self.a_n)):
            raise InputError(
                f"recording arrays differ in length: t {len(self.t)}, "
                f"a_t {len(self.a_t)}, a_n {len(self.a_n)}"
            )

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

    def slice(self, start: int, stop: int) -> "Recording":
        """Samples ``start:stop`` as a new Recording sharing the metadata."""
        return Recording(self.t[start:stop], self.a_t[start:stop], self.a_n[start:stop],
                         self.sample_rate, dict(self.meta))

    def __repr__(self) -> str:
        src = self.meta.get("source", "?")
        return (f"Recording({len(self)} samples, {self.sample_rate:.3f} Hz, "
                f"{self.duration:.2f} s, source={src!r})")


class StepMedian:
    """np.median of a recording's time steps, given block by block in bounded memory: the
    distinct steps are counted (a logger's stamps take few), or, past :attr:`max_values`
    distinct ones (jittered stamps), the steps are kept."""

    max_values = 100_000

    def __init__(self) -> None:
        self._counts: dict[float, int] | None = {}
        self._kept: list[np.ndarray] = []

    def add(self, steps: np.ndarray) -> None:
        """Count the steps of one block (in any order)."""
        if self._counts is None:
            self._kept.append(np.asarray(steps, dtype=float))
            return
        values, counts = np.unique(steps, return_counts=True)
        for x, k in zip(values.tolist(), counts.tolist()):
            self._counts[x] = self._counts.get(x, 0) + k
        if len(self._counts) > self.max_values:
            self._kept = [np.repeat(np.array(list(self._counts)), list(self._counts.values()))]
            self._counts = None

    def value(self) -> float:
        """The median of every step added (nan if none), as ``np.median`` gives it."""
        if self._counts is None:
            return float(np.median(np.concatenate(self._kept)))
        if not self._counts:
            return math.nan
        values = np.array(sorted(self._counts))
        ends = np.cumsum([self._counts[x] for x in values.tolist()])
        n = int(ends[-1])
        lo = values[int(np.searchsorted(ends, (n - 1) // 2, side="right"))]
        hi = values[int(np.searchsorted(ends, n // 2, side="right"))]
        return float(np.mean(np.array([lo, hi])))


def median_step(t: np.ndarray, block: int = 1 << 20) -> float:
    """``np.median(np.diff(t))`` without the memory of the whole difference (see
    :class:`StepMedian`)."""
    m = StepMedian()
    for i in range(0, max(len(t) - 1, 0), block):
        m.add(np.diff(t[i:i + block + 1]))
    return m.value()


#: Rows read back at a time when a :class:`SampleStore` joins what it wrote to disk.
READ_BACK_ROWS = 1 << 20
#: Samples a :class:`SampleStore` writes to disk at a time (about 8 s at 500 Hz).
SPILL_ROWS = 4096


class SampleStore:
    """The samples (t, a_t, a_n) of a stream, block by block in order, for a method that
    fits them all at the end.

    All in memory by default. With ``memory_seconds``, the blocks that end more than that
    before the newest sample are written to a temporary file (deleted when the store is
    joined or collected), so a stream followed for hours holds minutes in memory;
    :meth:`arrays` reads them back. With :meth:`reserve` (a batch run that knows its
    length) the blocks go into one array per axis as they come, in memory.

    Parameters
    ----------
    memory_seconds : float, optional
        Keep the blocks of the last ``memory_seconds`` in memory (None: all of them).
    """

    def __init__(self, memory_seconds: float | None = None) -> None:
        self.memory_seconds = memory_seconds
        self._blocks: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._first = 0                 # the index of _blocks[0] among every block added
        self._file: IO[bytes] | None = None
        self._spilled = 0               # samples in the file (float64 rows t, a_t, a_n)
        self._store: tuple[np.ndarray, ...] | None = None    # reserve(): the arrays
        self._stored = 0
        #: Why the samples could not be written to disk (they stay in memory), or None.
        self.disk_error: str | None = None

    def __len__(self) -> int:
        return self._spilled + sum(len(b[0]) for b in self._blocks)

    @property
    def block_count(self) -> int:
        """How many blocks were added (one once :meth:`arrays` joined them)."""
        return self._first + len(self._blocks)

    def reserve(self, n: int) -> None:
        """Room for ``n`` samples (before the first block): the blocks are written into
        one array per axis as they come, so :meth:`arrays` joins nothing (a long
        recording's samples are then in memory once, not in thousands of blocks and again
        joined). Nothing goes to disk then."""
        if not self.block_count and n > 0:
            self._store = tuple(np.empty(int(n)) for _ in range(3))
            self._stored = 0

    def append(self, t: np.ndarray, a_t: np.ndarray, a_n: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Add one block; returns it as held (views into the reserved arrays, if any)."""
        store, at = self._store, self._stored
        if store is not None and at + len(t) <= len(store[0]):
            for out, x in zip(store, (t, a_t, a_n)):
                out[at:at + len(t)] = x
            t, a_t, a_n = (out[at:at + len(t)] for out in store)
            self._stored += len(t)
        else:
            self._store = None          # more than reserved: joined at the end
        self._blocks.append((t, a_t, a_n))
        if self.memory_seconds is not None and self._store is None and len(t):
            self._spill(float(t[-1]) - self.memory_seconds)
        return t, a_t, a_n

    def _spill(self, before: float) -> None:
        """Write the blocks that end before ``before`` (never the newest) to the file, once
        they hold :data:`SPILL_ROWS` samples, in one write. Where the disk refuses (full,
        not writable), the blocks stay in memory from then on and :attr:`disk_error` says
        why: nothing is lost."""
        blocks, k, rows = self._blocks, 0, 0
        while k < len(blocks) - 1 and (not len(blocks[k][0]) or blocks[k][0][-1] < before):
            rows += len(blocks[k][0])
            k += 1
        if rows < SPILL_ROWS:
            return
        out = np.empty((rows, 3))
        at = 0
        for b in itertools.islice(blocks, k):
            for c in range(3):
                out[at:at + len(b[0]), c] = b[c]
            at += len(b[0])
        data = memoryview(out).cast("B")
        try:
            if self._file is None:
                self._file = tempfile.TemporaryFile(prefix="pendulum-id-samples-",
                                                    buffering=0)
            done = 0
            while done < len(data):
                done += self._file.write(data[done:])
        except OSError as exc:
            self.disk_error = f"{type(exc).__name__}: {exc}"
            self.memory_seconds = None          # all in memory from now on
            if self._file is not None:          # a partial write is cut off
                try:
                    self._file.truncate(self._spilled * out.itemsize * 3)
                    self._file.seek(0, 2)
                except OSError:
                    pass
            return
        for _ in range(k):
            blocks.popleft()
        self._first += k
        self._spilled += rows

    def blocks(self, start: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The blocks from block ``start`` on that are in memory (a method following the
        stream takes each new one as it comes, before it can go to disk)."""
        blocks = self._blocks
        new = min(self.block_count - start, len(blocks))
        return [blocks[i] for i in range(len(blocks) - new, len(blocks))] if new > 0 else []

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, a_t, a_n): every sample added, joined into one block and kept so (the block
        count drops to 1; the file is read back and deleted). Each block is let go once
        copied, so the memory of the join is the samples' and one block's."""
        if self._store is not None and not self._spilled:
            self._store, store, n = None, self._store, self._stored
            self._blocks = deque([tuple(out[:n] for out in store)])
            self._first = 0
        if len(self._blocks) > 1 or self._spilled:       # not yet one block
            n = len(self)
            dtype = np.result_type(*(x for b in self._blocks for x in b)) \
                if not self._spilled else np.float64
            joined = tuple(np.empty(n, dtype=dtype) for _ in range(3))
            at = 0
            if self._file is not None:
                self._file.seek(0)
                while at < self._spilled:
                    rows = np.empty((min(READ_BACK_ROWS, self._spilled - at), 3))
                    view, got = memoryview(rows).cast("B"), 0
                    while got < len(view):
                        step = self._file.readinto(view[got:])
                        if not step:
                            raise OSError("the samples written to disk were not read back "
                                          "whole")
                        got += step
                    for k in range(3):
                        joined[k][at:at + len(rows)] = rows[:, k]
                    at += len(rows)
                self._file.close()
                self._file, self._spilled = None, 0
            blocks = self._blocks
            while blocks:
                block = blocks.popleft()
                for out, x in zip(joined, block):
                    out[at:at + len(x)] = x
                at += len(block[0])
                del block
            self._blocks = deque([joined])
            self._first = 0
        if not self._blocks:
            return np.empty(0), np.empty(0), np.empty(0)
        return self._blocks[0]

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`arrays`, and the store lets them go (it is empty after): a caller that
        then holds them alone may let them go in turn."""
        out = self.arrays()
        self._blocks, self._first, self._store = deque(), 0, None
        return out
