"""Structured (transfinite) faces: which faces are four-sided patches (`face_layout`),
and node counts that give opposite sides equal numbers of segments (`solve_counts`)."""
from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ._match import Model

NARROW_ASPECT = 2.5
"""Structured faces narrower than the element size: elements up to this many widths long."""

ASPECT_LIMIT = 3.0
"""Structured (non-web) faces whose corner elements would be longer than this many
times their width are left to the unstructured algorithm."""


def _cycle(curves: list[int], ends: dict[int, tuple[int, ...]]):
    """Order a single closed loop of curves; returns [(curve, start_vertex, end_vertex)] or None."""
    if len(curves) < 3 or any(len(ends[c]) != 2 or ends[c][0] == ends[c][1] for c in curves):
        return None
    at = defaultdict(list)
    for c in curves:
        for v in ends[c]:
            at[v].append(c)
    if any(len(cs) != 2 for cs in at.values()):
        return None
    first = curves[0]
    v0, v = ends[first]
    out = [(first, v0, v)]
    used = {first}
    while v != v0:
        nxt = [c for c in at[v] if c not in used]
        if not nxt:
            return None
        c = nxt[0]
        a, b = ends[c]
        w = b if a == v else a
        out.append((c, v, w))
        used.add(c)
        v = w
    return out if len(out) == len(curves) else None


@dataclass
class Strip:
    """A face meshed as a transfinite (structured) quad patch."""

    face: int  # gmsh tag
    corners: list[int]
    long_sides: tuple[list[int], list[int]]
    height_sides: tuple[list[int], list[int]]
    why: str = ""  # why the patch was left unstructured (set by solve_counts)


def _tangents(c: int):
    """Unit tangents of curve c at its first and last vertex (pointing along the curve)."""
    import gmsh

    lo, hi = gmsh.model.getParametrizationBounds(1, c)
    d = np.asarray(gmsh.model.getDerivative(1, c, [lo[0], hi[0]]), dtype=float).reshape(2, 3)
    n = np.linalg.norm(d, axis=1)
    if np.any(n == 0):
        return None
    return d[0] / n[0], d[1] / n[1]


def face_layout(model: Model, tag: int, embedded: set, corner_angle: float = 30.0) -> Strip | None:
    """A single-loop face with exactly 4 corners (turning angle > corner_angle degrees),
    as 4 sides; for web strips the sides alternate height, long."""
    man = model.manifest
    if embedded:
        return None
    cyc = _cycle(model.face_curves[tag], model.curve_ends)
    if cyc is None:
        return None
    tang = []
    for c, a, b in cyc:
        t = _tangents(c)
        if t is None:
            return None
        t0, t1 = t
        if model.curve_ends[c][0] != a:  # walked backwards
            t0, t1 = -t1, -t0
        tang.append((t0, t1))
    n = len(cyc)
    cos_lim = math.cos(math.radians(corner_angle))
    # vertex between cyc[i-1] and cyc[i] is a corner when the direction turns enough
    is_corner = [float(np.dot(tang[i - 1][1], tang[i][0])) < cos_lim for i in range(n)]
    starts = [i for i in range(n) if is_corner[i]]
    if len(starts) != 4:
        return None
    sides = []
    for k in range(4):
        i, j = starts[k], starts[(k + 1) % 4]
        idx = list(range(i, j)) if j > i else list(range(i, n)) + list(range(0, j))
        sides.append([cyc[m][0] for m in idx])
    corners = [cyc[i][1] for i in starts]
    def height(side):
        return all("web_height" in man.edge(model.tag_edge[c]).roles for c in side)
    if height(sides[1]) and height(sides[3]) and not (height(sides[0]) and height(sides[2])):
        ls, hs = (sides[0], sides[2]), (sides[1], sides[3])
    else:
        hs, ls = (sides[0], sides[2]), (sides[1], sides[3])
    return Strip(tag, corners, ls, hs)


