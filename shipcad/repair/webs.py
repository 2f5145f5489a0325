"""Webs: strips along the short side, re-split around openings, virtual stiffeners.

A web's corners c0..c3 run c0->c1 along its length and c0->c3 across its height. A
point of the web is (s, t): s along the length, t the fraction of the local height
(p = (1-t)(c0 + s(c1-c0)) + t(c3 + s(c2-c3)), exact for tapering webs too). Strip
boundaries are lines t = f_k; the openings must lie inside the two middle strips.

The layouts are numpy alone (`prepare` works them out where the geometry kernel is not
loaded); only the pieces (`web_pieces`, `flange_cuts`) take the kernel, imported there.
"""
from __future__ import annotations

import bisect
import math
from contextlib import contextmanager
from dataclasses import dataclass, replace
from itertools import accumulate
from typing import TYPE_CHECKING

import numpy as np

from ..geom import cross3, opening_outline_2d
from ..model import Plate
from .box_index import BoxIndex

if TYPE_CHECKING:
    from .faces import Piece


@dataclass(frozen=True)
class WebLayout:
    fractions: tuple[float, ...]
    """Strip boundaries f_1 < ... < f_{n-1} as fractions of the height at the web's start (s = 0)."""
    stiffeners: tuple[float, ...]
    """Positions s of the virtual stiffeners along the length (0..1)."""
    resplit: bool
    height: float
    problems: tuple[str, ...] = ()
    end_fractions: tuple[float, ...] | None = None
    """The boundaries at the web's end (s = 1) where they differ from the start: a split
    line runs straight from f_k at s = 0 to its end value, so that strips line up with
    those of the webs the web meets at either end."""
    hole_spans: tuple[tuple[float, float, float, float], ...] = ()
    """(s_min, s_max, t_min, t_max) of every opening: the middle strips must hold them."""
    gap: float = 0.0
    """Least fraction of the height kept between an opening and a strip boundary."""
    aligned_with: tuple[int, ...] = ()
    inner_knots: tuple[tuple[float, tuple[float, ...]], ...] = ()
    """(s, boundaries) the split lines pass through between the ends: for a web with
    openings, its hole-driven boundaries over the span of its openings, so that the
    ends can line up with the webs they meet while the openings stay in the middle."""
    length: float = 1.0
    contacts: tuple[tuple[float, float], ...] = ()
    """(s, t) of the other entities' points lying in the web (its own corners left out):
    where other plates, rods and lines meet it. `junction_cuts` places the cuts from them."""
    cuts: tuple[float, ...] = ()
    """Positions s of straight cuts across the whole height (like virtual stiffeners):
    through every point where other structure meets a long edge, and `CUT_MARGIN` strip heights
    either side of where other webs meet or cross the web without lining up. Whatever those junctions
    put on the strips (extra vertices, an embedded flange end) then stays inside the
    short cells next to them; every other cell is a clean four-sided strip piece."""
    meets: tuple[float, ...] = ()
    """Positions s where other webs meet or cross the web (lined up or not)."""

    @property
    def strip_height(self) -> float:
        """The lowest strip height at either end (mm)."""
        return self.height * min(self.ratios + self.ratios_end)

    @property
    def end(self) -> tuple[float, ...]:
        return self.end_fractions if self.end_fractions is not None else self.fractions

    @property
    def knots(self) -> tuple[tuple[float, tuple[float, ...]], ...]:
        return ((0.0, self.fractions),) + self.inner_knots + ((1.0, self.end),)

    def fractions_at(self, s: float) -> np.ndarray:
        knots = self.knots
        for (s0, f0), (s1, f1) in zip(knots, knots[1:]):
            if s <= s1 or s1 >= 1.0:
                w = 0.0 if s1 <= s0 else min(max((s - s0) / (s1 - s0), 0.0), 1.0)
                return (1 - w) * np.array(f0) + w * np.array(f1)
        return np.array(self.end)

    @property
    def ratios(self) -> tuple[float, ...]:
        f = (0.0,) + self.fractions + (1.0,)
        return tuple(round(f[i + 1] - f[i], 6) for i in range(len(f) - 1))

    @property
    def ratios_end(self) -> tuple[float, ...]:
        f = (0.0,) + self.end + (1.0,)
        return tuple(round(f[i + 1] - f[i], 6) for i in range(len(f) - 1))

    def admits(self, start: tuple[float, ...], end: tuple[float, ...], n: int, min_step: float) -> bool:
        """Whether split lines from `start` (s = 0) to `end` (s = 1) keep every strip at
        least `min_step` high, every opening inside the middle strips and every bend
        of a split line gentle."""
        for f in (start, end):
            steps = np.diff(np.concatenate([[0.0], f, [1.0]]))
            if len(f) != n - 1 or np.any(steps < min_step):
                return False
        if self.inner_knots:
            (s_a, g), (s_b, _) = self.inner_knots[0], self.inner_knots[-1]
            for f, run in ((start, s_a), (end, 1.0 - s_b)):
                rise = np.max(np.abs(np.array(f) - np.array(g))) * self.height
                if rise > 1e-9 and rise > 0.5 * run * self.length:
                    return False
            return True
        m = n // 2
        for s_lo, s_hi, t_lo, t_hi in self.hole_spans:
            for s in (s_lo, s_hi):
                f = (1 - s) * np.array(start) + s * np.array(end)
                if m > 1 and f[m - 2] > t_lo - self.gap + 1e-9:
                    return False
                if f[m] < t_hi + self.gap - 1e-9:
                    return False
        return True


