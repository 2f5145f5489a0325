"""Validation of a Model before any geometry work.

`validate` raises InputError on the first error (entities in id order, so the same
input always gives the same message) and returns the warnings: suspicious but valid
input the repair can live with. It is `check` (the errors, and the warnings found on
the way) then `advice` (gaps the repair cannot close and the fixes it will make, which
never refuse a model): `shipcad run` works out the advice while its repair child runs.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .geom import (
    clip_convex,
    corners_array,
    cross3,
    distance_point_to_polygon,
    is_warped,
    local_frame,
    opening_outline_2d,
    points_in_polygon,
    polygon_area,
    segments_cross,
    to_local,
)
from .model import OPENING_SHAPES, PLATE_KINDS, ROD_KINDS, Model, Plate
from .repair.box_index import BoxIndex
from .repair.duplicates import merge_duplicates, same_opening
from .repair.snap import (
    edge_crossings,
    merge_close_points,
    overshoot_reach,
    sharp_corner_vertices,
    snap_points_to_plates,
    trim_overshoots,
)

REPAIR_WILL = "; the repair will "
"""Marks a warning that predicts a fix of the repair (`is_predicted_fix`)."""


def is_predicted_fix(warning: str) -> bool:
    """A warning saying what the repair will fix (a duplicate to merge, a point to snap),
    not a problem it leaves."""
    return REPAIR_WILL in warning


def validate(model: Model) -> list[str]:
    return check(model) + advice(model)


def check(model: Model) -> list[str]:
    """The errors (the first raised as InputError) and the warnings met on the way."""
    warnings: list[str] = []
    _check_settings(model)
    for ident in sorted(model.plates):
        warnings += _check_plate(model, model.plates[ident])
    for kind, items in (("rod", model.rods), ("line", model.lines)):
        for ident in sorted(items):
            _check_segment(model, kind, items[ident])
    for ident in sorted(model.rods):
        _check_rod_directions(model, model.rods[ident])
    if model.response_points:
        plates = _plate_arrays(model)
        for ident in sorted(model.response_points):
            _check_response_point(model, model.response_points[ident], plates)
    _check_tolerance_against_features(model)
    return warnings


def advice(model: Model) -> list[str]:
    """The warnings of a model `check` passed: rods, lines and plates loose by more than
    the tolerance, then what the repair will fix (`predicted_fixes`)."""
    return _gap_warnings(model) + predicted_fixes(model)


def _check_settings(model: Model) -> None:
    if model.units != "mm":
        raise InputError(f"units '{model.units}' are not supported (only mm)", "top level")
    if not (model.tolerance > 0 and math.isfinite(model.tolerance)):
        raise InputError(f"tolerance {model.tolerance!r} must be a positive number", "top level")
    h = model.hints
    mesh = model.field_label("mesh")
    for name in ("target_size", "min_size", "max_size"):
        value = getattr(h, name)
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise InputError(f"{model.field_label(name)} {value!r} must be a positive number", mesh)
    if h.min_size is not None and h.max_size is not None and h.min_size > h.max_size:
        raise InputError(f"{model.field_label('min_size')} {h.min_size:g} is larger than "
                         f"{model.field_label('max_size')} {h.max_size:g}", mesh)
    if not isinstance(h.elements_across_web, int) or h.elements_across_web < 1:
        raise InputError(f"elements_across_web {h.elements_across_web!r} must be a positive integer", mesh)
    if h.elements_across_web != 4:
        # the re-split of webs around openings needs the two middle strips
        if h.elements_across_web < 2:
            raise InputError("elements_across_web must be at least 2", mesh)


def _check_plate(model: Model, plate: Plate) -> list[str]:
    entity = model.label("plate", plate.id)
    warnings = []
    if plate.kind not in PLATE_KINDS:
        raise InputError(f"kind '{plate.kind}' is not one of {', '.join(PLATE_KINDS)}", entity)
    n = len(plate.corners)
    if n < 3 or n > 4:
        raise InputError(f"has {n} corners; a plate needs 3 or 4", entity)
    for c in plate.corners:
        if c not in model.points:
            raise InputError(f"corner point {c} does not exist", entity)
    if len(set(plate.corners)) != n:
        repeated = sorted({c for c in plate.corners if plate.corners.count(c) > 1})
        raise InputError(f"corner point {repeated[0]} is repeated", entity)
    if plate.thickness is not None and not plate.thickness > 0:
        raise InputError(f"thickness {plate.thickness:g} must be positive", entity)
    corners = corners_array(model, plate)
    lengths = [np.linalg.norm(corners[(i + 1) % n] - corners[i]) for i in range(n)]
    shortest = min(lengths)
    if shortest <= model.tolerance:
        raise InputError(f"edge {_edge_name(plate, lengths.index(shortest))} is {shortest:.3g} mm long, "
                         f"not longer than the tolerance {model.tolerance:g} mm", entity)
    warped = n == 4 and is_warped(corners)
    if n == 4 and not warped:
        candidates = [cross3(corners[2] - corners[0], corners[3] - corners[1]),
                      cross3(corners[1] - corners[0], corners[3] - corners[0]),
                      cross3(corners[1] - corners[0], corners[2] - corners[0])]
        normal = max(candidates, key=lambda v: float(np.linalg.norm(v)))
        if np.linalg.norm(normal) > 0:
            normal = normal / np.linalg.norm(normal)
            e1 = corners[1] - corners[0] - np.dot(corners[1] - corners[0], normal) * normal
            e1 /= np.linalg.norm(e1) or 1.0
            e2 = cross3(normal, e1)
            uv = np.stack([(corners - corners[0]) @ e1, (corners - corners[0]) @ e2], axis=1)
            if segments_cross(uv[0], uv[1], uv[2], uv[3]) or segments_cross(uv[1], uv[2], uv[3], uv[0]):
                raise InputError("outline crosses itself (corners out of order)", entity)
    area = polygon_area(corners)
    perimeter = sum(lengths)
    if area <= 1e-4 * perimeter * perimeter / 16:
        raise InputError(f"corners are collinear (area {area:.3g} mm2)", entity)
    frame = local_frame(corners)
    if n == 4 and not warped and _is_concave(to_local(corners, frame)):
        raise InputError("outline is not convex", entity)
    if plate.kind == "web":
        if n != 4:
            raise InputError("a web needs 4 corners", entity)
        if warped:
            raise InputError("a web must be planar", entity)
    if plate.openings and warped:
        raise InputError("openings in warped plates are not supported", entity)
    if plate.openings:
        outline = to_local(corners, frame)
        for k, opening in enumerate(plate.openings, start=1):
            if opening.shape not in OPENING_SHAPES:  # pragma: no cover - shape_of is total
                raise InputError(f"opening {k}: unknown shape", entity)
            hole = opening_outline_2d(opening)
            inside = points_in_polygon(hole, outline)
            if points_in_polygon(outline, hole).all():
                raise InputError(f"opening {k} covers the whole plate: nothing is left of it", entity)
            if not inside.any():
                raise InputError(
                    f"opening {k} (centre {opening.x:g}, {opening.y:g}) lies outside the plate", entity
                )
            if not inside.all():
                warnings.append(f"{entity}: opening {k} crosses the plate edge; it is cut where it overlaps")
        outlines = [opening_outline_2d(o) for o in plate.openings]
        for i, j in _pairs_whose_boxes_meet(outlines):
            if same_opening(plate.openings[i], plate.openings[j], model.tolerance):
                continue  # the same opening twice: the repair merges it (a warning says so)
            if _outlines_overlap(outlines[i], outlines[j]):
                raise InputError(f"openings {i + 1} and {j + 1} overlap", entity)
    return warnings


def _pairs_whose_boxes_meet(outlines: list[np.ndarray]) -> list[tuple[int, int]]:
    """(i, j), i < j, in that order, of the outlines whose bounding boxes touch: only
    those can overlap (a long girder's 30 lightening holes are 435 pairs, nearly all apart;
    each outline is built once, not once per pair)."""
    if len(outlines) < 2:
        return []
    lo = np.array([o.min(axis=0) for o in outlines])
    hi = np.array([o.max(axis=0) for o in outlines])
    meet = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    i, j = np.nonzero(np.triu(meet, k=1))
    return list(zip(i.tolist(), j.tolist()))


def _edge_name(plate: Plate, i: int) -> str:
    n = len(plate.corners)
    return f"{plate.corners[i]}-{plate.corners[(i + 1) % n]}"


def _is_concave(uv: np.ndarray) -> bool:
    signs = []
    for i in range(len(uv)):
        a, b, c = uv[i - 1], uv[i], uv[(i + 1) % len(uv)]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        signs.append(np.sign(cross))
    return len({s for s in signs if s != 0}) > 1


def _outlines_overlap(p1: np.ndarray, p2: np.ndarray) -> bool:
    return bool(points_in_polygon(p1, p2).any() or points_in_polygon(p2, p1).any())


_STAND_ON = {"regular": 0, "flange": 1, "web": 2}
"""The plate a rod stands on, where it lies in several: plating, then a flange, then a web
(then the lowest id), as the mesher picks it (`mesher.build.beam_frames`)."""


def _check_rod_directions(model: Model, rod) -> None:
    """A rod's `side` must pick a side of the planar plate it stands on, and its `flange` a
    side of its web: a direction in the plate's plane (or in the web's) picks none."""
    if rod.side is None and rod.flange is None:
        return
    entity = model.label("rod", rod.id)
    a, b = (np.array(model.xyz(p), dtype=float) for p in rod.points)
    along = (b - a) / max(float(np.linalg.norm(b - a)), 1e-300)
    on = []
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        corners = corners_array(model, plate)
        if len(corners) == 4 and is_warped(corners):
            continue
        if max(distance_point_to_polygon(a, corners), distance_point_to_polygon(b, corners)) <= model.tolerance:
            on.append((_STAND_ON.get(plate.kind, 3), ident, corners))
    if not on:
        return
    _, ident, corners = min(on, key=lambda c: c[:2])
    normal = local_frame(corners)[3]
    if rod.side is not None and abs(float(normal @ np.asarray(rod.side))) <= 1e-9 * np.linalg.norm(rod.side):
        raise InputError(f"side {list(rod.side)} lies in the plane of {model.label('plate', ident)}, "
                         "so it picks no side of it", entity)
    across = np.cross(along, normal)
    if rod.flange is not None and abs(float(across @ np.asarray(rod.flange))) <= 1e-9 * np.linalg.norm(rod.flange):
        raise InputError(f"flange {list(rod.flange)} lies in the plane of its web (along the rod and "
                         f"{model.label('plate', ident)}'s normal), so it picks no side", entity)


def _check_segment(model: Model, kind: str, item) -> None:
    entity = model.label(kind, item.id)
    if kind == "rod" and item.kind not in ROD_KINDS:
        raise InputError(f"kind '{item.kind}' is not one of {', '.join(ROD_KINDS)}", entity)
    a, b = item.points
    for p in (a, b):
        if p not in model.points:
            raise InputError(f"end point {p} does not exist", entity)
    length = float(np.linalg.norm(np.subtract(model.xyz(a), model.xyz(b))))
    if length <= model.tolerance:
        raise InputError(f"is {length:.3g} mm long, not longer than the tolerance {model.tolerance:g} mm", entity)


def _plate_arrays(model: Model):
    out = []
    for ident in sorted(model.plates):
        corners = corners_array(model, model.plates[ident])
        out.append((ident, corners, corners.min(axis=0), corners.max(axis=0)))
    return out


def _check_response_point(model: Model, point, plates) -> None:
    xyz = np.array(point.xyz)
    tol = model.tolerance
    best = math.inf
    for _, corners, lo, hi in plates:
        if np.all(xyz >= lo - tol) and np.all(xyz <= hi + tol):
            best = min(best, distance_point_to_polygon(xyz, corners))
            if best <= tol:
                return
    where = f"{best:.3g} mm" if math.isfinite(best) else "far"
    raise InputError(f"lies {where} off the structure (tolerance {tol:g} mm)", model.label("response point", point.id))


def _check_tolerance_against_features(model: Model) -> None:
    tol = model.tolerance
    n_strips = model.hints.elements_across_web
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        for k, o in enumerate(plate.openings, start=1):
            smallest = o.r if o.r > 0 else min(o.a, o.b)
            if smallest <= tol:
                raise InputError(
                    f"the tolerance {tol:g} mm is not smaller than opening {k}'s smallest size {smallest:g} mm; "
                    "lower it with --tolerance",
                    model.label("plate", ident),
                )
        if plate.kind == "web" and len(plate.corners) == 4:
            c = corners_array(model, plate)
            height = min(np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[2] - c[1]))
            if height / n_strips <= tol:
                raise InputError(
                    f"the tolerance {tol:g} mm is not smaller than its strip height {height / n_strips:.3g} mm; "
                    "lower it with --tolerance",
                    model.label("plate", ident),
                )


# --- gaps larger than the tolerance: warnings naming both entities and the gap ---------------

GAP_SEARCH = 100.0
"""How far (mm, or 50 tolerances if more) to look for the plate nearest to a loose entity."""


def _gap_warnings(model: Model) -> list[str]:
    """Rods, lines and plates that touch no plate within the tolerance, with the nearest
    plate and the gap: the repair cannot close a gap larger than the tolerance."""
    if not model.plates:
        return []
    tol = model.tolerance
    reach = max(GAP_SEARCH, 50 * tol)
    plates = _plate_arrays(model)
    shapes = [_PlateGeometry(p[1]) for p in plates]
    ids = np.array([p[0] for p in plates])
    lo = np.array([p[2] for p in plates])
    hi = np.array([p[3] for p in plates])
    corner_owner: dict[int, set[int]] = {}
    for ident in sorted(model.plates):
        for c in model.plates[ident].corners:
            corner_owner.setdefault(c, set()).add(ident)
    warnings = []
    boxes = BoxIndex(lo, hi)

    def nearest(segments, own_lo, own_hi, skip=()):
        # the plates whose boxes come within `reach`, all of them among those meeting the box
        # grown by `reach` (ascending: ties of the stable sort go as over every plate)
        near = boxes.near(own_lo - reach, own_hi + reach)
        box = np.maximum(0.0, np.maximum(lo[near] - own_hi, own_lo - hi[near]))
        box = np.linalg.norm(box, axis=1)
        best, best_id = math.inf, None
        for j in np.argsort(box, kind="stable"):
            k = near[j]
            if box[j] > reach or box[j] > best:
                break
            if ids[k] in skip:
                continue
            d = min(shapes[k].segment_distance(a, b) for a, b in segments)
            if d < best:
                best, best_id = d, int(ids[k])
            if best <= tol:
                break
        return best, best_id

    for kind, items, what in (("rod", model.rods, "it is meshed as beams on its own"),
                              ("line", model.lines, "it is not imprinted")):
        for ident in sorted(items):
            a_id, b_id = items[ident].points
            if a_id in corner_owner or b_id in corner_owner:
                continue
            a, b = np.array(model.xyz(a_id)), np.array(model.xyz(b_id))
            best, plate = nearest([(a, b)], np.minimum(a, b), np.maximum(a, b))
            if best > tol:
                warnings.append(_gap_text(model, model.label(kind, ident), best, plate, tol, reach, what))
    index = {int(p[0]): k for k, p in enumerate(plates)}
    for ident, corners, plo, phi in plates:
        plate = model.plates[ident]
        if any(len(corner_owner[c]) > 1 for c in plate.corners) or len(plates) < 2:
            continue
        n = len(corners)
        edges = [(corners[i], corners[(i + 1) % n]) for i in range(n)]
        best, other = nearest(edges, plo, phi, skip={ident})
        if other is not None and best > tol:
            # the other plate's edges against this plate, for the exact distance between the two
            oc = plates[index[other]][1]
            own = shapes[index[ident]]
            back = min(own.segment_distance(oc[i], oc[(i + 1) % len(oc)]) for i in range(len(oc)))
            best = min(best, back)
        if best > tol and other is not None:
            warnings.append(_gap_text(model, model.label("plate", ident), best, other, tol, reach,
                                      "they are not joined"))
    return warnings


def _gap_text(model: Model, entity: str, gap: float, plate: int | None, tol: float, reach: float,
              what: str) -> str:
    if plate is None:
        return f"{entity}: no plate within {reach:g} mm; {what}"
    return (f"{entity}: gap of {gap:.3g} mm to {model.label('plate', plate)} (the nearest), larger than the "
            f"tolerance {tol:g} mm; {what}")


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _segment_segment_distance(p1, q1, p2, q2) -> float:
    """Distance between two 3D segments (tuples of floats; plain Python is faster here)."""
    d1, d2, r = _sub(q1, p1), _sub(q2, p2), _sub(p1, p2)
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    if a <= 1e-12 and e <= 1e-12:
        return math.sqrt(_dot(r, r))
    if a <= 1e-12:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = _dot(d1, r)
        if e <= 1e-12:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = _dot(d1, d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-12 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    w = tuple(p1[i] + d1[i] * s - p2[i] - d2[i] * t for i in range(3))
    return math.sqrt(_dot(w, w))


class _PlateGeometry:
    """A plate's corners, frame and outline in its plane, for repeated distance queries."""

    def __init__(self, corners: np.ndarray):
        self.array = corners
        self.corners = [tuple(map(float, c)) for c in corners]
        self.warped = len(corners) == 4 and is_warped(corners)
        if not self.warped:
            origin, u, v, normal = local_frame(corners)
            self.origin = tuple(map(float, origin))
            self.u, self.v, self.normal = (tuple(map(float, w)) for w in (u, v, normal))
            self.poly = [self._uv(c) for c in self.corners]

    def _uv(self, p):
        r = _sub(p, self.origin)
        return (_dot(r, self.u), _dot(r, self.v))

    def _inside(self, uv) -> bool:
        x, y = uv
        inside = False
        n = len(self.poly)
        for i in range(n):
            (x1, y1), (x2, y2) = self.poly[i], self.poly[(i + 1) % n]
            if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside

    def point_distance(self, p) -> float:
        h = abs(_dot(_sub(p, self.origin), self.normal))
        if self._inside(self._uv(p)):
            return h
        n = len(self.corners)
        return min(_segment_segment_distance(p, p, self.corners[i], self.corners[(i + 1) % n]) for i in range(n))

    def segment_distance(self, a, b) -> float:
        """Distance between a 3D segment and the plate (exact when planar; sampled when warped)."""
        a, b = tuple(map(float, a)), tuple(map(float, b))
        if self.warped:
            pa, pb = np.array(a), np.array(b)
            return min(distance_point_to_polygon(pa + t * (pb - pa), self.array) for t in np.linspace(0, 1, 17))
        ha, hb = _dot(_sub(a, self.origin), self.normal), _dot(_sub(b, self.origin), self.normal)
        if ha * hb <= 0 and ha != hb:
            s = ha / (ha - hb)
            if self._inside(self._uv(tuple(a[i] + (b[i] - a[i]) * s for i in range(3)))):
                return 0.0
        best = min(self.point_distance(a), self.point_distance(b))
        n = len(self.corners)
        for i in range(n):
            if best == 0.0:
                break
            best = min(best, _segment_segment_distance(a, b, self.corners[i], self.corners[(i + 1) % n]))
        return best


