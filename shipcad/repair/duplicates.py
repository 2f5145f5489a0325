"""Entities given twice: merged into one before any geometry is built.

A plate, rod, imprint line, response point or opening written twice is a usual
modelling slip: the copy may sit on renumbered points (within the tolerance of the
original's), and a plate's copy may run its corner loop from another corner or the
other way round. The entity with the smaller id survives (for openings of one plate:
the one listed first), so the order of the input never changes the result. Only
exact duplicates within the tolerance are merged here; plates that merely overlap
are left to the fuse.

Plain numpy (no geometry kernel): `validate` uses `find_duplicates` to predict the
merges as warnings.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..geom import corners_array, local_frame, opening_area_in, polygon_area, to_local
from ..model import Duplicate, Model, Opening
from .snap import close_pairs, point_classes


@dataclass(frozen=True)
class Found:
    """A duplicate and what to remove: `kind` "plate", "rod", "line", "response point"
    (`dropped` an id) or "opening" (`plate` its plate, `dropped` its 0-based index)."""

    kind: str
    dropped: int
    duplicate: Duplicate
    plate: int | None = None


def find_duplicates(model: Model) -> list[Found]:
    canon = point_classes(model)
    found = _plate_duplicates(model, canon)
    dropped_plates = {f.dropped for f in found}
    for kind, items in (("rod", model.rods), ("line", model.lines)):
        found += _segment_duplicates(model, canon, kind, items)
    found += _response_point_duplicates(model)
    for ident in sorted(model.plates):
        if ident not in dropped_plates:
            found += _opening_duplicates(model, model.plates[ident])
    return found


def merge_duplicates(model: Model) -> tuple[Model, list[Duplicate]]:
    """The model without its duplicates, and what was merged (the reader's merges first)."""
    found = find_duplicates(model)
    merged = list(model.duplicates) + [f.duplicate for f in found]
    if not found:
        return model, merged
    gone = {kind: {f.dropped for f in found if f.kind == kind} for kind in ("plate", "rod", "line", "response point")}
    plates = {i: p for i, p in model.plates.items() if i not in gone["plate"]}
    for ident in sorted({f.plate for f in found if f.kind == "opening"}):
        drop = {f.dropped for f in found if f.kind == "opening" and f.plate == ident}
        plate = plates[ident]
        plates[ident] = replace(plate, openings=tuple(o for k, o in enumerate(plate.openings) if k not in drop))
    model = replace(
        model,
        plates=plates,
        rods={i: r for i, r in model.rods.items() if i not in gone["rod"]},
        lines={i: line for i, line in model.lines.items() if i not in gone["line"]},
        response_points={i: r for i, r in model.response_points.items() if i not in gone["response point"]},
    )
    return model, merged


# --- plates -----------------------------------------------------------------------------

def _plate_duplicates(model: Model, canon: dict[int, int]) -> list[Found]:
    groups: dict[frozenset, list[int]] = {}
    for ident in sorted(model.plates):
        corners = model.plates[ident].corners
        if all(c in canon for c in corners):
            groups.setdefault(frozenset(canon[c] for c in corners), []).append(ident)
    found = []
    for ids in sorted(groups.values()):
        survivors: list[int] = []
        for ident in ids:
            kept = next((k for k in survivors if _same_plate(model, canon, k, ident)), None)
            if kept is None:
                survivors.append(ident)
                continue
            plate = model.plates[ident]
            found.append(Found("plate", ident, Duplicate(
                model.label("plate", ident), model.label("plate", kept),
                _plate_match_detail(model, canon, model.plates[kept], plate), plate_area(model, plate))))
    return found


def _same_plate(model: Model, canon, a_id: int, b_id: int) -> bool:
    a, b = model.plates[a_id], model.plates[b_id]
    if a.kind != b.kind or len(a.corners) != len(b.corners) or len(a.openings) != len(b.openings):
        return False
    if not a.openings:
        return True
    left = [_opening_in_space(model, a, o) for o in a.openings]
    right = [_opening_in_space(model, b, o) for o in b.openings]
    unmatched = list(range(len(right)))
    for o in left:
        k = next((k for k in unmatched if _same_hole(o, right[k], model.tolerance)), None)
        if k is None:
            return False
        unmatched.remove(k)
    return True


def _plate_match_detail(model: Model, canon, kept, dropped) -> str:
    a = [canon[c] for c in kept.corners]
    b = [canon[c] for c in dropped.corners]
    n = len(a)
    rotations = [a[k:] + a[:k] for k in range(n)]
    reversed_loop = b not in rotations
    if set(kept.corners) == set(dropped.corners):
        where = "same corners"
    else:
        where = _where(model, kept.corners, dropped.corners, canon, "corners")
    parts = [where + (", in reverse order" if reversed_loop else "")]
    if kept.thickness != dropped.thickness:
        parts.append(f"thickness {_mm(kept.thickness)} kept, {_mm(dropped.thickness)} dropped")
    return "; ".join(parts)


def _where(model: Model, kept_ids, dropped_ids, canon, what: str) -> str:
    """"same <what> at the same coordinates" or "<what> within 0.3 mm" (renumbered points)."""
    by_class = {canon[c]: c for c in kept_ids}
    gap = max(float(np.linalg.norm(np.subtract(model.xyz(c), model.xyz(by_class[canon[c]])))) for c in dropped_ids)
    if gap <= 1e-9:
        return f"same {what} at the same coordinates"
    return f"{what} within {gap:.3g} mm"


def _mm(thickness) -> str:
    return "none" if thickness is None else f"{thickness:g} mm"


def plate_area(model: Model, plate) -> float:
    """A plate's area minus its openings (as the repair report measures the input)."""
    corners = corners_array(model, plate)
    area = polygon_area(corners)
    if plate.openings:
        outline = to_local(corners, local_frame(corners))
        area -= sum(opening_area_in(o, outline) for o in plate.openings)
    return area


# --- openings ---------------------------------------------------------------------------

def _opening_in_space(model: Model, plate, opening: Opening):
    """An opening's centre and long axis in 3D (frames of different corner loops compare)."""
    origin, u, v, _ = local_frame(corners_array(model, plate))
    centre = origin + opening.x * u + opening.y * v
    phi = np.radians(opening.phi)
    axis = np.cos(phi) * u + np.sin(phi) * v
    return centre, axis, (opening.a, opening.b, opening.r)


def _same_hole(h1, h2, tol: float) -> bool:
    (c1, axis1, size1), (c2, axis2, size2) = h1, h2
    if np.linalg.norm(c1 - c2) > tol or any(abs(s - t) > tol for s, t in zip(size1, size2)):
        return False
    a, b, _ = size1
    if a == 0 and b == 0:  # a circle: no axis
        return True
    # a rounded rectangle, slot or rectangle is symmetric: its axis may point either way
    return abs(float(np.dot(axis1, axis2))) >= 1 - 1e-6


def same_opening(o1: Opening, o2: Opening, tol: float) -> bool:
    """Two openings of one plate (one frame) that are the same opening."""
    centre1, centre2 = np.array([o1.x, o1.y]), np.array([o2.x, o2.y])
    axis1 = np.array([np.cos(np.radians(o1.phi)), np.sin(np.radians(o1.phi))])
    axis2 = np.array([np.cos(np.radians(o2.phi)), np.sin(np.radians(o2.phi))])
    return _same_hole((centre1, axis1, (o1.a, o1.b, o1.r)), (centre2, axis2, (o2.a, o2.b, o2.r)), tol)


def _opening_duplicates(model: Model, plate) -> list[Found]:
    found = []
    if not plate.openings:
        return found
    corners = corners_array(model, plate)
    outline = to_local(corners, local_frame(corners))
    name = model.label("plate", plate.id)
    # the same opening has its centre within the tolerance: compare only openings in neighbouring
    # cells of that size (a girder's 31 lightening holes are not compared 465 times)
    tol = model.tolerance
    cell = tol if tol > 0 else math.inf
    kept_by_cell: dict[tuple[int, int], list[int]] = {}
    for k, opening in enumerate(plate.openings):
        cx, cy = math.floor(opening.x / cell), math.floor(opening.y / cell)
        near = sorted(j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in kept_by_cell.get((cx + dx, cy + dy), ()))
        first = next((j for j in near if same_opening(plate.openings[j], opening, tol)), None)
        if first is None:
            kept_by_cell.setdefault((cx, cy), []).append(k)
            continue
        found.append(Found("opening", k, Duplicate(
            f"{name} opening {k + 1}", f"{name} opening {first + 1}", "same place and size",
            -opening_area_in(opening, outline)), plate=plate.id))
    return found


# --- rods, lines, response points ----------------------------------------------------------

def _segment_duplicates(model: Model, canon, kind: str, items: dict) -> list[Found]:
    first_of: dict[frozenset, int] = {}
    found = []
    for ident in sorted(items):
        ends = items[ident].points
        if not all(e in canon for e in ends) or canon[ends[0]] == canon[ends[1]]:
            continue
        key = frozenset(canon[e] for e in ends)
        if key not in first_of:
            first_of[key] = ident
            continue
        kept = items[first_of[key]]
        if set(kept.points) == set(ends):
            where = "same ends"
        else:
            where = _where(model, kept.points, ends, canon, "ends")
        if canon[kept.points[0]] != canon[ends[0]]:
            where += ", the other way round"
        if kind == "rod" and kept.kind != items[ident].kind:
            where += f"; kind {kept.kind} kept, {items[ident].kind} dropped"
        found.append(Found(kind, ident, Duplicate(model.label(kind, ident), model.label(kind, kept.id), where)))
    return found


def _response_point_duplicates(model: Model) -> list[Found]:
    ids = sorted(model.response_points)
    if len(ids) < 2:
        return []
    xyz = np.array([model.response_points[i].xyz for i in ids])
    parent = {i: i for i in ids}
    for i, j, _ in close_pairs(xyz, model.tolerance):
        a, b = _root(parent, ids[i]), _root(parent, ids[j])
        parent[max(a, b)] = min(a, b)
    found = []
    for ident in ids:
        kept = _root(parent, ident)
        if kept == ident:
            continue
        gap = float(np.linalg.norm(np.subtract(model.response_points[ident].xyz, model.response_points[kept].xyz)))
        where = "same coordinates" if gap <= 1e-9 else f"within {gap:.3g} mm"
        found.append(Found("response point", ident, Duplicate(
            model.label("response point", ident), model.label("response point", kept), where)))
    return found


def _root(parent: dict[int, int], ident: int) -> int:
    while parent[ident] != ident:
        ident = parent[ident]
    return ident