PARALLEL_SIDES_RAD = np.radians(3.0)
"""Opposite sides closer to parallel than this are a parallel pair (a tapered web's)."""


def oriented_corners(corners: np.ndarray) -> tuple[np.ndarray, bool]:
    """The corners with c0->c1 along the web's length; True if rotated.

    The length runs along a pair of parallel opposite sides (the one with the longer
    shorter side when both are), unless that pair is shorter than the distance between
    them: then they are the web's ends (a tapered bracket's wall and toe) and the
    length runs from one to the other. With no parallel pair, along the longer pair.
    This is the rule by which `metrics.webs` finds a web's length in a mesh, so the
    strips are laid the way a surveyor's lines cross them."""
    c = np.asarray(corners, dtype=float)
    pairs = ((c[1] - c[0], c[2] - c[3]), (c[3] - c[0], c[2] - c[1]))
    lengths = [(float(np.linalg.norm(a)), float(np.linalg.norm(b))) for a, b in pairs]
    parallel = []
    for k, (a, b) in enumerate(pairs):
        la, lb = lengths[k]
        if la > 0 and lb > 0 and abs(float(a @ b)) / (la * lb) >= np.cos(PARALLEL_SIDES_RAD):
            parallel.append(k)
    if parallel:
        best = max(parallel, key=lambda k: (round(min(lengths[k]), 6), round(sum(lengths[k]), 6), -k))
        a, b = pairs[best]
        direction = a / lengths[best][0] + (b / lengths[best][1]) * np.sign(float(a @ b))
        direction /= np.linalg.norm(direction)
        start_a, start_b = (c[0], c[3]) if best == 0 else (c[0], c[1])
        mid_a, mid_b = start_a + a / 2, start_b + b / 2
        gap = mid_b - mid_a
        separation = float(np.linalg.norm(gap - (gap @ direction) * direction))
        along = best if min(lengths[best]) >= separation else 1 - best
    else:
        along = 0 if sum(lengths[0]) >= sum(lengths[1]) else 1
    if along == 0:
        return corners, False
    return corners[[0, 3, 2, 1]], True


def web_point(c: np.ndarray, s, t) -> np.ndarray:
    s = np.asarray(s, dtype=float)[..., None]
    t = np.asarray(t, dtype=float)[..., None]
    bottom = c[0] + s * (c[1] - c[0])
    top = c[3] + s * (c[2] - c[3])
    return (1 - t) * bottom + t * top


_REMEMBERED: dict | None = None
"""(web corners, points) -> their `web_parameters`, while `parameters_remembered` holds."""


@contextmanager
def parameters_remembered():
    """Within it, `web_parameters` works out each web's parameters of the same points once:
    lining the webs up (`alignment.align`) asks the same of a web about three times (the
    30 x 30 grid: 24,420 calls, 7,770 different; 3.1 s of the layouts' 5.8 s)."""
    global _REMEMBERED
    outer = _REMEMBERED
    if outer is None:
        _REMEMBERED = {}
    try:
        yield
    finally:
        _REMEMBERED = outer


