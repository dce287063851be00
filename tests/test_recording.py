"""core.recording.SampleStore (samples kept in memory or on disk) and core.result.Course's
release (rows a live run wrote and let go)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from pendulum_id.core import recording
from pendulum_id.core.recording import SPILL_ROWS, SampleStore
from pendulum_id.core.result import Course


def _blocks(seed: int, n_blocks: int, rate: float = 500.0):
    """Random blocks of 1-50 samples at ``rate``, one after the other in time."""
    rng = np.random.default_rng(seed)
    t0, out = 0.0, []
    for _ in range(n_blocks):
        k = int(rng.integers(1, 51))
        t = t0 + np.arange(k) / rate
        t0 = float(t[-1]) + 1.0 / rate
        out.append((t, rng.normal(0, 3, k), rng.normal(9.8, 1, k)))
    return out


@pytest.mark.parametrize("memory_seconds", [None, 0.0, 0.5, 3.0])
def test_store_gives_back_every_sample_bit_for_bit(memory_seconds):
    blocks = _blocks(1, 400)
    store = SampleStore(memory_seconds)
    for b in blocks:
        store.append(*b)
    assert store.block_count == 400
    assert len(store) == sum(len(b[0]) for b in blocks)
    t, a_t, a_n = store.arrays()
    for got, k in zip((t, a_t, a_n), range(3)):
        assert_array_equal(got, np.concatenate([b[k] for b in blocks]))
    assert store.block_count == 1
    assert store.arrays()[0] is t           # joined once, kept so


def test_store_holds_the_last_seconds_in_memory_and_the_rest_on_disk():
    rate, seconds = 500.0, 2.0
    blocks = _blocks(2, 2000, rate)
    store = SampleStore(memory_seconds=seconds)
    for i, b in enumerate(blocks):
        store.append(*b)
        held = store.blocks(0)
        # what is in memory: the newest block, those ending within the last 2 s, and at
        # most SPILL_ROWS older ones waiting to be written together
        assert held[-1][0] is b[0]
        assert sum(len(x[0]) for x in held) <= seconds * rate + 50 + SPILL_ROWS
        assert store.blocks(i) == [store.blocks(0)[-1]]     # the new one, as it came
    assert store._spilled > 0.9 * len(store)
    assert_array_equal(store.arrays()[1], np.concatenate([b[1] for b in blocks]))


def test_store_with_room_reserved_writes_into_one_array_per_axis():
    blocks = _blocks(3, 50)
    n = sum(len(b[0]) for b in blocks)
    store = SampleStore(memory_seconds=0.0)     # no disk when the length is known
    store.reserve(n)
    views = [store.append(*b) for b in blocks]
    assert views[3][0].base is views[7][0].base
    assert store._spilled == 0
    t, _, a_n = store.arrays()
    assert_array_equal(a_n, np.concatenate([b[2] for b in blocks]))
    # more than reserved: the rest is joined at the end
    store = SampleStore()
    store.reserve(n - 5)
    for b in blocks:
        store.append(*b)
    assert_array_equal(store.arrays()[0], np.concatenate([b[0] for b in blocks]))


class _FullDisk:
    """A temporary file on a disk that fills up after ``room`` bytes."""

    def __init__(self, room: int) -> None:
        self.room, self.data = room, bytearray()

    def write(self, b) -> int:
        if len(self.data) + len(b) > self.room:
            self.data += bytes(b)[:self.room - len(self.data)]      # a partial write
            raise OSError(28, "No space left on device")
        self.data += bytes(b)
        return len(b)

    def truncate(self, n: int) -> None:
        del self.data[n:]

    def seek(self, pos: int, whence: int = 0) -> int:
        self.pos = pos if whence == 0 else len(self.data)
        return self.pos

    def readinto(self, view) -> int:
        k = min(len(view), len(self.data) - self.pos)
        view[:k] = self.data[self.pos:self.pos + k]
        self.pos += k
        return k

    def close(self) -> None:
        pass


def test_a_full_disk_keeps_the_samples_in_memory(monkeypatch):
    disk = _FullDisk(room=3 * SPILL_ROWS * 24 + 100)
    monkeypatch.setattr(recording.tempfile, "TemporaryFile", lambda **kw: disk)
    blocks = _blocks(4, 3000)
    store = SampleStore(memory_seconds=1.0)
    for b in blocks:
        store.append(*b)
    assert store.disk_error == "OSError: [Errno 28] No space left on device"
    assert store.memory_seconds is None and len(disk.data) == store._spilled * 24 > 0
    for got, k in zip(store.arrays(), range(3)):
        assert_array_equal(got, np.concatenate([b[k] for b in blocks]))


def test_empty_store():
    t, a_t, a_n = SampleStore(memory_seconds=1.0).arrays()
    assert len(t) == len(a_t) == len(a_n) == 0


def _rows(start: int, n: int) -> np.ndarray:
    r = np.zeros((n, 5))
    r[:, 0] = np.arange(start, start + n)
    return r


def test_course_release_keeps_the_count_and_the_rows_after():
    c = Course()
    c.extend(Course.from_rows(_rows(0, 10)))
    c.release(4)
    c.extend(Course.from_rows(_rows(10, 5)))
    assert len(c) == 15
    assert_array_equal(c.since(4)[:, 0], np.arange(4, 15))
    assert_array_equal(c.since(12)[:, 0], [12, 13, 14])
    c.release(15)
    assert len(c) == 15 and len(c.since(15)) == 0
    c.extend(Course.from_rows(_rows(15, 3)))
    assert_array_equal(c.since(15)[:, 0], [15, 16, 17])
    with pytest.raises(RuntimeError, match="first 15 rows of this course were released"):
        c.rows
    with pytest.raises(ValueError, match="row 3 of this course was released"):
        c.since(3)
    with pytest.raises(ValueError, match="cannot release the rows before row 30"):
        c.release(30)
