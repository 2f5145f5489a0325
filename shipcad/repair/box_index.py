"""Which of many axis-aligned boxes meet a query box, without testing all of them.

The repair asks, for every plate (or web, corner, cut), which points, plates or
segments lie near it. Testing all of them each time makes a step grow with the square
of the model; a uniform grid of cells over the boxes answers from the few cells the
query box covers. The answer is exactly the all-pairs test's (`lo <= other_hi` and
`other_lo <= hi` on every axis), indices ascending, so callers keep their order.
"""
from __future__ import annotations

import numpy as np

MAX_CELLS_PER_AXIS = 256
CELLS_PER_BOX_TEST = 16
"""A cell looked up costs about what this many boxes tested together do."""


class BoxIndex:
    """`BoxIndex(lows, highs)`: boxes i from lows[i] to highs[i] ((n, 3) arrays; a point is
    a box with lows == highs). `near(lo, hi)`: the indices of the boxes meeting lo..hi."""

    def __init__(self, lows: np.ndarray, highs: np.ndarray):
        self.lows = np.asarray(lows, dtype=float).reshape(-1, 3)
        self.highs = np.asarray(highs, dtype=float).reshape(-1, 3)
        self._cells: dict[tuple[int, int, int], list[int]] = {}
        if len(self.lows) == 0:
            self.origin, self.side, self.counts = np.zeros(3), np.ones(3), np.ones(3, dtype=np.int64)
            return
        self.origin = self.lows.min(axis=0)
        extent = self.highs.max(axis=0) - self.origin
        typical = float(np.median((self.highs - self.lows).max(axis=1)))
        side = max(typical, float(extent.max()) / MAX_CELLS_PER_AXIS, 1e-9)
        self.counts = np.maximum(1, np.minimum(MAX_CELLS_PER_AXIS, np.ceil(extent / side).astype(np.int64)))
        self.side = np.where(extent > 0, extent / self.counts, 1.0)
        first, last = self._cell_range(self.lows, self.highs)
        for i in range(len(self.lows)):
            (x0, y0, z0), (x1, y1, z1) = first[i], last[i]
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    for z in range(z0, z1 + 1):
                        self._cells.setdefault((x, y, z), []).append(i)

    def _cell_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        top = self.counts - 1
        first = np.clip(np.floor((lo - self.origin) / self.side).astype(np.int64), 0, top)
        last = np.clip(np.floor((hi - self.origin) / self.side).astype(np.int64), 0, top)
        return first, last

    def near(self, lo, hi) -> np.ndarray:
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        if not self._cells or np.any(hi < self.origin) or np.any(lo > self.origin + self.side * self.counts):
            return np.zeros(0, dtype=np.int64)
        (x0, y0, z0), (x1, y1, z1) = self._cell_range(lo, hi)
        if (x1 - x0 + 1) * (y1 - y0 + 1) * (z1 - z0 + 1) * CELLS_PER_BOX_TEST > len(self.lows):
            # a query over much of the model: testing every box (in numpy) is quicker than its cells
            return np.flatnonzero(np.all(self.highs >= lo, axis=1) & np.all(self.lows <= hi, axis=1))
        found: set[int] = set()
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for z in range(z0, z1 + 1):
                    found.update(self._cells.get((x, y, z), ()))
        if not found:
            return np.zeros(0, dtype=np.int64)
        candidates = np.fromiter(sorted(found), dtype=np.int64, count=len(found))
        meets = np.all(self.highs[candidates] >= lo, axis=1) & np.all(self.lows[candidates] <= hi, axis=1)
        return candidates[meets]