def web_parameters(c: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(s, t) of points of a planar web, by Newton's method on the bilinear map (read-only
    where remembered: `parameters_remembered`)."""
    remembered = _REMEMBERED
    if remembered is None:
        return _web_parameters(c, points)
    points = np.asarray(points, dtype=float)
    key = (c.dtype.str, c.tobytes(), points.shape, points.tobytes())
    found = remembered.get(key)
    if found is None:
        found = remembered[key] = _web_parameters(c, points)
        found.setflags(write=False)
    return found


def _web_parameters(c: np.ndarray, points: np.ndarray) -> np.ndarray:
    u = c[1] - c[0]
    w = c[3] - c[0]
    normal = cross3(u, w)
    normal /= np.linalg.norm(normal)
    e1 = u / np.linalg.norm(u)
    e2 = cross3(normal, e1)
    P = np.stack([(points - c[0]) @ e1, (points - c[0]) @ e2], axis=1)
    C = np.stack([(c - c[0]) @ e1, (c - c[0]) @ e2], axis=1)
    if 0 < len(P) <= FEW_POINTS:
        found = _newton_few(C.tolist(), P.tolist())
        if found is not None:
            return np.array(found, dtype=float).reshape(-1, 2)
    st = np.full((len(points), 2), 0.5)
    for _ in range(30):
        s, t = st[:, 0:1], st[:, 1:2]
        f = (1 - s) * (1 - t) * C[0] + s * (1 - t) * C[1] + s * t * C[2] + (1 - s) * t * C[3] - P
        ds = (1 - t) * (C[1] - C[0]) + t * (C[2] - C[3])
        dt = (1 - s) * (C[3] - C[0]) + s * (C[2] - C[1])
        det = ds[:, 0] * dt[:, 1] - ds[:, 1] * dt[:, 0]
        step_s = (f[:, 0] * dt[:, 1] - f[:, 1] * dt[:, 0]) / det
        step_t = (ds[:, 0] * f[:, 1] - ds[:, 1] * f[:, 0]) / det
        st -= np.stack([step_s, step_t], axis=1)
        if np.max(np.abs(f)) < 1e-9:
            break
    return st


FEW_POINTS = 8
"""Up to this many points (a web's two or four corners, most calls), Newton's method runs
on Python floats: numpy's calls on arrays of a few rows cost more than their arithmetic."""


def _newton_few(C: list, P: list) -> list | None:
    """`_web_parameters`'s iteration for a few points, each product and sum as the arrays
    make it (the same IEEE operations in the same order, so the same numbers); None where
    a number is not finite or a determinant zero (the arrays' way then decides)."""
    (c0x, c0y), (c1x, c1y), (c2x, c2y), (c3x, c3y) = C
    st = [[0.5, 0.5] for _ in P]
    for _ in range(30):
        worst = 0.0
        for row, (px, py) in zip(st, P):
            s, t = row
            a, b, ab, d = (1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t
            fx = a * c0x + b * c1x + ab * c2x + d * c3x - px
            fy = a * c0y + b * c1y + ab * c2y + d * c3y - py
            dsx = (1 - t) * (c1x - c0x) + t * (c2x - c3x)
            dsy = (1 - t) * (c1y - c0y) + t * (c2y - c3y)
            dtx = (1 - s) * (c3x - c0x) + s * (c2x - c1x)
            dty = (1 - s) * (c3y - c0y) + s * (c2y - c1y)
            det = dsx * dty - dsy * dtx
            if det == 0 or not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(det)):
                return None
            row[0] = s - (fx * dty - fy * dtx) / det
            row[1] = t - (dsx * fy - dsy * fx) / det
            worst = max(worst, abs(fx), abs(fy))
        if worst < 1e-9:
            break
    return st


def opening_points_3d(plate_corners: np.ndarray, frame, plate: Plate) -> list[np.ndarray]:
    origin, u, v, _ = frame
    out = []
    for opening in plate.openings:
        uv = opening_outline_2d(opening, samples_per_arc=24)
        out.append(origin + uv[:, 0:1] * u + uv[:, 1:2] * v)
    return out


def layout(c: np.ndarray, openings_3d: list[np.ndarray], n: int, tolerance: float, plate_id: int,
           features: tuple[float, ...] = ()) -> WebLayout:
    """`features`: positions s of other plates' corners on the web's long edges; a
    virtual stiffener that would fall within a few tolerances of one moves onto it
    (the fuse would otherwise merge the two ends and bend the stiffener)."""
    heights = (np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[2] - c[1]))
    height = float(min(heights))
    length = float(min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3])))
    uniform = tuple(k / n for k in range(1, n))
    if not openings_3d:
        return WebLayout(uniform, (), False, height, length=length)
    m = n // 2  # the openings go into strips m and m+1 (1-based): between f_{m-1} and f_{m+1}
    strip = height / n
    gap = max(strip / 3, 2 * tolerance) / height  # thinnest strip part next to an opening
    st = [web_parameters(c, pts) for pts in openings_3d]
    t_min = min(float(p[:, 1].min()) for p in st)
    t_max = max(float(p[:, 1].max()) for p in st)
    low_uniform = (m - 1) / n
    high_uniform = (m + 1) / n
    low = min(low_uniform, t_min - gap)
    high = max(high_uniform, t_max + gap)
    problems = []
    floor_low = gap * (m - 1) if m > 1 else 0.0
    ceil_high = 1 - gap * (n - m - 1) if n - m - 1 > 0 else 1.0
    if low < floor_low or high > ceil_high:
        problems.append(
            f"plate {plate_id}: its openings span {t_min * height:.1f}..{t_max * height:.1f} mm of its "
            f"{height:.1f} mm height; they cannot lie in the middle strips with {gap * height:.1f} mm to spare"
        )
        low = max(low, floor_low)
        high = min(high, ceil_high)
    fractions = []
    for k in range(1, m - 1 + 1):  # f_1..f_{m-1}: share [0, low] evenly
        fractions.append(low * k / (m - 1) if m > 1 else 0.0)
    if m > 1:
        fractions[-1] = low
    fractions.append((low + high) / 2)  # f_m between the middle strips
    upper = n - m - 1
    for k in range(1, upper + 1):  # f_{m+1}..f_{n-1}: share [high, 1]
        fractions.append(high + (1 - high) * (k - 1) / upper)
    fractions = tuple(float(f) for f in fractions)
    stiffeners = _virtual_stiffeners(st, strip / length, gap * height / length)
    stiffeners = _snap_to_features(stiffeners, features, 3 * tolerance / length, st)
    spans = tuple((float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max()))
                  for p in st)
    s_a = min([sp[0] for sp in spans] + list(stiffeners))
    s_b = max([sp[1] for sp in spans] + list(stiffeners))
    inner = ((s_a, fractions), (s_b, fractions)) if 0 < s_a < s_b < 1 else ()
    return WebLayout(fractions, stiffeners, True, height, tuple(problems), hole_spans=spans, gap=gap,
                     inner_knots=inner, length=length)


