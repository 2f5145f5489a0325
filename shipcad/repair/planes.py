"""The planes of the flat plates, so that snapping a corner keeps its plates flat.

A four-cornered plate is flat when its fourth corner lies on the plane of the other
three (`geom.is_warped`); a flat plate becomes a planar face, which the web cuts
(`webs.flange_cuts`) cross, a warped one a bilinear patch, which they skip. Moving one
corner of a flat plate by 1 mm across its plane warps it by 1 mm, and its faces then
keep that much edge tolerance through the fuse and the STEP. So where the snap moves a
point, it moves it along the planes of the flat plates the point is a corner of.
"""
from __future__ import annotations

import numpy as np

from ..geom import PLANARITY_TOLERANCE, off_plane_distance

Plane = tuple[np.ndarray, float]
"""(unit normal, offset): the points x with normal @ x == offset."""

ON_PLANES = 1e-6
"""A point meets a set of planes when it is this close (mm) to each of them."""


def warp(corners: np.ndarray) -> float:
    """How far (mm) a plate's corners are from one plane: 0 for a triangle, the fourth
    corner's distance from the plane of the first three for a quad (`geom.is_warped`),
    the largest distance from the best plane beyond."""
    if len(corners) < 4:
        return 0.0
    if len(corners) == 4:
        return off_plane_distance(corners)
    centre = corners.mean(axis=0)
    normal = np.linalg.svd(corners - centre)[2][2]
    return float(np.abs((corners - centre) @ normal).max())


def flat_plate_planes(model) -> dict[int, Plane]:
    """Plate id -> its plane, for every flat plate of four or more corners (a triangle
    is flat wherever its corners go: it has no plane to keep)."""
    planes = {}
    for ident in sorted(model.plates):
        corners = np.array([model.points[c].xyz for c in model.plates[ident].corners], dtype=float)
        if len(corners) < 4 or warp(corners) > PLANARITY_TOLERANCE:
            continue
        centre = corners.mean(axis=0)
        normal = np.linalg.svd(corners - centre)[2][2]
        planes[ident] = (normal, float(normal @ centre))
    return planes


def plates_by_point(model, plate_ids) -> dict[int, list[int]]:
    """Point id -> the plates among `plate_ids` it is a corner of, in id order."""
    out: dict[int, list[int]] = {}
    for ident in sorted(plate_ids):
        for c in model.plates[ident].corners:
            out.setdefault(c, []).append(ident)
    return out


def nearest_on_planes(x: np.ndarray, planes: list[Plane]) -> np.ndarray | None:
    """The point nearest `x` that lies on every plane; None where they do not meet (or
    meet nowhere near: the caller bounds the move)."""
    if not planes:
        return x
    normals = np.array([n for n, _ in planes])
    gaps = np.array([d - float(n @ x) for n, d in planes])
    move = np.linalg.lstsq(normals, gaps, rcond=1e-9)[0]
    if np.abs(normals @ move - gaps).max() > ON_PLANES:
        return None
    return x + move
