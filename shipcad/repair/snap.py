"""Snapping of the model's points before any geometry is built.

Points closer than the tolerance are one point (the lowest id keeps its place,
unless another place keeps more of the flat plates at those points flat);
points that lie within the tolerance of a planar plate they do not belong to are
projected onto it, so that a stiffener floating 1 mm off its panel or a plate
stopping 1 mm short of another lands exactly on it (moving along the planes of the
flat plates the point is a corner of, so those stay flat). The fuzzy general fuse
then only has to deal with what is left.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..geom import PLANARITY_TOLERANCE, is_warped, local_frame, points_in_polygon, to_local
from ..model import ImprintLine, Model, Point
from .box_index import BoxIndex
from .planes import ON_PLANES, Plane, flat_plate_planes, nearest_on_planes, plates_by_point, warp


@dataclass(frozen=True)
class Fix:
    kind: str
    """"merged_point", "snapped_to_plate", "merged_duplicate"."""
    entities: tuple[str, ...]
    distance: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "entities": list(self.entities), "distance": round(self.distance, 6),
                "detail": self.detail}


def point_classes(model: Model) -> dict[int, int]:
    """Each point id -> the smallest id of the points within the tolerance of it (transitively)."""
    ids = np.array(sorted(model.points), dtype=np.int64)
    if len(ids) == 0:
        return {}
    xyz = np.array([model.points[i].xyz for i in ids])
    parent = {int(i): int(i) for i in ids}

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j, _ in close_pairs(xyz, model.tolerance):
        a, b = find(int(ids[i])), find(int(ids[j]))
        if a != b:
            parent[max(a, b)] = min(a, b)
    return {int(i): find(int(i)) for i in ids}


def merge_close_points(model: Model) -> tuple[Model, list[Fix]]:
    mapping = point_classes(model)
    if all(k == v for k, v in mapping.items()):
        return model, []
    classes: dict[int, list[int]] = {}
    for i in sorted(mapping):
        classes.setdefault(mapping[i], []).append(i)
    planes = flat_plate_planes(model)
    corners_of = plates_by_point(model, planes)
    places, fixes = {}, {}
    for root, members in sorted(classes.items()):
        if len(members) < 2:
            continue
        place, kept_flat = merged_place(model, members, planes, corners_of)
        places[root] = place
        root_xyz = np.array(model.points[root].xyz)
        detail = ""
        if not np.array_equal(place, root_xyz):
            detail = (f"merged at ({', '.join(f'{c:.1f}' for c in place)}), {model.label('point', root)} moved "
                      f"{float(np.linalg.norm(place - root_xyz)):.3f} mm, so that "
                      f"{', '.join(model.label('plate', p) for p in kept_flat)} stay flat")
        for i in members[1:]:
            d = float(np.linalg.norm(np.array(model.points[i].xyz) - root_xyz))
            if d > 0:
                fixes[i] = Fix("merged_point", (model.label("point", i), model.label("point", root)), d, detail)
    return _remap(model, mapping, places), [fixes[i] for i in sorted(fixes)]


def merged_place(model: Model, members: list[int], planes: dict[int, Plane],
                 corners_of: dict[int, list[int]]) -> tuple[np.ndarray, list[int]]:
    """Where the points `members` (ids ascending) become one, and the flat plates at them
    it keeps flat. The lowest id's place, unless another member's place or the point
    nearest it on the planes of all those plates warps fewer of them (W1's flanges 40
    and 41 end 1 mm below the corner of wall 3 they meet: at the wall's corner they
    would warp by 1 mm; at theirs the wall, being vertical, stays flat too)."""
    xyz = {m: np.array(model.points[m].xyz, dtype=float) for m in members}
    root = xyz[members[0]]
    touching = sorted({p for m in members for p in corners_of.get(m, ())})
    reach = max(model.tolerance, max(float(np.linalg.norm(x - root)) for x in xyz.values()))
    candidates = [xyz[m] for m in members]
    on_planes = nearest_on_planes(root, [planes[p] for p in touching])
    if on_planes is not None:
        candidates.append(on_planes)

    def warped(place: np.ndarray) -> list[float]:
        out = []
        for p in touching:
            corners = np.array([place if c in xyz else model.points[c].xyz for c in model.plates[p].corners], dtype=float)
            out.append(warp(corners))
        return out

    best, best_key, best_warps = None, None, None
    for place in candidates:
        if max(float(np.linalg.norm(place - x)) for x in xyz.values()) > reach + 1e-9:
            continue
        warps = warped(place)
        worst = max(warps, default=0.0)
        key = (sum(w > PLANARITY_TOLERANCE for w in warps), worst if worst > ON_PLANES else 0.0)
        if best_key is None or key < best_key:
            best, best_key, best_warps = place, key, warps
    return best, [p for p, w in zip(touching, best_warps) if w <= PLANARITY_TOLERANCE]


def close_pairs(xyz: np.ndarray, tol: float):
    """Index pairs (i < j) closer than tol, by hashing points to a grid of cell tol."""
    cells = np.floor(xyz / tol).astype(np.int64)
    buckets: dict[tuple, list[int]] = {}
    for k, c in enumerate(map(tuple, cells)):
        buckets.setdefault(c, []).append(k)
    offsets = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
    for cell, members in buckets.items():
        for off in offsets:
            other = buckets.get((cell[0] + off[0], cell[1] + off[1], cell[2] + off[2]))
            if not other:
                continue
            for i in members:
                for j in other:
                    if i < j:
                        d = float(np.linalg.norm(xyz[i] - xyz[j]))
                        if d <= tol:
                            yield i, j, d


def _remap(model: Model, mapping: dict[int, int], places: dict[int, np.ndarray]) -> Model:
    plates = {}
    for ident, p in model.plates.items():
        corners = tuple(mapping[c] for c in p.corners)
        plates[ident] = replace(p, corners=corners)
    rods = {i: replace(r, points=(mapping[r.points[0]], mapping[r.points[1]])) for i, r in model.rods.items()}
    lines = {i: ImprintLine(l.id, (mapping[l.points[0]], mapping[l.points[1]])) for i, l in model.lines.items()}
    points = {i: p for i, p in model.points.items() if mapping[i] == i}
    for i, place in places.items():
        if not np.array_equal(place, model.points[i].xyz):
            points[i] = Point(i, tuple(float(v) for v in place))
    return replace(model, points=points, plates=plates, rods=rods, lines=lines)


def snap_points_to_plates(model: Model) -> tuple[Model, list[Fix]]:
    """Project points lying within the tolerance of a planar plate onto its plane."""
    tol = model.tolerance
    ids = sorted(model.points)
    if not ids:
        return model, []
    xyz = np.array([model.points[i].xyz for i in ids])
    index = {pid: k for k, pid in enumerate(ids)}
    moved = np.zeros(len(ids), dtype=bool)
    planes = flat_plate_planes(model)
    corners_of = plates_by_point(model, planes)
    landed_on: dict[int, list[Plane]] = {}
    fixes = []
    # points move as they land: the index holds where they were, `drift` how far any has gone since
    where_indexed = xyz.copy()
    index_of_points = BoxIndex(where_indexed, where_indexed)
    drift = 0.0
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        corners = np.array([xyz[index[c]] for c in plate.corners])
        if len(corners) == 4 and is_warped(corners):
            continue
        lo, hi = corners.min(axis=0) - tol, corners.max(axis=0) + tol
        candidates = index_of_points.near(lo - drift, hi + drift)
        candidates = candidates[np.all((xyz[candidates] >= lo) & (xyz[candidates] <= hi), axis=1)]
        if len(candidates) == 0:
            continue
        frame = local_frame(corners)
        origin, _, _, normal = frame
        height = (xyz[candidates] - origin) @ normal
        near = (np.abs(height) <= tol) & (np.abs(height) > 1e-9)
        own = {index[c] for c in plate.corners}
        near &= np.array([k not in own for k in candidates])
        if not near.any():
            continue
        uv = to_local(xyz[candidates[near]], frame)
        outline = to_local(corners, frame)
        inside = points_in_polygon(uv, outline) | _near_outline(uv, outline, tol)
        target = (normal, float(normal @ origin))
        for k, h in zip(candidates[near][inside], height[near][inside]):
            keep = landed_on.get(k, []) + [planes[p] for p in corners_of.get(ids[k], ()) if p != ident]
            xyz[k] = _landed(xyz[k], h, target, keep, tol)
            drift = max(drift, float(np.abs(xyz[k] - where_indexed[k]).max()))
            landed_on.setdefault(k, []).append(target)
            moved[k] = True
            fixes.append(Fix("snapped_to_plate", (model.label("point", ids[k]), model.label("plate", ident)),
                             abs(float(h))))
    if not moved.any():
        return model, fixes
    points = dict(model.points)
    for k in np.nonzero(moved)[0]:
        pid = ids[k]
        points[pid] = Point(pid, tuple(float(v) for v in xyz[k]))
    return replace(model, points=points), fixes


def _landed(x: np.ndarray, height: float, target: Plane, keep: list[Plane], tol: float) -> np.ndarray:
    """`x` moved onto the plane `target` (`height` above it), straight across it unless
    that would take it off a plane in `keep` (of the flat plates it is a corner of, and
    of the plates it has already landed on): then the nearest point on all of them, if
    that is within the tolerance. W1's flange 40 ends 1.9 mm short of wall 3; its far
    corner moved straight onto the wall would warp it (the flange slopes), moved along
    the flange's plane it does not."""
    straight = x - height * target[0]
    if all(abs(float(n @ straight) - d) <= ON_PLANES for n, d in keep):
        return straight
    along = nearest_on_planes(x, keep + [target])
    if along is None or np.linalg.norm(along - x) > tol:
        return straight
    return along