def _snap_to_features(positions, features, reach: float, st) -> tuple[float, ...]:
    if not features:
        return positions
    spans = [(float(p[:, 0].min()), float(p[:, 0].max())) for p in st]
    out = []
    for s in positions:
        near = min(features, key=lambda f: abs(f - s))
        if abs(near - s) <= reach and not any(lo <= near <= hi for lo, hi in spans):
            s = near
        out.append(s)
    return tuple(sorted(set(out)))


def _virtual_stiffeners(st: list[np.ndarray], margin: float, min_gap: float) -> tuple[float, ...]:
    spans = sorted((float(p[:, 0].min()), float(p[:, 0].max())) for p in st)
    # merge openings that overlap along the length
    merged: list[list[float]] = []
    for lo, hi in spans:
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    positions: list[float] = []
    for i, (lo, hi) in enumerate(merged):
        left = lo - margin
        if i > 0:
            prev_hi = merged[i - 1][1]
            if left <= prev_hi + margin:  # too close to the previous opening's stiffener
                left = (prev_hi + lo) / 2
                if positions and abs(positions[-1] - left) < 1e-9:
                    left = None
                elif positions and positions[-1] > prev_hi:
                    positions.pop()  # replace the previous right stiffener by the shared one
        if left is not None and left > min_gap and (lo - left) >= min_gap:
            positions.append(left)
        right = hi + margin
        if i + 1 < len(merged) and right >= merged[i + 1][0] - margin:
            continue  # the next opening places the shared stiffener
        if right < 1 - min_gap:
            positions.append(right)
    return tuple(sorted(set(round(p, 9) for p in positions)))


def web_layout(plate: Plate, corners: np.ndarray, n: int, tolerance: float,
               points: np.ndarray | None = None, segments: np.ndarray | None = None,
               point_index: BoxIndex | None = None, segment_index: BoxIndex | None = None) -> WebLayout:
    """`points`: all model points, so that virtual stiffeners can meet the corners of
    plates that end on the web's long edges; `segments` (k, 2, 3): the plates' sides,
    rods and lines, whose crossings with the long edges are contacts too (`crossing_segments`).
    `point_index`, `segment_index`: their `BoxIndex`es (`point_boxes`, `segment_boxes`),
    so that a web looks at what is near it only."""
    from ..geom import local_frame

    frame = local_frame(corners)
    c, _ = oriented_corners(corners)
    openings = opening_points_3d(corners, frame, plate)
    features = long_edge_features(c, points, tolerance, point_index) if (points is not None and openings) else ()
    lay = layout(c, openings, n, tolerance, plate.id, features)
    if points is not None:
        contacts = contact_points(c, points, tolerance, point_index)
        if segments is not None:
            contacts = tuple(sorted(set(contacts) | set(side_crossings(c, segments, tolerance, segment_index))))
        lay = replace(lay, contacts=contacts)
    return lay


def point_boxes(points: np.ndarray) -> BoxIndex:
    return BoxIndex(points, points)


def segment_boxes(segments: np.ndarray) -> BoxIndex:
    return BoxIndex(segments.min(axis=1), segments.max(axis=1))


def _points_within(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, index: BoxIndex | None) -> np.ndarray:
    if index is None:
        return points[np.all((points >= lo) & (points <= hi), axis=1)]
    return points[index.near(lo, hi)]


