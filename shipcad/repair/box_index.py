"""Which of many axis-aligned boxes meet a query box, without testing all of them.

The repair asks, for every plate (or web, corner, cut), which points, plates or
segments lie near it. Testing all of them each time makes a step grow with the square
of the model; a uniform grid of cells over the boxes answers from the few cells the
query box covers. The answer is exactly the all-pairs test's (`lo <= other_hi` and
`other_lo <= hi` on every axis), indices ascending, so callers keep their order.
"""
from __future__ import annotations

import math

import numpy as np

MAX_CELLS_PER_AXIS = 256
CELLS_PER_BOX_TEST = 16
"""A cell looked up costs about what this many boxes tested together do."""
_ALL_PASSED = np.frombuffer(b"\x01" * 8, dtype=np.uint64)[0]


class BoxIndex:
    """`BoxIndex(lows, highs)`: boxes i from lows[i] to highs[i] ((n, 3) arrays; a point is
    a box with lows == highs). `near(lo, hi)`: the indices of the boxes meeting lo..hi."""

    def __init__(self, lows: np.ndarray, highs: np.ndarray):
        self.lows = np.asarray(lows, dtype=float).reshape(-1, 3)
        self.highs = np.asarray(highs, dtype=float).reshape(-1, 3)
        self._cells: dict[tuple[int, int, int], list[int]] = {}
        self._ends: tuple = ()
        # a box meets lo..hi where highs >= lo and -lows >= -hi on every axis (negating is
        # exact): the six tests, and two that always pass, as one row of 8 bytes to compare
        self._rows = np.concatenate([self.highs, -self.lows, np.full((len(self.lows), 2), np.inf)], axis=1)
        if len(self.lows) == 0:
            self.origin, self.side, self.counts = np.zeros(3), np.ones(3), np.ones(3, dtype=np.int64)
            return
        self.origin = self.lows.min(axis=0)
        extent = self.highs.max(axis=0) - self.origin
        typical = float(np.median((self.highs - self.lows).max(axis=1)))
        side = max(typical, float(extent.max()) / MAX_CELLS_PER_AXIS, 1e-9)
        self.counts = np.maximum(1, np.minimum(MAX_CELLS_PER_AXIS, np.ceil(extent / side).astype(np.int64)))
        self.side = np.where(extent > 0, extent / self.counts, 1.0)
        self._ends = (tuple(self.origin.tolist()), tuple((self.origin + self.side * self.counts).tolist()))
        self._sides, self._tops = tuple(self.side.tolist()), tuple((self.counts - 1).tolist())
        first, last = self._cell_range(self.lows, self.highs)
        for i in range(len(self.lows)):
            (x0, y0, z0), (x1, y1, z1) = first[i], last[i]
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    for z in range(z0, z1 + 1):
                        self._cells.setdefault((x, y, z), []).append(i)

    def _cell_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # clipped before the cast: a coordinate past int64's range stays on its side
        top = self.counts - 1
        first = np.clip(np.floor((lo - self.origin) / self.side), 0, top).astype(np.int64)
        last = np.clip(np.floor((hi - self.origin) / self.side), 0, top).astype(np.int64)
        return first, last

    def near(self, lo, hi) -> np.ndarray:
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        if not self._cells:
            return np.zeros(0, dtype=np.int64)
        if lo.shape != (3,) or hi.shape != (3,) or not self._ends:
            return self._near_arrays(lo, hi)
        # one query box: its cells worked out in Python floats, the same IEEE arithmetic
        # as the arrays' (numpy's calls on 3 numbers cost more than the cells' lookups)
        low, high = lo.tolist(), hi.tolist()
        (ox, oy, oz), (ex, ey, ez) = self._ends
        if high[0] < ox or high[1] < oy or high[2] < oz or low[0] > ex or low[1] > ey or low[2] > ez:
            return np.zeros(0, dtype=np.int64)
        try:
            (x0, y0, z0), (x1, y1, z1) = self._cells_of(low), self._cells_of(high)
        except (ValueError, OverflowError):  # not a finite box: as the arrays answer it
            return self._near_arrays(lo, hi)
        return self._in_cells(lo, hi, x0, y0, z0, x1, y1, z1)

    def _cells_of(self, xyz: list[float]) -> tuple[int, int, int]:
        """`_cell_range`'s cell of one point, in Python."""
        (ox, oy, oz), (sx, sy, sz), (tx, ty, tz) = self._ends[0], self._sides, self._tops
        return (min(max(math.floor((xyz[0] - ox) / sx), 0), tx), min(max(math.floor((xyz[1] - oy) / sy), 0), ty),
                min(max(math.floor((xyz[2] - oz) / sz), 0), tz))

    def _near_arrays(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if np.isnan(lo).any() or np.isnan(hi).any():  # every comparison with it is false
            return np.zeros(0, dtype=np.int64)
        if np.any(hi < self.origin) or np.any(lo > self.origin + self.side * self.counts):
            return np.zeros(0, dtype=np.int64)
        (x0, y0, z0), (x1, y1, z1) = self._cell_range(lo, hi)
        return self._in_cells(lo, hi, int(x0), int(y0), int(z0), int(x1), int(y1), int(z1))

    def _in_cells(self, lo, hi, x0: int, y0: int, z0: int, x1: int, y1: int, z1: int) -> np.ndarray:
        if (x1 - x0 + 1) * (y1 - y0 + 1) * (z1 - z0 + 1) * CELLS_PER_BOX_TEST > len(self.lows):
            # a query over much of the model: testing every box (in numpy) is quicker than its cells
            return np.flatnonzero(self._meets(self._rows, lo, hi))
        cells = self._cells
        if x0 == x1 and y0 == y1 and z0 == z1:
            found = cells.get((x0, y0, z0), ())
            candidates = np.array(found, dtype=np.int64)  # a cell's boxes are listed ascending
        else:
            seen: set[int] = set()
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    for z in range(z0, z1 + 1):
                        seen.update(cells.get((x, y, z), ()))
            candidates = np.fromiter(sorted(seen), dtype=np.int64, count=len(seen))
        if not len(candidates):
            return np.zeros(0, dtype=np.int64)
        return candidates[self._meets(self._rows[candidates], lo, hi)]

    @staticmethod
    def _meets(rows: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Which of `rows` (`_rows`'s) meet lo..hi: each row's 8 tests passed (a byte 1
        each) read as one integer, rather than two `np.all` along rows (a third the time)."""
        query = np.empty(8)
        query[:3], query[3:6], query[6:] = lo, -hi, -np.inf
        passed = rows >= query
        return passed.view(np.uint64).ravel() == _ALL_PASSED
