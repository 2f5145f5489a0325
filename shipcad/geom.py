"""Plain numpy geometry of the model (no kernel): frames, planarity, outline quality."""
from __future__ import annotations

import functools
import math

import numpy as np

from .model import Opening

PLANARITY_TOLERANCE = 1e-3
"""A 4-corner plate whose 4th corner is further than this (mm) off the plane of the
first three is warped and becomes one bilinear patch."""


def cross3(a, b) -> np.ndarray:
    """`np.cross` of two 3-vectors, the same numbers (a1 b2 - a2 b1, a2 b0 - a0 b2,
    a0 b1 - a1 b0, each product rounded, then the difference) without its general
    machinery, which took a third of validating the 30 x 30 grid's 2,881 plates."""
    a0, a1, a2 = np.asarray(a).tolist()
    b0, b1, b2 = np.asarray(b).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def corners_array(model, plate) -> np.ndarray:
    return np.array([model.points[c].xyz for c in plate.corners], dtype=float)


def off_plane_distance(corners: np.ndarray) -> float:
    """Distance of the 4th corner from the plane of the first three (0 for triangles)."""
    if len(corners) < 4:
        return 0.0
    normal = cross3(corners[1] - corners[0], corners[2] - corners[0])
    norm = np.linalg.norm(normal)
    if norm == 0:
        return 0.0
    return float(abs(np.dot(corners[3] - corners[0], normal / norm)))


def is_warped(corners: np.ndarray) -> bool:
    return off_plane_distance(corners) > PLANARITY_TOLERANCE


def polygon_area(corners: np.ndarray) -> float:
    """Area of a planar polygon, or of the bilinear patch through 4 warped corners."""
    if len(corners) == 4 and is_warped(corners):
        return bilinear_area(corners)
    total = np.zeros(3)
    for i in range(1, len(corners) - 1):
        total += cross3(corners[i] - corners[0], corners[i + 1] - corners[0])
    return float(np.linalg.norm(total) / 2)


def bilinear_point(corners: np.ndarray, s, t):
    p0, p1, p2, p3 = corners
    s = np.asarray(s)[..., None]
    t = np.asarray(t)[..., None]
    return (1 - s) * (1 - t) * p0 + s * (1 - t) * p1 + s * t * p2 + (1 - s) * t * p3


def bilinear_area(corners: np.ndarray, n: int = 24) -> float:
    """Area of the bilinear patch p(s,t) by Gauss-Legendre quadrature."""
    x, w = np.polynomial.legendre.leggauss(n)
    s = (x + 1) / 2
    S, T = np.meshgrid(s, s, indexing="ij")
    W = np.outer(w, w) / 4
    p0, p1, p2, p3 = corners
    ds = (1 - T)[..., None] * (p1 - p0) + T[..., None] * (p2 - p3)
    dt = (1 - S)[..., None] * (p3 - p0) + S[..., None] * (p2 - p1)
    return float(np.sum(W * np.linalg.norm(np.cross(ds, dt), axis=-1)))