def crossing_segments(model) -> np.ndarray:
    """(k, 2, 3): every side of every plate's corner loop, every rod and every imprint
    line: the segments whose crossings with a web's long edges become vertices there."""
    out = []
    for ident in sorted(model.plates):
        loop = [model.points[p].xyz for p in model.plates[ident].corners]
        out += [(a, b) for a, b in zip(loop, loop[1:] + loop[:1])]
    for items in (model.rods, model.lines):
        out += [(model.points[items[i].points[0]].xyz, model.points[items[i].points[1]].xyz) for i in sorted(items)]
    return np.array(out, dtype=float).reshape(-1, 2, 3)


def side_crossings(c: np.ndarray, segments: np.ndarray, tolerance: float,
                   index: BoxIndex | None = None) -> list[tuple[float, float]]:
    """(s, t) where plate sides, rods or lines cross the web's long edges (t = 0 or 1)
    away from its ends: where the fuse will put a vertex on them though no input point
    is there (an overlapping flange's side, a stiffener running across the web's foot)."""
    out = []
    length = min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3]))
    eps = tolerance / max(length, 1e-9)
    for t, (a, b) in ((0.0, (c[0], c[1])), (1.0, (c[3], c[2]))):
        lo, hi = np.minimum(a, b) - tolerance, np.maximum(a, b) + tolerance
        if index is None:
            near = segments[np.all(segments.max(axis=1) >= lo, axis=1) & np.all(segments.min(axis=1) <= hi, axis=1)]
        else:
            near = segments[index.near(lo, hi)]
        if len(near) == 0:
            continue
        d1 = b - a
        p, d2 = near[:, 0], near[:, 1] - near[:, 0]
        cross = np.cross(d1, d2)
        denominator = _row_dots(cross, cross)
        across = denominator > 1e-12 * float(d1 @ d1) * _row_dots(d2, d2)  # else parallel: along the edge
        p, d2, cross, denominator = p[across], d2[across], cross[across], denominator[across]
        r = p - a
        u = _row_dots(np.cross(r, d2), cross) / denominator
        v = _row_dots(np.cross(r, d1), cross) / denominator
        between = (a + u[:, None] * d1) - (p + v[:, None] * d2)
        gap = np.sqrt(_row_dots(between, between))
        for k in np.flatnonzero((gap <= tolerance) & (eps < u) & (u < 1 - eps) & (-eps <= v) & (v <= 1 + eps)):
            out.append((round(float(u[k]), 9), t))
    return out


