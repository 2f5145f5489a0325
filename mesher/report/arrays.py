"""The mesh as compact binary arrays for the report's viewer: little-endian typed arrays,
zlib-compressed (the browser's own DecompressionStream("deflate") opens them), base64.

Coordinates are whole multiples of `COORDINATE_STEP` and node numbers are stored as
differences from the previous value: both leave long runs of small numbers that
compress well (the 30 x 30 grid's 511,000 elements in a few MB). The measures are
16-bit fixed point (`MEASURE_SCALES`), finer than the report prints them.
"""
from __future__ import annotations

import base64
import zlib

import numpy as np

COORDINATE_STEP = 0.01
"""mm: the resolution of the viewer's coordinates (far below any element's size)."""
MISSING = 65535
"""The 16-bit code of a measure that does not apply (eta of a triangle) or is off the scale."""
MEASURE_SCALES = {"eta": 10000.0, "aspect_ratio": 100.0, "min_angle_deg": 100.0, "max_angle_deg": 100.0,
                  "warp_deg": 100.0}
"""Stored value = round(measure x scale), MISSING when not finite or above 65534."""
COMPRESSION_LEVEL = 3
"""zlib's level: the 30 x 30 grid's arrays in 0.21 s, where level 6 took 0.55 s for 7% less."""


def pack(values: np.ndarray, dtype: str) -> str:
    """base64 of the zlib-compressed little-endian bytes of `values` as `dtype`."""
    raw = np.ascontiguousarray(np.asarray(values).astype(np.dtype(dtype).newbyteorder("<"))).tobytes()
    return base64.b64encode(zlib.compress(raw, COMPRESSION_LEVEL)).decode("ascii")


def differences(values: np.ndarray) -> np.ndarray:
    """int32 differences from the previous value (the first from 0); a running sum undoes it."""
    flat = np.asarray(values, dtype=np.int64).ravel()
    return np.diff(flat, prepend=0).astype(np.int32)


def quantised_nodes(nodes: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """(3, N) whole steps from the lowest corner of the bounding box, and that corner."""
    nodes = np.asarray(nodes, dtype=np.float64)
    origin = nodes.min(axis=0) if len(nodes) else np.zeros(3)
    steps = np.rint((nodes - origin) / COORDINATE_STEP).astype(np.int64)
    return steps.T, [float(v) for v in origin]


def fixed_point(values: np.ndarray, scale: float) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64) * scale
    out = np.full(len(values), MISSING, dtype=np.uint16)
    ok = np.isfinite(values) & (values >= 0) & (values < MISSING - 0.5)
    out[ok] = np.rint(values[ok]).astype(np.uint16)
    return out


def packed_mesh(nodes, quads, trias, shell_group, beams, beam_group, quality: dict, outline: np.ndarray) -> dict:
    """Every array the viewer reads, packed (`pack`), with what it needs to unpack them."""
    steps, origin = quantised_nodes(nodes)
    shells = np.concatenate([np.asarray(quads, dtype=np.int64).ravel(), np.asarray(trias, dtype=np.int64).ravel()])
    out = {
        "n_nodes": int(len(nodes)), "n_quads": int(len(quads)), "n_trias": int(len(trias)), "n_beams": int(len(beams)),
        "n_outline": int(len(outline)), "origin": origin, "step": COORDINATE_STEP,
        "missing": MISSING, "scales": MEASURE_SCALES,
        "nodes": pack(np.concatenate([differences(axis) for axis in steps]) if len(nodes) else np.zeros(0), "i4"),
        "shells": pack(differences(shells), "i4"),
        "shell_group": pack(shell_group, "i4"),
        "beams": pack(differences(beams), "i4"),
        "beam_group": pack(beam_group, "i4"),
        "outline": pack(differences(outline), "i4"),
        "violations": pack(quality["violations"], "u1"),
    }
    for key, scale in MEASURE_SCALES.items():
        out[key] = pack(fixed_point(quality[key], scale), "u2")
    return out


def outline_edges(quads: np.ndarray, trias: np.ndarray, shell_group: np.ndarray) -> np.ndarray:
    """(E, 2) node pairs of the mesh edges on a plate's outline: used by one element only,
    or by elements of different plates (what the view draws of a large model), in the
    order of their (lower, higher) node numbers."""
    quads, trias = np.asarray(quads, dtype=np.int64), np.asarray(trias, dtype=np.int64)
    parts, owners = [], []
    for cells, first in ((quads, 0), (trias, len(quads))):
        if len(cells):
            pairs = np.stack([cells, np.roll(cells, -1, axis=1)], axis=2).reshape(-1, 2)
            parts.append(np.sort(pairs, axis=1))
            owners.append(np.repeat(np.asarray(shell_group[first:first + len(cells)], dtype=np.int64), cells.shape[1]))
    if not parts:
        return np.zeros((0, 2), dtype=np.int64)
    edges = _SortedEdges(np.concatenate(parts), np.concatenate(owners))
    starts = np.nonzero(edges.new_edge)[0]
    uses = np.diff(np.append(starts, len(edges.owner)))
    first_owner = edges.owner[starts]
    last_owner = edges.owner[np.append(starts[1:], len(edges.owner)) - 1]
    keep = (uses == 1) | (first_owner != last_owner)
    return edges.pairs(starts[keep])


class _SortedEdges:
    """Element edges (node pairs, lower first) with the group of the element each came
    from, sorted by (lower node, higher node, group): `owner` in that order, `new_edge`
    where a row's pair differs from the previous row's, `pairs(rows)` the pairs of rows.
    Where the three fit in one int64 they are sorted as one key (0.70 -> 0.23 s for the
    30 x 30 grid's 2.5 million), else by `np.lexsort`."""

    def __init__(self, pairs: np.ndarray, owner: np.ndarray):
        self._n_nodes = int(pairs.max()) + 1
        n_owners = int(owner.max()) + 1
        if pairs.min() >= 0 and owner.min() >= 0 and self._n_nodes ** 2 * n_owners < 2 ** 63:
            keys = (pairs[:, 0] * self._n_nodes + pairs[:, 1]) * n_owners + owner
            keys.sort()
            self._edge, self.owner = np.divmod(keys, n_owners)
            self._pairs = None
            changes = self._edge[1:] != self._edge[:-1]
        else:
            order = np.lexsort((owner, pairs[:, 1], pairs[:, 0]))
            self._pairs, self.owner = pairs[order], owner[order]
            changes = np.any(self._pairs[1:] != self._pairs[:-1], axis=1)
        self.new_edge = np.concatenate([np.ones(min(1, len(owner)), dtype=bool), changes])

    def pairs(self, rows: np.ndarray) -> np.ndarray:
        if self._pairs is not None:
            return self._pairs[rows]
        return np.stack(np.divmod(self._edge[rows], self._n_nodes), axis=1)
