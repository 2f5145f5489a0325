"""Preconditioning of the webs: strips that line up where webs meet.

Where a web ends on another web (a T-junction) or meets one end to end, its end
edge lies in the other web's plane and the other web's strip boundaries cross it.
Unless this web's own strip boundaries meet that end edge at the same points, the
end is cut twice and the strip there can no longer be one element across. So each
web end adopts the crossing points of the webs it meets, as far as its openings and
a least strip height allow; the split lines then run straight from the boundaries
at one end to those at the other. A few sweeps settle chains of junctions.

Last, each web gets its cuts across the height (`webs.junction_cuts`) next to every
place where another web meets or crosses it, so that what a junction cannot line up
stays in the short cells beside it.
"""
from __future__ import annotations

from dataclasses import replace
from itertools import combinations

import numpy as np

from ..geom import cross3
from .box_index import BoxIndex
from .webs import WebLayout, junction_cuts, web_parameters

SWEEPS = 4


def align(webs: dict[int, tuple[np.ndarray, WebLayout]], tolerance: float, n: int) -> dict[int, WebLayout]:
    """`webs`: web id -> (oriented corners c0..c3, layout). Returns the aligned layouts."""
    ids = sorted(webs)
    if len(ids) < 2:
        return _with_cuts({i: webs[i][1] for i in ids}, {i: webs[i][0] for i in ids}, tolerance)
    corners = {i: webs[i][0] for i in ids}
    current = {i: webs[i][1] for i in ids}
    original = dict(current)
    index = _WebIndex(corners)
    partners = {i: (_partners(i, 0, corners, tolerance, index), _partners(i, 1, corners, tolerance, index))
                for i in ids}
    crossings = crossing_pairs(corners, current, tolerance)
    for _ in range(SWEEPS):
        changed = False
        for i in ids:
            lay = current[i]
            ends = []
            touched: set[int] = set()
            for side in (0, 1):
                forced = []
                # a web the end meets across (its plane not ours) sets the points; a web
                # continuing ours in the same plane meets the same web and follows it too
                across = [j for j in partners[i][side] if not _coplanar(corners[i], corners[j])]
                for j in across or partners[i][side]:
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
            knots = original[i].inner_knots
            for j, a, b in crossings.get(i, ()):
                knot = _crossing_knot(corners[i], current[j], corners[j], a, b, tolerance, n, min_step)
                if knot is not None:
                    knots = _insert_knot(knots, knot, original[i])
                    touched.add(j)
            if np.allclose(start, lay.fractions, atol=1e-9) and np.allclose(end, lay.end, atol=1e-9) \
                    and _same_knots(knots, lay.inner_knots):
                continue
            current[i] = replace(lay, fractions=start, end_fractions=new_end, inner_knots=knots,
                                 aligned_with=tuple(sorted(touched)))
            changed = True
        if not changed:
            break
    return _with_cuts(current, corners, tolerance)


def _coplanar(ci: np.ndarray, cj: np.ndarray) -> bool:
    ni = cross3(ci[1] - ci[0], ci[3] - ci[0])
    nj = cross3(cj[1] - cj[0], cj[3] - cj[0])
    return abs(float(ni @ nj)) > 0.999 * np.linalg.norm(ni) * np.linalg.norm(nj)


def _leads(a: int, b: int, layouts: dict[int, WebLayout]) -> bool:
    """Whether web a keeps its split lines where it crosses web b (b bends to meet
    them): a web with openings over one without, then the longer, then the lower id."""
    key = {w: (bool(layouts[w].hole_spans), layouts[w].length, -w) for w in (a, b)}
    return key[a] > key[b]


def crossing_pairs(corners: dict[int, np.ndarray], layouts: dict[int, WebLayout],
                   tolerance: float) -> dict[int, list[tuple[int, np.ndarray, np.ndarray]]]:
    """Follower web -> [(leading web, a, b)]: webs crossing each other through their
    whole heights away from their ends, the segment a (bottom) - b (top) where they do."""
    out: dict[int, list] = {}
    ids = sorted(corners)
    if len(ids) < 2:
        return out
    index = _WebIndex(corners)
    for pos, i in enumerate(index.ids):
        i = int(i)
        for j in index.near(pos, tolerance):
            j = int(j)
            if not _leads(j, i, layouts):
                continue
            segment = _crossing_segment(corners[i], corners[j], tolerance)
            if segment is not None:
                out.setdefault(i, []).append((j, *segment))
    return out