def _row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row by row `a[i] @ b[i]`, rounded as that dot is (not as a sum of products would be)."""
    return (a[:, None, :] @ b[:, :, None])[:, 0, 0]


def contact_points(c: np.ndarray, points: np.ndarray, tolerance: float,
                   index: BoxIndex | None = None) -> tuple[tuple[float, float], ...]:
    """(s, t) of the points within `tolerance` of the web's plane and inside its outline,
    those on its end edges left out, sorted."""
    if len(points) == 0:
        return ()
    near = _points_within(points, c.min(axis=0) - tolerance, c.max(axis=0) + tolerance, index)
    normal = cross3(c[1] - c[0], c[3] - c[0])
    normal /= np.linalg.norm(normal)
    near = near[np.abs((near - c[0]) @ normal) <= tolerance]
    if len(near) == 0:
        return ()
    st = web_parameters(c, near)
    length = min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3]))
    height = min(np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[2] - c[1]))
    eps_s, eps_t = tolerance / length, tolerance / height
    inside = (st[:, 0] >= -eps_s) & (st[:, 0] <= 1 + eps_s) & (st[:, 1] >= -eps_t) & (st[:, 1] <= 1 + eps_t)
    at_end = (st[:, 0] <= eps_s) | (st[:, 0] >= 1 - eps_s)
    keep = inside & ~at_end  # the end edges are the web's own boundary
    return tuple(sorted({(round(float(s), 9), round(float(t), 9)) for s, t in np.clip(st[keep], 0.0, 1.0)}))


CUT_MARGIN = 1.5
"""Cuts beside a junction lie this many strip heights from it, and no cut nearer than
that to another. Measured on G1, G2, W1 (cross-sections exact; eta_bar, xi): 1.0 gave
111/132, 110/184, 68/70 but G2's |T| above 1.3 x the paper's Table 1; 2.0 gave 122/132,
96/184, 66/70 and W1's eta_bar and xi below what they were; 1.5 gave 122/132, 102/184,
68/70 with no eta_bar, xi or tau lower."""


def junction_cuts(lay: WebLayout, contacts, junctions, tolerance: float) -> tuple[float, ...]:
    """Where to cut the web across its height (`WebLayout.cuts`).

    `contacts`: (s, t) of points of other structure in the web; those on a long edge get
    a cut through them (the strip there then has single edges on both long sides). Each
    cluster of `junctions` (s of where other webs meet or cross this one), of contacts
    inside the height and of long-edge contacts too near another cut for their own, gets
    a cut `CUT_MARGIN` strip heights before and after it. A cut closer than that to an
    end, another cut or a virtual stiffener, or within reach
    of an opening, is left out.
    """
    length = max(lay.length, 1e-9)
    strip = lay.strip_height
    margin = CUT_MARGIN * strip / length
    min_gap = CUT_MARGIN * strip / length
    eps_t = max(tolerance / max(lay.height, 1e-9), 1e-6)
    keep_out = _Spans([(lo - lay.gap * lay.height / length - min_gap, hi + lay.gap * lay.height / length + min_gap)
                       for lo, hi, _, _ in lay.hole_spans])
    taken = _Positions([0.0, 1.0] + list(lay.stiffeners))  # the ends, the stiffeners and the cuts
    across = _Positions(lay.stiffeners)  # the stiffeners and the cuts
    out: list[float] = []

    def accept(s: float, end_gap: float = min_gap) -> bool:
        """Whether the cut at s is kept, or one there already; False when it is too near."""
        if not end_gap <= s <= 1 - end_gap or keep_out.holds(s):
            return True
        if taken.distance(s) <= 1e-9:
            return True
        if across.distance(s) >= min_gap - 1e-9 and min(s, 1 - s) >= end_gap - 1e-9:
            taken.add(s)
            across.add(s)
            out.append(round(float(s), 9))
            return True
        return False

    crowded = []  # points on a long edge too near a cut for one of their own
    for s, t in sorted(contacts):  # a point on a long edge near an end: the end cell may be short
        if (t <= eps_t or t >= 1 - eps_t) and not accept(s, 0.5 * strip / length):
            crowded.append(s)
    inner = sorted([s for s, t in contacts if eps_t < t < 1 - eps_t] + list(junctions) + crowded)
    clusters: list[list[float]] = []
    for s in inner:
        if clusters and s - clusters[-1][1] <= 2 * margin:
            clusters[-1][1] = s
        else:
            clusters.append([s, s])
    for lo, hi in clusters:
        # a cut already within two strip heights bounds the cell as well
        if not taken.any_within(lo - 2 * margin, lo - min_gap):
            accept(lo - margin)
        if not taken.any_within(hi + min_gap, hi + 2 * margin):
            accept(hi + margin)
    return tuple(sorted(out))


class _Positions:
    """Positions along a web, kept sorted, so that a long web's many cuts are not each
    compared with all the others: the nearest on either side gives the least distance
    (a float difference grows with the gap, so no farther one is nearer)."""

    def __init__(self, values):
        self.values = sorted(values)

    def add(self, s: float) -> None:
        bisect.insort(self.values, s)

    def distance(self, s: float) -> float:
        """min |s - x| over the positions x; infinite when there are none."""
        k = bisect.bisect_left(self.values, s)
        return min((abs(s - self.values[j]) for j in (k - 1, k) if 0 <= j < len(self.values)), default=math.inf)

    def any_within(self, lo: float, hi: float) -> bool:
        k = bisect.bisect_left(self.values, lo)
        return k < len(self.values) and self.values[k] <= hi


class _Spans:
    """Intervals (lo, hi), answering whether any holds s without testing each."""

    def __init__(self, spans):
        spans = sorted(spans)
        self.lows = [lo for lo, _ in spans]
        self.reach = list(accumulate((hi for _, hi in spans), max))  # the farthest hi of those starting by lo

    def holds(self, s: float) -> bool:
        k = bisect.bisect_right(self.lows, s)
        return k > 0 and self.reach[k - 1] >= s


def long_edge_features(c: np.ndarray, points: np.ndarray, tolerance: float,
                       index: BoxIndex | None = None) -> tuple[float, ...]:
    """Positions s (0..1) of the points lying on the web's bottom or top edge."""
    out = []
    for a, b in ((c[0], c[1]), (c[3], c[2])):
        ab = b - a
        near = _points_within(points, np.minimum(a, b) - tolerance, np.maximum(a, b) + tolerance, index)
        if len(near) == 0:
            continue
        t = np.clip(((near - a) @ ab) / (ab @ ab), 0, 1)
        d = np.linalg.norm(near - (a + t[:, None] * ab), axis=1)
        out += [float(x) for x in t[(d <= tolerance) & (t > 1e-6) & (t < 1 - 1e-6)]]
    return tuple(sorted(set(round(x, 12) for x in out)))