def local_frame(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Origin, u, v, normal of a plate's opening frame.

    Origin at corner 0, u along corner0->corner1, v in the plate's plane towards the
    last corner, perpendicular to u (the frames have a right angle at corner 0).
    """
    origin = corners[0]
    u = corners[1] - origin
    u = u / np.linalg.norm(u)
    towards_last = corners[-1] - origin
    normal = cross3(u, towards_last)
    normal = normal / np.linalg.norm(normal)
    v = cross3(normal, u)
    return origin, u, v, normal


def to_local(points: np.ndarray, frame) -> np.ndarray:
    origin, u, v, _ = frame
    rel = np.atleast_2d(points) - origin
    return np.stack([rel @ u, rel @ v], axis=-1)


def outline_eta(corners: np.ndarray) -> float | None:
    """The paper's quad quality of a 4-corner outline (None for triangles), as `metrics`
    scores a quad element: the meshing order ranks faces by the measure the mesh is judged by."""
    if len(corners) != 4:
        return None
    from metrics import quad_eta

    return float(quad_eta(np.asarray(corners, dtype=float), np.array([[0, 1, 2, 3]]))[0])


def opening_outline_2d(opening: Opening, samples_per_arc: int = 16) -> np.ndarray:
    """A polyline approximation of an opening in plate-local (u, v) coordinates."""
    a, b, r = opening.a, opening.b, opening.r
    pts = []
    if r == 0:
        pts = [(-a / 2, -b / 2), (a / 2, -b / 2), (a / 2, b / 2), (-a / 2, b / 2)]
    else:
        cos, sin = _arc_samples(samples_per_arc)
        per_arc = samples_per_arc + 1
        cx = np.repeat(np.array([a / 2, a / 2, -a / 2, -a / 2]), per_arc)
        cy = np.repeat(np.array([-b / 2, b / 2, b / 2, -b / 2]), per_arc)
        pts = np.stack([cx + r * cos, cy + r * sin], axis=1)  # each point's `c + r * cos` as one float would
    pts = np.array(pts)
    c, s = math.cos(math.radians(opening.phi)), math.sin(math.radians(opening.phi))
    rot = np.array([[c, -s], [s, c]])
    return pts @ rot.T + np.array([opening.x, opening.y])


@functools.lru_cache(maxsize=8)
def _arc_samples(samples_per_arc: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the outline's angles, the four rounded corners' in turn: the same for
    every opening (the 30 x 30 grid's preparation draws 3,720 outlines of 260 points)."""
    angles = [-math.pi / 2 + k * math.pi / 2 + j * (math.pi / 2) / samples_per_arc
              for k in range(4) for j in range(samples_per_arc + 1)]
    cos, sin = np.array([math.cos(x) for x in angles]), np.array([math.sin(x) for x in angles])
    cos.setflags(write=False)
    sin.setflags(write=False)
    return cos, sin


def opening_area(opening: Opening) -> float:
    a, b, r = opening.a, opening.b, opening.r
    return a * b + 2 * r * (a + b) + math.pi * r * r


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of many 2D points against one polygon (vectorised)."""
    pts = np.atleast_2d(points)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x1, y1 = polygon[:, 0], polygon[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    straddles = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    return np.sum(straddles & (xc > x), axis=1) % 2 == 1


def point_in_polygon(point: np.ndarray, polygon: np.ndarray) -> bool:
    return bool(points_in_polygon(np.asarray(point)[None, :], polygon)[0])


def segments_cross(p1, p2, q1, q2) -> bool:
    """Proper crossing of two 2D segments (touching at ends does not count)."""

    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return d1 * d2 < 0 and d3 * d4 < 0


def distance_point_to_polygon(point: np.ndarray, corners: np.ndarray) -> float:
    """Distance from a 3D point to a planar polygon (or a warped quad, approximately)."""
    if len(corners) == 4 and is_warped(corners):
        s = np.linspace(0, 1, 41)
        S, T = np.meshgrid(s, s)
        grid = bilinear_point(corners, S.ravel(), T.ravel())
        return float(np.min(np.linalg.norm(grid - point, axis=1)))
    frame = local_frame(corners)
    origin, u, v, normal = frame
    uv = to_local(point, frame)[0]
    height = abs(float(np.dot(point - origin, normal)))
    poly = to_local(corners, frame)
    if point_in_polygon(uv, poly):
        return height
    best = math.inf
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        ab = b - a
        t = np.clip(np.dot(uv - a, ab) / np.dot(ab, ab), 0, 1)
        best = min(best, float(np.linalg.norm(uv - (a + t * ab))))
    return math.hypot(best, height)


def distance_point_to_segment(point, a, b) -> float:
    ab = b - a
    denom = float(np.dot(ab, ab))
    t = 0.0 if denom == 0 else float(np.clip(np.dot(point - a, ab) / denom, 0, 1))
    return float(np.linalg.norm(point - (a + t * ab)))


def clip_convex(polygon: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """The part of a 2D polygon inside a convex one (Sutherland-Hodgman)."""
    out = polygon
    orientation = np.sign(_signed_area(convex)) or 1.0
    for i in range(len(convex)):
        a, b = convex[i], convex[(i + 1) % len(convex)]
        if len(out) == 0:
            break
        side = orientation * ((b[0] - a[0]) * (out[:, 1] - a[1]) - (b[1] - a[1]) * (out[:, 0] - a[0]))
        kept = []
        for j in range(len(out)):
            p, q = out[j], out[(j + 1) % len(out)]
            sp, sq = side[j], side[(j + 1) % len(out)]
            if sp >= 0:
                kept.append(p)
            if (sp >= 0) != (sq >= 0):
                kept.append(p + (q - p) * (sp / (sp - sq)))
        out = np.array(kept) if kept else np.zeros((0, 2))
    return out


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def opening_area_in(opening: Opening, outline_2d: np.ndarray) -> float:
    """Area of an opening that lies inside its plate's (convex, local 2D) outline."""
    hole = opening_outline_2d(opening, samples_per_arc=64)
    if points_in_polygon(hole, outline_2d).all():
        return opening_area(opening)
    return abs(_signed_area(clip_convex(hole, outline_2d)))
