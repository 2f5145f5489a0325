"""Rows grouped by a key with one sort (`rows_by_key`), where a scan of every row per
key would grow with keys x rows (the 30 x 30 grid: 54,723 faces x 600,000 elements)."""
from __future__ import annotations

from typing import Iterator

import numpy as np


def rows_by_key(keys) -> Iterator[tuple[int, np.ndarray]]:
    """(key, the rows holding it, ascending) for every distinct key, keys ascending: what
    ``for k in np.unique(keys): np.flatnonzero(keys == k)`` gives."""
    keys = np.asarray(keys)
    if not len(keys):
        return
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    ends = np.r_[starts[1:], len(order)]
    for s0, s1 in zip(starts.tolist(), ends.tolist()):
        yield ordered[s0].item(), order[s0:s1]