def web_pieces(plate: Plate, corners: np.ndarray, thickness: float, n: int, tolerance: float,
               lay: WebLayout | None = None) -> tuple[list[Piece], WebLayout]:
    """A web as one argument of the general fuse: its face (with openings) already split
    into strips by its n-1 split lines and its virtual stiffeners.

    The split is a small exact fuse of the web's own shapes (our construction, no
    tolerance); the strips then enter the one general fuse as one compound sharing
    their edges, so the big fuse never compares a web's strips with each other.
    """
    from ..geom import local_frame
    from .faces import Piece, edge, face_with_openings
    from .fuse import compound, general_fuse_shapes

    frame = local_frame(corners)  # the openings' frame follows the input corner order
    c, _ = oriented_corners(corners)
    if lay is None:
        lay = layout(c, opening_points_3d(corners, frame, plate), n, tolerance, plate.id)
    kept = not lay.resplit and lay.end_fractions is None
    legacy = plate.legacy_strips if (len(plate.legacy_strips) == n and kept) else ()
    outline = np.array([web_point(c, 0, 0), web_point(c, 1, 0), web_point(c, 1, 1), web_point(c, 0, 1)])
    face = face_with_openings(outline, corners, frame, plate.openings)
    splits = []
    for k in range(n - 1):
        knots = [(s_k, f[k]) for s_k, f in lay.knots]
        for (s0, f0), (s1, f1) in zip(knots, knots[1:]):
            splits.append(edge(web_point(c, s0, f0), web_point(c, s1, f1)))
    across = lay.stiffeners + lay.cuts
    stiffeners = [edge(web_point(c, s, 0.0), web_point(c, s, 1.0)) for s in across]
    if lay.end_fractions is not None:
        heights = tuple(0.5 * (a + b) * lay.height for a, b in zip(lay.ratios, lay.ratios_end))
    else:
        heights = tuple(r * lay.height for r in lay.ratios)
    between = section_lines(across, lay.hole_spans) if len(plate.openings) >= SECTIONED_FROM_OPENINGS else []
    if between:
        local = split_in_sections(face, splits, stiffeners, between)
    else:
        local = general_fuse_shapes([face] + splits + stiffeners, 0.0, parallel=False)
    strips = local.images(face)
    piece = Piece(
        compound(strips), "face", ("plate", plate.id), "web_strip",
        thickness=thickness, web=plate.id, strip_heights=heights, short_edges=[(outline[1], outline[2]), (outline[3], outline[0])],
        source_plates=(plate.id,), legacy_strips=legacy, original=face, local=local, faces=strips,
        split_edges=splits, stiffener_edges=stiffeners,
    )
    return [piece], lay


SECTIONED_FROM_OPENINGS = 8
"""A web with at least this many openings is split in sections (`split_in_sections`)."""


def section_lines(lines: tuple[float, ...], hole_spans) -> list[int]:
    """Which of the lines across the height (positions s) cut a web into sections of about
    one opening each: in each gap between two openings along the web, the line nearest
    the middle of the gap that touches neither opening."""
    spans = sorted((lo, hi) for lo, hi, _, _ in hole_spans)
    chosen = []
    for (_, end), (start, _) in zip(spans, spans[1:]):
        inside = [i for i, s in enumerate(lines) if end + 1e-9 < s < start - 1e-9]
        if inside:
            middle = 0.5 * (end + start)
            chosen.append(min(inside, key=lambda i: (abs(lines[i] - middle), i)))
    return sorted(set(chosen))


def split_in_sections(face, splits: list, lines: list, between: list[int]) -> "SplitInSteps":
    """A long web with many openings split in two steps: its face cut into sections by the
    lines `between` (one opening each), then the sections, one argument sharing their
    edges, split by the split lines and the other lines. The strips are those of the split
    in one step, but OCCT's face builder, which in one step tests every hole of the face
    against every piece it cuts (openings x lines: a girder's split grew as its length
    squared), meets one opening at a time: 390 -> 128 ms for a girder of the 30 x 30
    grid (31 openings, 92 lines), 96 -> 66 ms for one of the 15 x 15 grid's."""
    from .fuse import SplitInSteps, compound, general_fuse_shapes

    first = general_fuse_shapes([face] + [lines[i] for i in between], 0.0, parallel=False)
    cutting = set(between)
    others = [line for i, line in enumerate(lines) if i not in cutting]
    second = general_fuse_shapes([compound(first.images(face))] + splits + others, 0.0, parallel=False)
    return SplitInSteps(first, second)


NARROW_PLATE_STRIPS = 3.0
"""A plate along a web's long edge counts as narrow (a flange) up to this many of the
web's strip heights wide; the web's cuts are carried across it."""