# --- what the repair will fix: predicted from the model alone, as warnings ---------------------

def predicted_fixes(model: Model) -> list[str]:
    """Duplicates to merge, points to merge or snap onto plates, and overlapping coplanar
    plates, as the repair will find them (its own kernel-free steps; no fuse)."""
    deduplicated, duplicates = merge_duplicates(model)
    out = [_merge_text(d) for d in duplicates]
    merged, point_merges = merge_close_points(deduplicated)
    for fix in point_merges:
        point, into = fix.entities
        out.append(f"{point}: {fix.distance:.3g} mm from {into}{REPAIR_WILL}merge it into {into}")
    snapped, snaps = snap_points_to_plates(merged)
    for fix in snaps:
        point, plate = fix.entities
        out.append(f"{point}: {fix.distance:.3g} mm off the plane of {plate}{REPAIR_WILL}snap it onto that plate")
    snapped, trims = trim_overshoots(snapped, overshoot_reach(snapped))
    for fix in trims:
        point, plate = fix.entities
        out.append(f"{point}: {fix.distance:.3g} mm through {plate} ({fix.detail.split(' poked')[0]}){REPAIR_WILL}"
                   f"move it along its plate's edge onto {plate}")
    for fix in edge_crossings(snapped)[1]:
        plate, other = fix.entities
        out.append(f"{plate}: an edge of {other} crosses its plane {fix.distance:.3g} mm from its edge {fix.detail}"
                   f"{REPAIR_WILL}put a vertex of its outline there")
    for fix in sharp_corner_vertices(snapped, overshoot_reach(snapped))[1]:
        plate, point = fix.entities
        out.append(f"{plate}: {fix.detail.replace('its corner', 'a corner of it')}, ending {fix.distance:.3g} mm from it"
                   f"{REPAIR_WILL}put {point} in its outline")
    out += _overlap_warnings(merged)
    return out


