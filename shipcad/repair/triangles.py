"""Preconditioning of triangular plates: three quads instead of one triangle.

A triangle cannot be paved with quads near 90 degrees without three irregular nodes,
and a free quad mesh of one puts them where its fronts happen to meet. Cut from its
incentre to the three points where the incircle touches its sides, it becomes three
four-sided faces, each with two right-angled corners (at the touching points) and the
plate's own corner: the mesher then paves three kites. Measured with gmsh's
Frontal-Delaunay for quads on W1's 1319 x 1115 x 1046 mm triangle (53 mm elements),
quads within 10 degrees of square 32% -> 52%, median worst-angle deviation 16 -> 9
degrees; on the whole of W1 xi 69.1 -> 71.4 (see `INRADIUS_SIZES` for G1).
"""
from __future__ import annotations

import numpy as np

from ..model import Model
from .faces import Piece, edge

INRADIUS_SIZES = 1.5
"""A triangle is cut only when its incircle's radius is at least this many target
element sizes: G1's 400 x 400 mm brackets (radius 1.04 sizes) cut into kites about
one element across came out with 11.3 degree triangles (min angle 18.4 -> 11.3);
measured G1 / W1 eta_bar 96.93 / 91.84 at 1.0, 96.97 / 91.96 at 1.5, 96.97 / 91.74 at 2.0."""


def incircle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float, list[np.ndarray]]:
    """Incentre, inradius and the touching points on the sides ab, bc, ca."""
    la, lb, lc = np.linalg.norm(b - c), np.linalg.norm(c - a), np.linalg.norm(a - b)
    perimeter = la + lb + lc
    centre = (la * a + lb * b + lc * c) / perimeter
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    feet = []
    for p, q in ((a, b), (b, c), (c, a)):
        d = q - p
        feet.append(p + float((centre - p) @ d) / float(d @ d) * d)
    return centre, 2.0 * area / perimeter, feet


def triangle_splits(model: Model) -> list[Piece]:
    """The three cuts of every plain triangular plate (no openings, not a web) whose
    incircle's radius is at least `INRADIUS_SIZES` target sizes (and ten tolerances), in
    plate order; pieces of kind "triangle_split"."""
    size = model.hints.target_size or 0.0
    least = max(INRADIUS_SIZES * size, 10.0 * model.tolerance)
    out = []
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if len(plate.corners) != 3 or plate.openings or plate.kind == "web":
            continue
        a, b, c = (np.asarray(model.points[k].xyz, dtype=float) for k in plate.corners)
        centre, radius, feet = incircle(a, b, c)
        if radius < least:
            continue
        out += [Piece(edge(centre, foot), "triangle_split", ("plate", ident)) for foot in feet]
    return out
