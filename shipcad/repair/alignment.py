"""Preconditioning of the webs: strips that line up where webs meet.

Where a web ends on another web (a T-junction) or meets one end to end, its end
edge lies in the other web's plane and the other web's strip boundaries cross it.
Unless this web's own strip boundaries meet that end edge at the same points, the
end is cut twice and the strip there can no longer be one element across. So each
web end adopts the crossing points of the webs it meets, as far as its openings and
a least strip height allow; the split lines then run straight from the boundaries
at one end to those at the other. A few sweeps settle chains of junctions.
"""
from __future__ import annotations

from dataclasses import replace
from itertools import combinations

import numpy as np

from .webs import WebLayout, web_parameters

SWEEPS = 4


def align(webs: dict[int, tuple[np.ndarray, WebLayout]], tolerance: float, n: int) -> dict[int, WebLayout]:
    """`webs`: web id -> (oriented corners c0..c3, layout). Returns the aligned layouts."""
    ids = sorted(webs)
    if len(ids) < 2:
        return {i: webs[i][1] for i in ids}
    corners = {i: webs[i][0] for i in ids}
    current = {i: webs[i][1] for i in ids}
    original = dict(current)
    index = _WebIndex(corners)
    partners = {i: (_partners(i, 0, corners, tolerance, index), _partners(i, 1, corners, tolerance, index))
                for i in ids}
    for _ in range(SWEEPS):
        changed = False
        for i in ids:
            lay = current[i]
            ends = []
            touched: set[int] = set()
            for side in (0, 1):
                forced = []
                for j in partners[i][side]:
                    found = _crossings(corners[i], side, corners[j], current[j], tolerance)
                    if found:
                        touched.add(j)
                    forced += found
                default = original[i].fractions if side == 0 else original[i].end
                ends.append(_choose(default, _dedupe(forced, tolerance / max(lay.height, 1e-9)), n))
            start, end = tuple(ends[0]), tuple(ends[1])
            min_step = max(2 * tolerance / lay.height, 0.25 / n)
            if not lay.admits(start, end, n, min_step):
                start, end = _fall_back(original[i], ends, n, min_step)
            new_end = None if np.allclose(start, end, atol=1e-9) else end
            if np.allclose(start, lay.fractions, atol=1e-9) and np.allclose(end, lay.end, atol=1e-9):
                continue
            current[i] = replace(lay, fractions=start, end_fractions=new_end, aligned_with=tuple(sorted(touched)))
            changed = True
        if not changed:
            break
    return current


def _fall_back(lay: WebLayout, ends, n, min_step):
    """Keep the alignment at whichever end alone is admissible, else none."""
    for start, end in ((ends[0], lay.end), (lay.fractions, ends[1])):
        if lay.admits(tuple(start), tuple(end), n, min_step):
            return tuple(start), tuple(end)
    return lay.fractions, lay.end


def _end_segment(c: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """A web's end edge from its bottom (t = 0) to its top (t = 1)."""
    return (c[0], c[3]) if side == 0 else (c[1], c[2])


class _WebIndex:
    """Bounding boxes and planes of all webs, for vectorised partner look-up."""

    def __init__(self, corners: dict[int, np.ndarray]):
        self.ids = np.array(sorted(corners))
        stack = np.array([corners[i] for i in self.ids])
        self.lo, self.hi = stack.min(axis=1), stack.max(axis=1)
        normals = np.cross(stack[:, 1] - stack[:, 0], stack[:, 3] - stack[:, 0])
        self.normals = normals / np.linalg.norm(normals, axis=1)[:, None]
        self.origins = stack[:, 0]

    def partners(self, i: int, a: np.ndarray, b: np.ndarray, tolerance: float) -> list[int]:
        lo, hi = np.minimum(a, b) - tolerance, np.maximum(a, b) + tolerance
        overlap = np.all(self.hi >= lo, axis=1) & np.all(self.lo <= hi, axis=1) & (self.ids != i)
        da = np.abs(np.einsum("ij,ij->i", a - self.origins, self.normals))
        db = np.abs(np.einsum("ij,ij->i", b - self.origins, self.normals))
        return [int(j) for j in self.ids[overlap & (da <= tolerance) & (db <= tolerance)]]


def _partners(i: int, side: int, corners: dict, tolerance: float, index: _WebIndex | None = None) -> list[int]:
    index = index or _WebIndex(corners)
    a, b = _end_segment(corners[i], side)
    return index.partners(i, a, b, tolerance)


def _crossings(ci: np.ndarray, side: int, cj: np.ndarray, lay_j: WebLayout, tolerance: float) -> list[float]:
    """Where web j's split lines cross web i's end edge, as fractions along that edge."""
    a, b = _end_segment(ci, side)
    (sa, ta), (sb, tb) = web_parameters(cj, np.array([a, b]))
    length_j = np.linalg.norm(cj[1] - cj[0])
    eps_s = tolerance / max(length_j, 1e-9)
    if not (-eps_s <= sa <= 1 + eps_s and -eps_s <= sb <= 1 + eps_s):
        return []
    ds, dt = sb - sa, tb - ta
    out = []
    knots = lay_j.knots
    for (s0, f0), (s1, f1) in zip(knots, knots[1:]):
        if s1 - s0 <= 1e-12:
            continue
        for k in range(len(f0)):
            # line k on [s0, s1]: t = f0 + (f1 - f0) (s - s0) / (s1 - s0); our edge: (sa + u ds, ta + u dt)
            slope = (f1[k] - f0[k]) / (s1 - s0)
            denominator = dt - slope * ds
            if abs(denominator) < 1e-12:
                continue
            u = (f0[k] + slope * (sa - s0) - ta) / denominator
            s_at = sa + u * ds
            if 1e-6 < u < 1 - 1e-6 and s0 - eps_s <= s_at <= s1 + eps_s:
                out.append(float(u))
    return out


def _dedupe(values: list[float], eps: float) -> list[float]:
    out: list[float] = []
    for v in sorted(values):
        if not out or v - out[-1] > eps:
            out.append(v)
    return out


def _choose(default: tuple[float, ...], forced: list[float], n: int) -> list[float]:
    """n-1 boundaries: the forced points where there are that many (the ones nearest the
    default where there are more); where there are fewer, each takes the slot of the
    default boundary nearest to it and the rest keep their default."""
    k = n - 1
    if not forced:
        return list(default)
    if len(forced) >= k:
        best = min(combinations(forced, k), key=lambda sub: sum(abs(x - d) for x, d in zip(sub, default)))
        return list(best)
    best_slots = min(combinations(range(k), len(forced)),
                     key=lambda slots: sum(abs(default[s] - f) for s, f in zip(slots, forced)))
    out = list(default)
    for slot, value in zip(best_slots, forced):
        out[slot] = value
    return sorted(out)