def solve_counts(patches: list[Strip], count: dict[int, int], fixed: set[int], natural: dict[int, float],
                 limit: float, length: dict[int, float], skew_deg: float, aspect_check: set, aspect_limit: float):
    """Node counts (segments per curve, written into `count`) such that opposite sides of
    every patch have the same number of segments.

    Opposite sides made of one curve each tie those curves into one class (same count);
    sides of several curves give sum constraints, met by raising the counts of the
    shorter side's classes. Returns (ok per patch, patches to drop because they
    inflate a class beyond `limit` x its natural count)."""
    parent: dict[int, int] = {}

    def find(c):
        parent.setdefault(c, c)
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    def pairs(s):
        return (s.long_sides, s.height_sides)

    for s in patches:
        for side in s.long_sides + s.height_sides:
            for c in side:
                find(c)
        for a, b in pairs(s):
            if len(a) == 1 and len(b) == 1:
                ra, rb = find(a[0]), find(b[0])
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    members: dict[int, list[int]] = defaultdict(list)
    for c in sorted(parent):
        members[find(c)].append(c)
    ccount: dict[int, int] = {}
    cnat: dict[int, float] = {}
    cfixed: set[int] = set()
    conflict: set[int] = set()
    for r, cs in members.items():
        fx = {count[c] for c in cs if c in fixed}
        if len(fx) > 1:
            conflict.add(r)
        if fx:
            ccount[r] = max(fx)
            cfixed.add(r)
        else:
            ccount[r] = max(1, int(round(max(natural.get(c, 1.0) for c in cs))))
        cnat[r] = max(1.0, max(natural.get(c, 1.0) for c in cs))
    multi = [(s, a, b) for s in patches for a, b in pairs(s) if not (len(a) == 1 and len(b) == 1)]
    for _ in range(200):
        changed = False
        for s, a, b in multi:
            na = sum(ccount[find(c)] for c in a)
            nb = sum(ccount[find(c)] for c in b)
            if na == nb:
                continue
            short = a if na < nb else b
            free = sorted({find(c) for c in short} - cfixed)
            if not free:
                continue
            for _ in range(abs(na - nb)):
                r = max(free, key=lambda r: (cnat[r] / ccount[r], -r))
                ccount[r] += 1
            changed = True
        if not changed:
            break
    inflated = {r for r in ccount if r not in cfixed and ccount[r] > limit * cnat[r] + 1}
    culprits = [s for s, a, b in multi if any(find(c) in inflated for c in a + b)]
    seen = set()
    culprits = [s for s in culprits if not (id(s) in seen or seen.add(id(s)))]
    for s in culprits:
        s.why = "inflation"
    for c in parent:
        count[c] = ccount[find(c)]
    ok = []
    tan_lim = math.tan(math.radians(skew_deg))
    for s in patches:
        good = all(sum(count[c] for c in a) == sum(count[c] for c in b) for a, b in pairs(s))
        good = good and not any(find(c) in conflict for side in s.long_sides + s.height_sides for c in side)
        ok.append(good)
        if good and id(s) not in seen:
            for (a, b), (p, q) in ((s.long_sides, s.height_sides), (s.height_sides, s.long_sides)):
                width = 0.5 * (sum(length[c] for c in p) + sum(length[c] for c in q))
                dev = _side_offset(a, b, count, length)
                if dev > tan_lim * width + 1e-9:
                    s.why = f"skew {dev:.0f}/{width:.0f}"
                    culprits.append(s)
                    seen.add(id(s))
                    break
        if good and id(s) not in seen and aspect_limit > 0 and id(s) in aspect_check:
            if _corner_aspect(s, count, length) > aspect_limit:
                s.why = "aspect"
                culprits.append(s)
                seen.add(id(s))
    return ok, culprits


def _corner_aspect(s: Strip, count: dict[int, int], length: dict[int, float]) -> float:
    """Largest aspect ratio of the corner elements of a structured patch (element edge
    along each side taken as the side's first / last curve length over its count)."""
    worst = 1.0
    for a in (s.long_sides[0], s.long_sides[1]):
        for b in (s.height_sides[0], s.height_sides[1]):
            for ca in (a[0], a[-1]):
                for cb in (b[0], b[-1]):
                    ea = length[ca] / max(count[ca], 1)
                    eb = length[cb] / max(count[cb], 1)
                    if min(ea, eb) > 0:
                        worst = max(worst, max(ea, eb) / min(ea, eb))
    return worst


def _side_offset(a: list[int], b: list[int], count: dict[int, int], length: dict[int, float]) -> float:
    """Largest offset (length units) between the i-th nodes of two opposite sides when
    both are laid along their mean length (b runs the other way round the loop)."""
    def positions(side):
        pos = [0.0]
        for c in side:
            step = length[c] / count[c]
            base = pos[-1]
            pos.extend([base + step * (k + 1) for k in range(count[c])])
        arr = np.array(pos)
        return arr / arr[-1] if arr[-1] > 0 else arr
    fa = positions(a)
    fb = positions(b)[::-1]
    fb = 1.0 - fb
    if len(fa) != len(fb):
        return math.inf
    mean = 0.5 * (sum(length[c] for c in a) + sum(length[c] for c in b))
    return float(np.max(np.abs(fa - fb))) * mean