def _near_outline(uv: np.ndarray, outline: np.ndarray, tol: float) -> np.ndarray:
    best = np.full(len(uv), np.inf)
    for i in range(len(outline)):
        a, b = outline[i], outline[(i + 1) % len(outline)]
        ab = b - a
        t = np.clip(((uv - a) @ ab) / (ab @ ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(uv - (a + t[:, None] * ab), axis=1))
    return best <= tol


def canonical_order(model: Model) -> Model:
    """The same structure however it was written: rods and lines run from their
    lexicographically smaller end; a plate without openings starts its corner loop at
    its smallest corner (the loop's direction, hence the normal, is kept; with openings
    corner 0 is their frame's origin and stays)."""
    def key(pid):
        return (model.points[pid].xyz, pid)

    rods = {i: replace(r, points=tuple(sorted(r.points, key=key))) for i, r in model.rods.items()}
    lines = {i: replace(l, points=tuple(sorted(l.points, key=key))) for i, l in model.lines.items()}
    plates = {}
    for i, p in model.plates.items():
        if p.openings:
            plates[i] = p
            continue
        first = min(range(len(p.corners)), key=lambda k: key(p.corners[k]))
        plates[i] = replace(p, corners=p.corners[first:] + p.corners[:first])
    return replace(model, rods=rods, lines=lines, plates=plates)


def snap(model: Model) -> tuple[Model, list[Fix]]:
    model = canonical_order(model)
    model, merged = merge_close_points(model)
    model, snapped = snap_points_to_plates(model)
    model, merged_again = merge_close_points(model)
    return model, merged + snapped + merged_again


@dataclass(frozen=True)
class EdgeVertex:
    """A vertex added to a plate's outline edge: where another plate's edge crosses the
    plate's plane within the tolerance of that edge."""

    plate: int
    edge: int
    """The outline edge from corner `edge` to corner `edge + 1`."""
    along: float
    """Where along that edge (0..1) the vertex falls."""
    xyz: tuple[float, float, float]
    crossing: int
    """The plate whose edge crosses there."""
    distance: float


def edge_crossings(model: Model, reach: float | None = None) -> tuple[dict[int, list[EdgeVertex]], list[Fix]]:
    """Vertices to add to the outlines of planar plates (not webs, whose outlines the web
    layout owns) where another plate's edge passes through the plate's plane within
    `reach` (default `overshoot_reach`) of its edge but not on it.

    A slanted plate whose bottom edge runs 0.3 mm under a flange strip near the strip's
    end is the case: the fuzzy fuse would take the edge as lying on the flange, cut the
    flange where the edge leaves it and leave a vertex there that neither plate holds,
    an edge whose curve is off the flange by more than its tolerance (an invalid face)
    and edges of hundredths of a millimetre. With the vertex put where the flange's edge
    crosses the plate's plane, both plates hold it exactly and the piece of edge across
    the flange lies in the flange's plane. A little beyond the tolerance it is the same:
    W1's wall 6 runs 2.1 mm under flange 44's edge, which the fuse joined with a vertex
    of 4.2 mm tolerance that the STEP and IGES readers then read as one and two
    vertices; further off, the wall would keep a sliver below the flange."""
    tol = model.tolerance
    reach = max(tol, overshoot_reach(model) if reach is None else reach)
    ids = sorted(model.plates)
    outlines = {i: np.array([model.points[c].xyz for c in model.plates[i].corners], dtype=float) for i in ids}
    if len(ids) < 2:
        return {}, []
    lo = np.array([outlines[i].min(axis=0) for i in ids]) - reach
    hi = np.array([outlines[i].max(axis=0) for i in ids]) + reach
    boxes = BoxIndex(lo, hi)
    found: dict[int, list[EdgeVertex]] = {}
    fixes = []
    for k, ident in enumerate(ids):
        plate = model.plates[ident]
        corners = outlines[ident]
        if plate.kind == "web" or (len(corners) == 4 and is_warped(corners)):
            continue
        origin, _, _, normal = local_frame(corners)
        near = boxes.near(corners.min(axis=0), corners.max(axis=0))
        added: list[EdgeVertex] = []
        for j in near:
            other = ids[j]
            if other == ident:
                continue
            for point in _plane_crossings(outlines[other], origin, normal, tol):
                vertex = _on_outline_edge(ident, corners, point, tol, reach, other)
                if vertex is not None and all(np.linalg.norm(np.subtract(vertex.xyz, v.xyz)) > tol for v in added):
                    added.append(vertex)
        if added:
            added.sort(key=lambda v: (v.edge, v.along))
            found[ident] = added
            fixes += [Fix("vertex_on_crossing", (model.label("plate", v.plate), model.label("plate", v.crossing)),
                          v.distance, f"at ({', '.join(f'{c:.1f}' for c in v.xyz)})") for v in added]
    return found, fixes


def _plane_crossings(outline: np.ndarray, origin: np.ndarray, normal: np.ndarray, tol: float):
    """Points where the outline's edges pass through the plane, away from their corners."""
    height = (outline - origin) @ normal
    for i in range(len(outline)):
        a, b = outline[i], outline[(i + 1) % len(outline)]
        ha, hb = height[i], height[(i + 1) % len(outline)]
        if abs(ha) <= 1e-9 or abs(hb) <= 1e-9 or (ha > 0) == (hb > 0):
            continue
        point = a + (ha / (ha - hb)) * (b - a)
        if np.linalg.norm(point - a) > tol and np.linalg.norm(point - b) > tol:
            yield point


def _on_outline_edge(ident: int, corners: np.ndarray, point: np.ndarray, tol: float, reach: float,
                     other: int) -> EdgeVertex | None:
    """The vertex `point` makes on the nearest outline edge, if it is within `reach` of
    it, off it, and not within the tolerance of its ends."""
    best = None
    for i in range(len(corners)):
        a, b = corners[i], corners[(i + 1) % len(corners)]
        ab = b - a
        length = float(np.linalg.norm(ab))
        along = float((point - a) @ ab) / (length * length)
        d = float(np.linalg.norm(point - (a + along * ab)))
        if d > reach or d <= 1e-7 or along * length <= tol or (1 - along) * length <= tol:
            continue
        if best is None or d < best.distance:
            best = EdgeVertex(ident, i, along, tuple(float(c) for c in point), other, d)
    return best


OVERSHOOT_REACH = 0.15
"""A corner pokes through a plate by at most this fraction of the element size to be
trimmed back onto it (`trim_overshoots`)."""


def overshoot_reach(model: Model) -> float:
    """`OVERSHOOT_REACH` x the element size the mesh will take without web strips (the
    repair's `mesh_sizes` before the layouts: the hint, else a median plate span / 8)."""
    target = model.hints.target_size
    if target is None:
        spans = [float(np.ptp(np.array([model.points[c].xyz for c in p.corners]), axis=0).max())
                 for p in model.plates.values()]
        target = float(np.median(spans)) / 8 if spans else 100.0
    return OVERSHOOT_REACH * target


def trim_overshoots(model: Model, reach: float) -> tuple[Model, list[Fix]]:
    """Move a corner that pokes through a planar plate by more than the tolerance but
    less than `reach` back along its plate's edge onto that plate.

    W1's flange strip 55 stands 9.6 mm above the sloping roof plate 29 at one corner:
    the fuse cuts off a 30 x 9.6 mm triangle, one free flap, and any element on it is a
    sliver. Only a corner no other entity uses is moved, only where one of its plate's
    edges crosses the other plate's plane inside that plate and its other neighbour
    lies on that plane or beyond it, so the plate stays planar and keeps its shape
    below the cut."""
    tol = model.tolerance
    used: dict[int, int] = {}
    for plate in model.plates.values():
        for c in plate.corners:
            used[c] = used.get(c, 0) + 1
    for ends in [r.points for r in model.rods.values()] + [l.points for l in model.lines.values()]:
        for c in ends:
            used[c] = used.get(c, 0) + 2
    planar = []
    for ident in sorted(model.plates):
        corners = np.array([model.points[c].xyz for c in model.plates[ident].corners], dtype=float)
        if not (len(corners) == 4 and is_warped(corners)):
            planar.append((ident, corners, local_frame(corners)))
    # the corner lands on its edge inside the other plate: only plates whose box (grown by
    # the tolerance) meets the box of the corner's two edges can take it (linear, not quadratic)
    lows = np.array([c.min(axis=0) for _, c, _ in planar]).reshape(-1, 3) - tol
    highs = np.array([c.max(axis=0) for _, c, _ in planar]).reshape(-1, 3) + tol
    boxes = BoxIndex(lows, highs)
    moved: dict[int, np.ndarray] = {}
    fixes = []
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if plate.kind == "web":
            continue
        loop = plate.corners
        for k, pid in enumerate(loop):
            if used[pid] != 1 or pid in moved:
                continue
            xyz = np.array(model.points[pid].xyz, dtype=float)
            neighbours = [np.array(model.points[loop[k - 1]].xyz), np.array(model.points[loop[(k + 1) % len(loop)]].xyz)]
            span = np.array([xyz, *neighbours])
            for other, corners, frame in (planar[i] for i in boxes.near(span.min(axis=0), span.max(axis=0))):
                if other == ident:
                    continue
                target = _trimmed_corner(xyz, neighbours, corners, frame, tol, reach)
                if target is not None:
                    moved[pid] = target
                    fixes.append(Fix("trimmed_overshoot", (model.label("point", pid), model.label("plate", other)),
                                     float(np.linalg.norm(target - xyz)),
                                     f"{model.label('plate', ident)} poked through it; its corner moved along its edge onto it"))
                    break
    if not moved:
        return model, fixes
    points = dict(model.points)
    for pid, xyz in moved.items():
        points[pid] = Point(pid, tuple(float(v) for v in xyz))
    return replace(model, points=points), fixes


def _trimmed_corner(xyz, neighbours, corners, frame, tol: float, reach: float) -> np.ndarray | None:
    origin, _, _, normal = frame
    h = float((xyz - origin) @ normal)
    if not (tol < abs(h) <= reach):
        return None
    heights = [float((n - origin) @ normal) for n in neighbours]
    crossing = [i for i, hn in enumerate(heights) if hn * h < 0 and abs(hn) > tol]
    on_plane_or_beyond = all(abs(hn) <= tol or hn * h < 0 for hn in heights)
    if len(crossing) != 1 or not on_plane_or_beyond:
        return None
    n = neighbours[crossing[0]]
    hn = heights[crossing[0]]
    target = xyz + (h / (h - hn)) * (n - xyz)
    outline = to_local(corners, frame)
    uv = to_local(target[None, :], frame)
    if not (points_in_polygon(uv, outline)[0] or _near_outline(uv, outline, tol)[0]):
        return None
    return target


SHARP_DEG = 10.0
"""Edges meeting at less than this angle make a sliver (`sharp_corner_vertices`)."""


def sharp_corner_vertices(model: Model, reach: float) -> tuple[dict[int, list[EdgeVertex]], list[Fix]]:
    """Vertices to add to the outlines of planar plates (not webs) where another plate's
    edge leaves one of the plate's corners at less than `SHARP_DEG` to the plate's own
    edge and ends within `reach` of it, on its plane: the other plate's corner goes
    into this plate's outline, and the sliver between the two edges is gone.

    W1's roof triangle 28 is the case: the top edge of flange strip 54 runs from the
    roof's corner 6.4 degrees off its edge and ends 3.4 mm from it, a sliver no mesh
    can avoid; with the flange's corner in the roof's outline, the roof's edge follows
    the flange's for those 30 mm and then runs straight to its next corner (the roof
    loses a 1,700 mm2 wedge, 3.4 mm at its widest). An edge another plate holds too is
    left alone."""
    tol = model.tolerance
    ids = sorted(model.plates)
    segments: dict[int, set[int]] = {}
    shared: dict[frozenset, int] = {}
    for ident in ids:
        loop = model.plates[ident].corners
        for k, a in enumerate(loop):
            b = loop[(k + 1) % len(loop)]
            segments.setdefault(a, set()).add(b)
            segments.setdefault(b, set()).add(a)
            shared[frozenset((a, b))] = shared.get(frozenset((a, b)), 0) + 1
    found: dict[int, list[EdgeVertex]] = {}
    fixes = []
    limit = np.cos(np.radians(SHARP_DEG))
    for ident in ids:
        plate = model.plates[ident]
        corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
        if plate.kind == "web" or (len(corners) == 4 and is_warped(corners)):
            continue
        origin, _, _, normal = local_frame(corners)
        loop = plate.corners
        added: list[EdgeVertex] = []
        for k in range(len(loop)):
            if shared[frozenset((loop[k], loop[(k + 1) % len(loop)]))] > 1:
                continue  # another plate holds this edge: moving it would open a gap
            for start, end, flip in ((k, (k + 1) % len(loop), False), ((k + 1) % len(loop), k, True)):
                a, b = corners[start], corners[end]
                ab = b - a
                length = float(np.linalg.norm(ab))
                for q_id in sorted(segments.get(loop[start], ())):
                    if q_id in loop:
                        continue
                    q = np.array(model.points[q_id].xyz, dtype=float)
                    q = q - ((q - origin) @ normal) * normal if abs((q - origin) @ normal) <= tol else None
                    if q is None:
                        continue
                    aq = q - a
                    along = float(aq @ ab) / (length * length)
                    d = float(np.linalg.norm(aq - along * ab))
                    cos = float(aq @ ab) / (np.linalg.norm(aq) * length)
                    if cos < limit or not (tol < d <= reach) or not (tol < along * length < length - tol):
                        continue
                    vertex = EdgeVertex(ident, k, (1 - along) if flip else along, tuple(float(c) for c in q), -1, d)
                    if all(np.linalg.norm(np.subtract(vertex.xyz, v.xyz)) > tol for v in added):
                        added.append(vertex)
                        others = sorted(i for i in ids if i != ident and q_id in model.plates[i].corners)
                        fixes.append(Fix("vertex_at_sharp_corner", (model.label("plate", ident), model.label("point", q_id)),
                                         d, f"{', '.join(model.label('plate', i) for i in others)} left its corner at "
                                            f"{np.degrees(np.arccos(min(cos, 1.0))):.1f} deg to its edge"))
        if added:
            added.sort(key=lambda v: (v.edge, v.along))
            found[ident] = added
    return found, fixes