def _crossing_segment(ci: np.ndarray, cj: np.ndarray, tolerance: float):
    """(a, b): where web j crosses web i through both their heights, strictly between
    both webs' ends (a at i's bottom); None otherwise."""
    ni = cross3(ci[1] - ci[0], ci[3] - ci[0])
    ni /= np.linalg.norm(ni)
    nj = cross3(cj[1] - cj[0], cj[3] - cj[0])
    nj /= np.linalg.norm(nj)
    if abs(float(ni @ nj)) > 0.99:
        return None
    points = _plane_contact(cj, ci[0], ni, tolerance)
    if len(points) != 2:
        return None
    st_i = web_parameters(ci, np.array(points))
    st_j = web_parameters(cj, np.array(points))
    for c, st in ((ci, st_i), (cj, st_j)):
        length = min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3]))
        height = min(np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[2] - c[1]))
        eps_t = tolerance / height
        margin = 2 * height / length
        if not (margin < st[0, 0] < 1 - margin and margin < st[1, 0] < 1 - margin):
            return None
        if not (min(st[:, 1]) <= eps_t and max(st[:, 1]) >= 1 - eps_t):
            return None
    a, b = (points[0], points[1]) if st_i[0, 1] < st_i[1, 1] else (points[1], points[0])
    return a, b


def _crossing_knot(ci, lay_j: WebLayout, cj, a, b, tolerance: float, n: int, min_step: float):
    """(s, fractions) of web i where it crosses web j along a-b, its split lines passing
    through j's; None where j's lines do not give n-1 points a strip apart."""
    us = _dedupe(segment_crossings(a, b, cj, lay_j, tolerance), 1e-9)
    if len(us) != n - 1:
        return None
    st = web_parameters(ci, np.array([a + u * (b - a) for u in us]))
    f = np.sort(np.clip(st[:, 1], 0.0, 1.0))
    if np.any(np.diff(np.concatenate([[0.0], f, [1.0]])) < min_step):
        return None
    return float(np.mean(st[:, 0])), tuple(float(x) for x in f)


def _insert_knot(knots, knot, lay: WebLayout):
    """The inner knots with `knot` put in order of s; unchanged where it falls within
    the span of the web's opening knots or too near another knot."""
    s = knot[0]
    near = lay.strip_height / max(lay.length, 1e-9)
    if lay.inner_knots:
        s_a, s_b = lay.inner_knots[0][0], lay.inner_knots[-1][0]
        if s_a - near <= s <= s_b + near:
            return knots
    if any(abs(s - k[0]) < near for k in knots):
        return knots
    return tuple(sorted(knots + (knot,), key=lambda k: k[0]))


def _same_knots(a, b) -> bool:
    return len(a) == len(b) and all(abs(x[0] - y[0]) < 1e-12 and np.allclose(x[1], y[1], atol=1e-9)
                                    for x, y in zip(a, b))


def _with_cuts(layouts: dict[int, WebLayout], corners: dict[int, np.ndarray], tolerance: float) -> dict[int, WebLayout]:
    unaligned, meets = junctions(corners, layouts, tolerance)
    return {i: replace(lay, cuts=junction_cuts(lay, lay.contacts, unaligned[i], tolerance), meets=tuple(meets[i]))
            for i, lay in layouts.items()}


def junctions(corners: dict[int, np.ndarray], layouts: dict[int, WebLayout],
              tolerance: float) -> tuple[dict[int, list[float]], dict[int, list[float]]]:
    """Web -> positions s along it where another web meets or crosses it and the two do
    not line up: the other web's outline meets this web's plane along a segment that
    does not span this web's whole height, or the two webs' split lines cross that
    segment at different points (a single touching point counts when inside the height);
    and web -> every position where another web meets it."""
    ids = sorted(corners)
    out: dict[int, list[float]] = {i: [] for i in ids}
    every: dict[int, list[float]] = {i: [] for i in ids}
    if len(ids) < 2:
        return out, every
    index = _WebIndex(corners)
    for pos, j in enumerate(index.ids):
        j = int(j)
        cj = corners[j]
        normal, origin = index.normals[pos], index.origins[pos]
        height = min(np.linalg.norm(cj[3] - cj[0]), np.linalg.norm(cj[2] - cj[1]))
        length = min(np.linalg.norm(cj[1] - cj[0]), np.linalg.norm(cj[2] - cj[3]))
        eps_s, eps_t = tolerance / length, tolerance / height
        found, met = set(), set()
        for i in index.near(pos, tolerance):
            i = int(i)
            points = _plane_contact(corners[i], origin, normal, tolerance)
            if not points:
                continue
            st = web_parameters(cj, np.array(points))
            inside = (st[:, 0] >= -eps_s) & (st[:, 0] <= 1 + eps_s) & (st[:, 1] >= -eps_t) & (st[:, 1] <= 1 + eps_t)
            if not inside.any():
                continue
            pts, st = [p for p, k in zip(points, inside) if k], st[inside]
            a, b = pts[int(np.argmin(st[:, 1]))], pts[int(np.argmax(st[:, 1]))]
            t_lo, t_hi = float(st[:, 1].min()), float(st[:, 1].max())
            full = t_lo <= eps_t and t_hi >= 1 - eps_t
            clean = full and _same(segment_crossings(a, b, cj, layouts[j], tolerance),
                                   segment_crossings(a, b, corners[i], layouts[i], tolerance),
                                   tolerance / max(np.linalg.norm(b - a), 1e-9))
            where = {round(float(x), 9) for x in np.clip(st[:, 0], 0.0, 1.0)}
            met.update(where)
            if not clean:
                found.update(where)
        out[j], every[j] = sorted(found), sorted(met)
    return out, every