def flange_cuts(model, layouts: dict[int, WebLayout]) -> list[Piece]:
    """Edges carrying each web cut (`WebLayout.cuts`) and each virtual stiffener (beside an
    opening) on across the narrow plates along the web's long edges (flanges): from side
    to side of a flange centred on the web's foot, from the web's edge to the far side of
    a half-flange beside it. A cut ends on a long edge at a node the flange has to have
    too, and a flange is a strip one or two elements wide whose sides must match; with
    the cut across it, each piece of the flange is four-sided with one edge on the web
    side, as long as the web's piece below it, so it can be meshed structured (uncut,
    deck_panel's half-flanges were free-meshed round web sides split 120 / 86 / 100 mm).
    Pieces of kind "web_cut", one per flange crossed, in plate order."""
    from ..geom import corners_array, is_warped
    from .faces import Piece, edge

    plates = []
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        corners = corners_array(model, plate)
        if plate.kind == "web" or plate.openings or len(corners) != 4 or is_warped(corners):
            continue
        normal = cross3(corners[1] - corners[0], corners[3] - corners[0])
        plates.append((ident, corners, normal / np.linalg.norm(normal)))  # once, not per cut that looks
    if not plates:
        return []
    tol = model.tolerance
    boxes = BoxIndex(np.array([c.min(axis=0) for _, c, _ in plates]) - tol,
                     np.array([c.max(axis=0) for _, c, _ in plates]) + tol)
    out = []
    for web_id in sorted(layouts):
        lay = layouts[web_id]
        across = tuple(sorted(set(lay.cuts) | set(lay.stiffeners)))
        if not across:
            continue
        web = model.plates[web_id]
        c, _ = oriented_corners(corners_array(model, web))
        web_normal = cross3(c[1] - c[0], c[3] - c[0])
        web_normal /= np.linalg.norm(web_normal)
        reach = NARROW_PLATE_STRIPS * lay.strip_height
        near_meet = tol / max(lay.length, 1e-9)
        for s in across:
            if any(abs(s - m) <= near_meet for m in lay.meets):
                continue  # where another web meets it: that web's own edges run across there
            for t in (0.0, 1.0):
                p = web_point(c, s, t)
                for k in boxes.near(p, p):
                    ident, corners, normal = plates[k]
                    ends = _across(corners, normal, p, web_normal, reach, tol)
                    if ends is not None:
                        out.append(Piece(edge(*ends), "web_cut", ("plate", web_id)))
    return out


def _across(corners: np.ndarray, normal: np.ndarray, p: np.ndarray, web_normal: np.ndarray, reach: float, tol: float):
    """The ends of the cut across a narrow four-cornered plate at `p`: from `p` on one of
    its sides to the point across, perpendicular to that side in the plate's plane; or,
    where `p` lies inside the plate (a flange centred on the web's foot), from side to
    side through `p`, square to the web. None where the plate lies in the web's plane,
    `p` is at a corner, or the plate is wider than `reach` on either side of `p`.
    `normal`: the plate's unit normal."""
    if abs(float(normal @ web_normal)) > 0.999 or abs(float((p - corners[0]) @ normal)) > tol:
        return None
    on_side = _from_side(corners, normal, p, reach, tol)
    if on_side is not False:
        return None if on_side is None else (p, on_side)
    return _through(corners, normal, p, web_normal, reach, tol)


def _through(corners: np.ndarray, normal: np.ndarray, p: np.ndarray, web_normal: np.ndarray,
             reach: float, tol: float):
    """Both ends of the line through `p` (inside the plate) square to the web, in the plate's plane."""
    direction = web_normal - float(web_normal @ normal) * normal
    if np.linalg.norm(direction) < 1e-9:
        return None
    direction = direction / np.linalg.norm(direction)
    hits = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        ab = b - a
        denominator = float(cross3(direction, ab) @ normal)
        if abs(denominator) < 1e-12:
            continue
        w = float(cross3(a - p, ab) @ normal) / denominator
        u = float(cross3(a - p, direction) @ normal) / denominator
        if -1e-9 <= u <= 1 + 1e-9:
            hits.append(w)
    below = [w for w in hits if w < -tol]
    above = [w for w in hits if w > tol]
    if not below or not above or -max(below) > reach or min(above) > reach:
        return None
    return p + max(below) * direction, p + min(above) * direction


def _from_side(corners: np.ndarray, normal: np.ndarray, p: np.ndarray, reach: float, tol: float):
    """The point across the plate from `p` on one of its sides; None when there is none
    (at a corner, too wide); False when `p` is on no side."""
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        ab = b - a
        u = float((p - a) @ ab / (ab @ ab))
        if not (0.0 < u < 1.0) or np.linalg.norm(a + u * ab - p) > tol:
            continue
        if min(u, 1 - u) * np.linalg.norm(ab) <= tol:
            return None  # at a corner: nothing to carry across
        inward = cross3(normal, ab)
        inward /= np.linalg.norm(inward)
        centre = corners.mean(axis=0)
        if (centre - p) @ inward < 0:
            inward = -inward
        d, e = corners[(k + 2) % 4], corners[(k + 3) % 4]  # the opposite side, d -> e
        de = e - d
        denominator = float(cross3(inward, de) @ normal)
        if abs(denominator) < 1e-12:
            return None
        w = float(cross3(d - p, de) @ normal) / denominator
        if not (tol < w <= reach):
            return None
        q = p + w * inward
        v = float((q - d) @ de / (de @ de))
        return q if -1e-9 <= v <= 1 + 1e-9 else None
    return False
