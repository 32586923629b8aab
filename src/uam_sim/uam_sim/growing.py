"""Per-flight arrays that grow together, amortised O(1) per added row.

The simulator keeps one row per flight, and flights keep being added during a run (submitted
flights, the closed-loop refills: about 15 000 in an hour at 2 000 aircraft). Growing each
array by a copy per addition (``np.append``) costs O(n) per addition and leaves a freed block
behind each time, each a little smaller than the next request. ``GrowingArrays`` keeps each
array in a buffer with spare capacity that doubles when full (O(log n) buffers over a run) and
hands out views of the first ``length`` rows. The views are ordinary arrays: in-place writes
reach the buffer; after ``append`` the caller takes the new views.

numpy in, numpy out; no ROS.
"""

import numpy as np
from numpy.typing import ArrayLike

_MIN_CAPACITY = 64


class GrowingArrays:
    """Named arrays sharing a row count, each growing along its own axis."""

    def __init__(self) -> None:
        self._buffers: dict[str, np.ndarray] = {}
        self._axes: dict[str, int] = {}
        self.length: int | None = None

    def add(self, name: str, array: ArrayLike, axis: int = 0) -> np.ndarray:
        """Take ``array`` (copied) as the rows of ``name`` along ``axis``; returns its view."""
        array = np.asarray(array)
        rows = array.shape[axis]
        if self.length is None:
            self.length = rows
        elif rows != self.length:
            raise ValueError(f'{name}: {rows} rows along axis {axis}, the store has '
                             f'{self.length}')
        shape = list(array.shape)
        shape[axis] = max(_MIN_CAPACITY, rows)
        buffer = np.empty(shape, dtype=array.dtype)
        self._put(buffer, axis, 0, array)
        self._buffers[name] = buffer
        self._axes[name] = axis
        return self.view(name)

    def view(self, name: str) -> np.ndarray:
        """The first ``length`` rows of ``name`` (a view of its buffer)."""
        axis = self._axes[name]
        index = [slice(None)] * self._buffers[name].ndim
        index[axis] = slice(0, self.length)
        return self._buffers[name][tuple(index)]

    def append(self, **rows: ArrayLike) -> dict[str, np.ndarray]:
        """Append the same number of rows to every array (each named once); returns the new
        views by name.
        """
        if set(rows) != set(self._buffers):
            raise ValueError(f'append needs rows for exactly {sorted(self._buffers)}, got '
                             f'{sorted(rows)}')
        counts = {name: np.asarray(new).shape[self._axes[name]] for name, new in rows.items()}
        if len(set(counts.values())) != 1:
            raise ValueError(f'append: row counts differ: {counts}')
        count = next(iter(counts.values()))
        start = self.length or 0
        end = start + count
        for name, new in rows.items():
            axis = self._axes[name]
            buffer = self._buffers[name]
            if end > buffer.shape[axis]:
                shape = list(buffer.shape)
                shape[axis] = max(end, 2 * buffer.shape[axis])
                grown = np.empty(shape, dtype=buffer.dtype)
                self._put(grown, axis, 0, self._rows(buffer, axis, 0, start))
                self._buffers[name] = buffer = grown
            self._put(buffer, axis, start, np.asarray(new, dtype=buffer.dtype))
        self.length = end
        return {name: self.view(name) for name in self._buffers}

    @property
    def names(self) -> list[str]:
        """The arrays' names, in the order they were added."""
        return list(self._buffers)

    def capacity(self, name: str) -> int:
        """Rows the buffer of ``name`` holds before it grows again."""
        return self._buffers[name].shape[self._axes[name]]

    @staticmethod
    def _rows(buffer: np.ndarray, axis: int, start: int, end: int) -> np.ndarray:
        index = [slice(None)] * buffer.ndim
        index[axis] = slice(start, end)
        return buffer[tuple(index)]

    @classmethod
    def _put(cls, buffer: np.ndarray, axis: int, start: int, rows: np.ndarray) -> None:
        cls._rows(buffer, axis, start, start + rows.shape[axis])[...] = rows