def _plane_contact(ci: np.ndarray, origin: np.ndarray, normal: np.ndarray, tolerance: float) -> list[np.ndarray]:
    """Points where a web's outline meets a plane: corners on it and edges crossing it."""
    points = []
    for a, b in zip(ci, np.roll(ci, -1, axis=0)):
        da, db = float((a - origin) @ normal), float((b - origin) @ normal)
        if abs(da) <= tolerance:
            points.append(a)
        if da * db < 0 and abs(da) > tolerance and abs(db) > tolerance:
            points.append(a + da / (da - db) * (b - a))
    return points


def _same(a: list[float], b: list[float], eps: float) -> bool:
    a, b = _dedupe(a, eps), _dedupe(b, eps)
    return len(a) == len(b) and all(abs(x - y) <= eps for x, y in zip(a, b))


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
    """Bounding boxes and planes of all webs, the boxes in a `BoxIndex`: each web looks
    at the webs near it only (testing every web for each made the look-ups grow with
    the square of the model)."""

    def __init__(self, corners: dict[int, np.ndarray]):
        self.ids = np.array(sorted(corners))
        stack = np.array([corners[i] for i in self.ids])
        self.lo, self.hi = stack.min(axis=1), stack.max(axis=1)
        normals = np.cross(stack[:, 1] - stack[:, 0], stack[:, 3] - stack[:, 0])
        self.normals = normals / np.linalg.norm(normals, axis=1)[:, None]
        self.origins = stack[:, 0]
        self.boxes = BoxIndex(self.lo, self.hi)

    def near(self, pos: int, tolerance: float) -> np.ndarray:
        """Ids, ascending, of the other webs whose boxes meet web `pos`'s grown by `tolerance`."""
        found = self.boxes.near(self.lo[pos] - tolerance, self.hi[pos] + tolerance)
        return self.ids[found[found != pos]]

    def partners(self, i: int, a: np.ndarray, b: np.ndarray, tolerance: float) -> list[int]:
        lo, hi = np.minimum(a, b) - tolerance, np.maximum(a, b) + tolerance
        found = self.boxes.near(lo, hi)
        found = found[self.ids[found] != i]
        da = np.abs(np.einsum("ij,ij->i", a - self.origins[found], self.normals[found]))
        db = np.abs(np.einsum("ij,ij->i", b - self.origins[found], self.normals[found]))
        return [int(j) for j in self.ids[found[(da <= tolerance) & (db <= tolerance)]]]


def _partners(i: int, side: int, corners: dict, tolerance: float, index: _WebIndex | None = None) -> list[int]:
    index = index or _WebIndex(corners)
    a, b = _end_segment(corners[i], side)
    return index.partners(i, a, b, tolerance)


def _crossings(ci: np.ndarray, side: int, cj: np.ndarray, lay_j: WebLayout, tolerance: float) -> list[float]:
    """Where web j's split lines cross web i's end edge, as fractions along that edge."""
    a, b = _end_segment(ci, side)
    return segment_crossings(a, b, cj, lay_j, tolerance)


def segment_crossings(a: np.ndarray, b: np.ndarray, cj: np.ndarray, lay_j: WebLayout, tolerance: float) -> list[float]:
    """Where web j's split lines cross the segment a-b lying in j's plane, as fractions
    along the segment (none where the segment is not on web j)."""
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
