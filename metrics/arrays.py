"""Array helpers the scoring shares."""
from __future__ import annotations

import numpy as np


def distinct(values) -> np.ndarray:
    """The sorted distinct values of a 1-D array: `np.unique` by sorting. numpy 2's
    `np.unique` without return arguments hashes, which on a million node numbers took
    80 times as long and grew faster than the array."""
    v = np.sort(np.asarray(values).ravel())
    if len(v) < 2:
        return v
    keep = np.empty(len(v), dtype=bool)
    keep[0] = True
    np.not_equal(v[1:], v[:-1], out=keep[1:])
    return v[keep]


def column_min(a: np.ndarray) -> np.ndarray:
    """`a.min(axis=0)` of a 2-D array, a column at a time: numpy reduces a tall, narrow
    array (a million points' x, y, z) across its rows ten times slower. The same numbers."""
    a = np.asarray(a)
    if a.ndim != 2 or not len(a):
        return a.min(axis=0)
    return np.array([a[:, k].min() for k in range(a.shape[1])], dtype=a.dtype)


def column_max(a: np.ndarray) -> np.ndarray:
    """`a.max(axis=0)`, as `column_min`."""
    a = np.asarray(a)
    if a.ndim != 2 or not len(a):
        return a.max(axis=0)
    return np.array([a[:, k].max() for k in range(a.shape[1])], dtype=a.dtype)
