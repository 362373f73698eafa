"""Fixed-size row stores of a run: the chart window (:class:`RingBuffer`) and the whole run at
bounded size (:class:`DecimatedHistory`). Neither locks: the one thread that owns a
:class:`~app.runtime.track.Track` writes them, and readers copy under that owner's lock.
"""

from __future__ import annotations

import numpy as np

from handeye_core.trace import COLUMNS, IMAGE_COLUMNS, with_lost_column

HISTORY_ROWS = 2048  # full-run history: at most this many rows (decimated by a power of two)


def _fit(rows, data: np.ndarray) -> np.ndarray:
    """Rows as wide as a buffer's data: projection rows get image mode's lost column (0)."""
    rows = np.asarray(rows, dtype=float)
    return with_lost_column(rows) if rows.shape[-1] < data.shape[1] else rows


class RingBuffer:
    """The last ``capacity`` trace rows, in a preallocated (capacity, columns) float array.

    It holds image mode's lost column (IMAGE_COLUMNS) too; rows come out as wide as the rows
    last put in (18 for a projection run, 19 for an image-mode run: trace.with_lost_column).
    """

    def __init__(self, capacity: int, columns: int = len(IMAGE_COLUMNS)):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1 (got {capacity})")
        self.capacity = capacity
        self.data = np.zeros((capacity, columns))
        self.width = len(COLUMNS)  # the width of the rows put in
        self.count = 0  # rows ever appended since the last clear

    def clear(self) -> None:
        self.count = 0

    def append(self, row: tuple[float, ...]) -> None:
        self.width = len(row)
        self.data[self.count % self.capacity] = _fit(row, self.data)
        self.count += 1

    def extend(self, rows: np.ndarray) -> None:
        """Append the rows (n, columns) in order."""
        self.width = rows.shape[1]
        rows = _fit(rows, self.data)
        n = len(rows)
        if n >= self.capacity:
            rows = rows[n - self.capacity:]
            start = (self.count + n - self.capacity) % self.capacity
        else:
            start = self.count % self.capacity
        k = len(rows)
        first = min(k, self.capacity - start)
        self.data[start:start + first] = rows[:first]
        self.data[:k - first] = rows[first:]
        self.count += n

    def __len__(self) -> int:
        return min(self.count, self.capacity)

    def latest(self, n: int | None = None, max_rows: int | None = None) -> np.ndarray:
        """The last ``n`` rows (all kept ones by default) in time order, as a copy.

        With ``max_rows``, keep only rows whose absolute index is a multiple of a power-of-two
        stride, so at most about ``max_rows`` remain and the picked samples do not shift from one
        call to the next (a plot decimated this way does not flicker).
        """
        kept = len(self)
        n = kept if n is None else max(0, min(n, kept))
        if n == 0:
            return self.data[:0, :self.width].copy()
        first = self.count - n  # absolute index of the oldest wanted row
        stride = 1
        if max_rows is not None and max_rows > 0:
            while n / stride > max_rows:
                stride *= 2
        start = -(-first // stride) * stride  # first multiple of stride >= first
        idx = np.arange(start, self.count, stride)
        if idx.size == 0 or idx[-1] != self.count - 1:
            idx = np.append(idx, self.count - 1)  # always end on the newest row
        return self.data[idx % self.capacity, :self.width]


class DecimatedHistory:
    """The whole run at bounded size: the rows whose frame index is a multiple of ``stride``.

    ``stride`` starts at 1 and doubles (dropping every other kept row) whenever ``max_rows`` rows
    are kept, so a run of any length keeps between max_rows / 2 and max_rows rows, and two runs of
    the same frames keep the same frames (a pinned run and its re-run compare sample for sample).
    """

    def __init__(self, max_rows: int = HISTORY_ROWS, columns: int = len(IMAGE_COLUMNS)):
        if max_rows < 2 or max_rows % 2:
            raise ValueError(f"max_rows must be even and >= 2 (got {max_rows})")
        self.max_rows = max_rows
        self.data = np.zeros((max_rows, columns))
        self.width = len(COLUMNS)  # the width of the rows offered (see RingBuffer)
        self.clear()

    def clear(self) -> None:
        self.n = 0  # rows kept
        self.frames = 0  # rows offered since the last clear (the next row's frame index)
        self.stride = 1

    def append(self, row: tuple[float, ...]) -> None:
        self.width = len(row)
        row = _fit(row, self.data)
        if self.frames % self.stride == 0:
            if self.n == self.max_rows:  # keep every other row, take half as many from now on
                half = self.max_rows // 2
                self.data[:half] = self.data[0:self.max_rows:2]
                self.n = half
                self.stride *= 2
            if self.frames % self.stride == 0:
                self.data[self.n] = row
                self.n += 1
        self.frames += 1

    def extend(self, rows: np.ndarray) -> None:
        """Offer the rows (n, columns) of a chunk of frames, in order (same result as appending
        them one by one)."""
        rows = np.asarray(rows)
        self.width = rows.shape[1]
        rows = _fit(rows, self.data)
        first = 0
        while first < len(rows):
            if self.n == self.max_rows:
                half = self.max_rows // 2
                self.data[:half] = self.data[0:self.max_rows:2]
                self.n = half
                self.stride *= 2
            # The next kept frame at or after this one, and how many fit before the next halving.
            skip = (-self.frames) % self.stride
            if first + skip >= len(rows):
                self.frames += len(rows) - first
                return
            take = rows[first + skip::self.stride][:self.max_rows - self.n]
            self.data[self.n:self.n + len(take)] = take
            self.n += len(take)
            used = skip + (len(take) - 1) * self.stride + 1
            self.frames += used
            first += used

    def rows(self) -> np.ndarray:
        """The kept rows in time order, as a copy."""
        return self.data[:self.n, :self.width].copy()
