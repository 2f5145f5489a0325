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