def _merge_text(duplicate) -> str:
    return f"{duplicate.dropped}: duplicates {duplicate.kept} ({duplicate.detail}){REPAIR_WILL}merge it into {duplicate.kept}"


def _overlap_warnings(model: Model) -> list[str]:
    """Planar plates in one plane (within the tolerance) whose outlines overlap by more than
    a sliver of the tolerance's width: the fuse makes the overlap one shared face."""
    tol = model.tolerance
    plates = [(i, c, lo, hi) for i, c, lo, hi in _plate_arrays(model) if not (len(c) == 4 and is_warped(c))]
    if len(plates) < 2:
        return []
    lo = np.array([p[2] for p in plates]) - tol
    hi = np.array([p[3] for p in plates]) + tol
    frames = [local_frame(p[1]) for p in plates]
    boxes = BoxIndex(lo, hi)  # the all-pairs box test's answer, ascending, from the cells a box covers
    warnings = []
    for a in range(len(plates)):
        near = boxes.near(lo[a], hi[a])
        for b in near[near > a].tolist():
            area = _coplanar_overlap(plates[a][1], plates[b][1], frames[a], frames[b], tol)
            if area is not None:
                first, second = model.label("plate", plates[a][0]), model.label("plate", plates[b][0])
                warnings.append(f"{first}: overlaps {second} by {area / 1e6:.3g} m2 in one plane"
                                f"{REPAIR_WILL}make the overlap one shared face")
    return warnings


def _coplanar_overlap(c1, c2, f1, f2, tol: float) -> float | None:
    """The overlap area of two coplanar convex plates, or None (not coplanar, or touching only)."""
    origin, _, _, normal = f1
    if abs(abs(float(np.dot(normal, f2[3]))) - 1) > 1e-6 or np.abs((c2 - origin) @ normal).max() > tol:
        return None
    inside = clip_convex(to_local(c2, f1), to_local(c1, f1))
    if len(inside) < 3:
        return None
    x, y = inside[:, 0], inside[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    diameter = max(float(np.linalg.norm(p - q)) for p in inside for q in inside)
    return area if area > tol * diameter else None
