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


def unique_values(values) -> np.ndarray:
    """What ``np.unique(values)`` gives (the distinct values, ascending, flattened), by
    one sort. numpy 2.4's `np.unique` hashes integers, which costs 30 times a sort and
    more per element the larger the array (2.6 million int64: 580 ns per element
    against 17; 10 million: 1,100 against 18), so it grew faster than the model."""
    ordered = np.sort(np.asarray(values).ravel())
    if len(ordered) < 2:
        return ordered
    return ordered[np.r_[True, ordered[1:] != ordered[:-1]]]


def unique_rows(rows) -> np.ndarray:
    """What ``np.unique(rows, axis=0)`` gives for a 2-D array (the distinct rows in
    lexicographic order), by one lexsort: numpy sorts the rows as records otherwise,
    900 ns per row of two integers (2.6 million rows)."""
    rows = np.asarray(rows)
    if rows.ndim != 2:
        raise ValueError("unique_rows takes a 2-D array")
    if len(rows) < 2:
        return rows.copy()
    ordered = rows[np.lexsort(rows.T[::-1])]
    return ordered[np.r_[True, np.any(ordered[1:] != ordered[:-1], axis=1)]]


def ranges(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """The rows start..end - 1 of every (start, end) pair, one after the other."""
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(ends, dtype=np.int64) - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.cumsum(lengths) - lengths  # where each run begins in the output
    return np.repeat(starts - first, lengths) + np.arange(total, dtype=np.int64)
