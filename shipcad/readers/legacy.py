"""Reader of the legacy pyREMAKEmsh JSON dictionaries (docs/legacy.md).

What the legacy exporter pre-split we put back together: the strips of every web
(`WebSurfaces`) are reassembled into one web plate, so that the repair can split
every web the same way, re-splitting around openings where the web has any. A web
with holes appears in `SurfacesWithHoles` only as the frame of its holes; it takes
that entry's id, corners, thickness and holes. A strip given twice (the same corners,
maybe on renumbered points at the same coordinates) is dropped before the reassembly
and recorded in `Model.duplicates`; the repair reports it with its own merges.

Messages name entities by their legacy section ("Surfaces 17", not "plate 17") and
the model keeps those names (`Model.sections`, `labels`, `field_labels`) for the
validation and the repair.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from ..geom import local_frame, polygon_area, to_local
from ..model import (
    DEFAULT_TOLERANCE,
    Duplicate,
    ImprintLine,
    MeshHints,
    Model,
    Plate,
    Point,
    ResponsePoint,
    Rod,
)
from ._checks import as_id_list, as_int_id, as_mapping, as_number, as_xyz
from .native import _opening

LEGACY_KEYS = ("Points", "Surfaces")
SECTIONS = {"point": "Points", "plate": "Surfaces", "rod": "Stiffeners", "line": "Edges",
            "response point": "PointsForResponse"}
"""The legacy section of each kind of entity: messages name entities as the file does."""
KNOWN_KEYS = {
    "Points", "Surfaces", "WebSurfaces", "SurfacesWithHoles", "Stiffeners", "Edges",
    "PointsForResponse", "MeshMinSize", "MeshMaxSize", "DistancesForMeshSize",
}


def looks_legacy(data: Any) -> bool:
    return isinstance(data, dict) and all(k in data for k in LEGACY_KEYS)


def _section(data: dict, key: str, required: bool = False) -> dict:
    if key not in data:
        if required:
            raise InputError(f"missing section '{key}'", "top level")
        return {}
    value = data[key]
    if value is None or value == []:
        return {}
    if not isinstance(value, dict):
        raise InputError(f"section '{key}' must be an object of id -> entry, got {type(value).__name__}", "top level")
    return value


def from_dict(data: dict, name: str = "model") -> Model:
    unknown = sorted(set(data) - KNOWN_KEYS)
    if unknown:
        raise InputError(f"unknown section '{unknown[0]}'", "top level")
    points: dict[int, Point] = {}
    for key, xyz in _section(data, "Points", required=True).items():
        ident = as_int_id(key, "Points")
        points[ident] = Point(ident, as_xyz(xyz, f"Points {ident}"))

    surfaces = {}
    for key, corners in _section(data, "Surfaces", required=True).items():
        ident = as_int_id(key, "Surfaces")
        surfaces[ident] = as_id_list(corners, f"Surfaces {ident}", "corners")

    web_strips = {}
    for key, corners in _section(data, "WebSurfaces").items():
        ident = as_int_id(key, "WebSurfaces")
        if ident not in surfaces:
            raise InputError(f"web strip {ident} is not a plate in 'Surfaces'", f"WebSurfaces {ident}")
        web_strips[ident] = as_id_list(corners, f"WebSurfaces {ident}", "corners")

    with_holes = {}
    for key, entry in _section(data, "SurfacesWithHoles").items():
        ident = as_int_id(key, "SurfacesWithHoles")
        entity = f"SurfacesWithHoles {ident}"
        entry = as_mapping(entry, entity)
        for field in ("nodesId", "holes"):
            if field not in entry:
                raise InputError(f"missing field '{field}'", entity)
        holes = entry["holes"]
        if not isinstance(holes, list):
            raise InputError("holes must be a list", entity)
        opening_list = []
        for k, hole in enumerate(holes, start=1):
            hole = as_mapping(hole, f"{entity} hole {k}")
            for field in ("x", "y", "a", "b", "r"):
                if field not in hole:
                    raise InputError(f"missing field '{field}'", f"{entity} hole {k}")
            opening_list.append(_opening(hole, f"{entity} hole {k}"))
        thickness = entry.get("thickness")
        if thickness is not None:
            thickness = as_number(thickness, entity, "thickness", positive=True)
        if entry.get("noneWebFlange") not in (None, "", "Web", "Flange"):
            raise InputError(f"noneWebFlange {entry['noneWebFlange']!r} is not one of null, 'Web', 'Flange'", entity)
        with_holes[ident] = {
            "corners": as_id_list(entry["nodesId"], entity, "nodesId"),
            "kind": {"Web": "web", "Flange": "flange"}.get(entry.get("noneWebFlange") or "", "regular"),
            "thickness": thickness,
            "openings": tuple(opening_list),
        }

    for section, entries in (("Surfaces", surfaces), ("WebSurfaces", web_strips)):
        for ident, corners in entries.items():
            for c in corners:
                if c not in points:
                    raise InputError(f"corner point {c} does not exist", f"{section} {ident}")
    for ident, entry in with_holes.items():
        for c in entry["corners"]:
            if c not in points:
                raise InputError(f"corner point {c} does not exist", f"SurfacesWithHoles {ident}")

    notes: list[str] = []
    plates: dict[int, Plate] = {}
    labels: dict[tuple[str, int], str] = {}
    duplicates: list[Duplicate] = []
    strip_owner = _reassemble_webs(points, web_strips, with_holes, plates, notes, labels, duplicates)
    for ident, corners in sorted(surfaces.items()):
        if ident in strip_owner:
            continue
        extra = with_holes.get(ident)
        if extra is not None and extra["kind"] != "web":
            plates[ident] = Plate(ident, corners, extra["kind"], extra["thickness"], extra["openings"])
        else:
            if ident in plates:
                raise InputError(f"id {ident} is used by a web and by a plate", f"Surfaces {ident}")
            plates[ident] = Plate(ident, corners)

    rods = {ident: Rod(ident, pair) for ident, pair in _pairs(data, "Stiffeners", points).items()}
    lines = {ident: ImprintLine(ident, pair) for ident, pair in _pairs(data, "Edges", points).items()}
    response_points = {}
    for key, xyz in _section(data, "PointsForResponse").items():
        ident = as_int_id(key, "PointsForResponse")
        response_points[ident] = ResponsePoint(ident, as_xyz(xyz, f"PointsForResponse {ident}"))

    hints, field_labels = _hints(data)
    return Model(
        points=points,
        plates=plates,
        rods=rods,
        lines=lines,
        response_points=response_points,
        hints=hints,
        tolerance=DEFAULT_TOLERANCE,
        name=name,
        notes=tuple(notes),
        duplicates=tuple(duplicates),
        sections=dict(SECTIONS),
        labels=labels,
        field_labels=field_labels,
    )


def _pairs(data: dict, key: str, points: dict) -> dict[int, tuple[int, int]]:
    out = {}
    for raw_id, pair in _section(data, key).items():
        ident = as_int_id(raw_id, key)
        ids = as_id_list(pair, f"{key} {ident}", "points")
        if len(ids) != 2:
            raise InputError(f"points must name exactly 2 point ids, got {len(ids)}", f"{key} {ident}")
        for p in ids:
            if p not in points:
                raise InputError(f"end point {p} does not exist", f"{key} {ident}")
        out[ident] = (ids[0], ids[1])
    return out


def _hints(data: dict) -> tuple[MeshHints, dict[str, str]]:
    """The sizing hints, and the legacy key each of them was read from."""
    min_size = data.get("MeshMinSize")
    max_size = data.get("MeshMaxSize")
    min_size = None if min_size is None else as_number(min_size, "top level", "MeshMinSize", positive=True)
    max_size = None if max_size is None else as_number(max_size, "top level", "MeshMaxSize", positive=True)
    distances = data.get("DistancesForMeshSize") or []
    if not isinstance(distances, list):
        raise InputError("DistancesForMeshSize must be a list of lengths", "top level")
    lengths = [as_number(d, "top level", "DistancesForMeshSize", positive=True) for d in distances]
    target = max(lengths) if lengths else max_size
    field_labels = {"mesh": "top level", "min_size": "MeshMinSize", "max_size": "MeshMaxSize",
                    "target_size": "DistancesForMeshSize (its largest length)" if lengths else "MeshMaxSize"}
    return MeshHints(target_size=target, min_size=min_size, max_size=max_size), field_labels


# --- webs ------------------------------------------------------------------------------

def _reassemble_webs(points, web_strips, with_holes, plates, notes, labels, duplicates) -> dict[int, int]:
    """Group strips into webs; returns strip id -> web id and fills `plates`, `labels`
    (how the file names each web) and `duplicates` (strips given twice, dropped)."""
    xyz = {i: np.array(p.xyz) for i, p in points.items()}
    canon = _canonical_points(xyz)
    twins = _duplicate_strips(web_strips, canon)
    for dropped, kept in sorted(twins.items()):
        duplicates.append(Duplicate(f"WebSurfaces {dropped}", f"WebSurfaces {kept}", _strip_match(
            web_strips[kept], web_strips[dropped], canon), polygon_area(np.array([xyz[c] for c in web_strips[dropped]]))))
    web_strips = {sid: corners for sid, corners in web_strips.items() if sid not in twins}

    def key(a, b):
        a, b = canon[a], canon[b]
        return (a, b) if a < b else (b, a)

    long_edges: dict[int, list[tuple]] = {}
    by_edge: dict[tuple, list[int]] = {}
    for sid, corners in sorted(web_strips.items()):
        if len(corners) != 4:
            raise InputError(f"a web strip needs 4 corners, got {len(corners)}", f"WebSurfaces {sid}")
        edges = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
        lengths = [np.linalg.norm(xyz[a] - xyz[b]) for a, b in edges]
        # the two long sides are the opposite pair with the larger total length
        pair = (0, 2) if lengths[0] + lengths[2] >= lengths[1] + lengths[3] else (1, 3)
        long_edges[sid] = [edges[pair[0]], edges[pair[1]]]
        for a, b in long_edges[sid]:
            by_edge.setdefault(key(a, b), []).append(sid)

    neighbours: dict[int, list[int]] = {sid: [] for sid in web_strips}
    for sids in by_edge.values():
        if len(sids) == 2 and _coplanar(xyz, web_strips[sids[0]], web_strips[sids[1]]):
            a, b = sids
            neighbours[a].append(b)
            neighbours[b].append(a)

    seen: set[int] = set()
    chains: list[list[int]] = []
    for sid in sorted(web_strips):
        if sid in seen:
            continue
        component, stack = [], [sid]
        seen.add(sid)
        while stack:
            s = stack.pop()
            component.append(s)
            for n in neighbours[s]:
                if n not in seen:
                    seen.add(n)
                    stack.append(n)
        chains.append(_order_chain(component, neighbours, web_strips, xyz))

    frames = {i: e for i, e in with_holes.items() if e["kind"] == "web"}
    used_frames: set[int] = set()
    owner: dict[int, int] = {}
    for chain in chains:
        outline = _chain_outline(chain, long_edges, web_strips, xyz, key)
        frame_id = _matching_frame(outline, frames, used_frames, xyz)
        if frame_id is not None:
            used_frames.add(frame_id)
            frame = frames[frame_id]
            web_id = frame_id
            plates[web_id] = Plate(web_id, frame["corners"], "web", frame["thickness"], frame["openings"], tuple(chain))
            labels[("plate", web_id)] = f"SurfacesWithHoles {web_id}"
            notes.append(
                f"web {web_id}: reassembled from strips {', '.join(map(str, chain))} and re-split around "
                f"its {len(frame['openings'])} opening(s)"
            )
        else:
            web_id = chain[0]
            plates[web_id] = Plate(web_id, outline, "web", None, (), tuple(chain))
            labels[("plate", web_id)] = f"WebSurfaces {', '.join(map(str, chain))}"
            if len(chain) != 4:
                notes.append(f"web {web_id}: made of {len(chain)} strip(s) ({', '.join(map(str, chain))}), split into 4")
        for s in chain:
            owner[s] = web_id
    for dropped, kept in twins.items():
        owner[dropped] = owner[kept]
    used_outlines = {frozenset(canon[c] for c in frames[f]["corners"]) for f in used_frames}
    for frame_id in sorted(set(frames) - used_frames):
        frame = frames[frame_id]
        if frame_id in plates:
            raise InputError("web id is also the id of another web", f"SurfacesWithHoles {frame_id}")
        plates[frame_id] = Plate(frame_id, frame["corners"], "web", frame["thickness"], frame["openings"])
        labels[("plate", frame_id)] = f"SurfacesWithHoles {frame_id}"
        if frozenset(canon[c] for c in frame["corners"]) not in used_outlines:  # else a copy the repair merges
            notes.append(f"web {frame_id}: no strips cover its frame; meshed from its frame alone")
    return owner


def _duplicate_strips(web_strips, canon) -> dict[int, int]:
    """Strips given twice (the same corners, maybe on renumbered points at the same
    coordinates): dropped strip id -> the kept one, the smallest id of its twins.
    Without this the twins share every long edge and no web can be chained."""
    first: dict[frozenset, int] = {}
    twins = {}
    for sid in sorted(web_strips):
        key = frozenset(canon[c] for c in web_strips[sid])
        if key in first:
            twins[sid] = first[key]
        else:
            first[key] = sid
    return twins


def _strip_match(kept, dropped, canon) -> str:
    where = "same corners" if set(kept) == set(dropped) else "same corners at the same coordinates"
    a, b = [canon[c] for c in kept], [canon[c] for c in dropped]
    if b not in [a[k:] + a[:k] for k in range(len(a))]:
        where += ", in reverse order"
    return where


def _canonical_points(xyz: dict[int, np.ndarray], eps: float = 1e-6) -> dict[int, int]:
    """Map each point id to the smallest id at the same place (exact duplicates)."""
    ids = sorted(xyz)
    rounded: dict[tuple, int] = {}
    canon = {}
    for i in ids:
        k = tuple(np.round(xyz[i] / max(eps, 1e-9)).astype(np.int64))
        canon[i] = rounded.setdefault(k, i)
    return canon


def _coplanar(xyz, c1, c2, tol: float = 1e-2) -> bool:
    p = np.array([xyz[c] for c in c1])
    n = np.cross(p[1] - p[0], p[3] - p[0])
    n /= np.linalg.norm(n) or 1.0
    q = np.array([xyz[c] for c in c2])
    return bool(np.all(np.abs((q - p[0]) @ n) < tol * max(1.0, np.ptp(p, axis=0).max() / 1000)))


def _order_chain(component, neighbours, web_strips, xyz) -> list[int]:
    if len(component) == 1:
        return component
    ends = sorted(s for s in component if len(neighbours[s]) <= 1)
    if not ends:  # a closed ring: start anywhere deterministic
        ends = [min(component)]
    # deterministic start: the end strip holding the lexicographically smallest corner
    def smallest_corner(s):
        return min(tuple(xyz[c]) for c in web_strips[s])

    start = min(ends, key=smallest_corner)
    order, prev = [start], None
    while True:
        nxt = [n for n in sorted(neighbours[order[-1]]) if n != prev and n not in order]
        if not nxt:
            break
        prev = order[-1]
        order.append(nxt[0])
    if len(order) != len(component):  # branching: fall back to sorted ids, still covering all
        order += sorted(set(component) - set(order))
    return order


def _chain_outline(chain, long_edges, web_strips, xyz, key) -> tuple[int, ...]:
    """The web's 4 corners: c0->c1 along the length, c0->c3 across the height."""
    first, last = chain[0], chain[-1]
    if len(chain) == 1:
        (a, b), (c, d) = long_edges[first]
        return (a, b, c, d)
    shared_first = {key(*e) for e in long_edges[chain[1]]}
    shared_last = {key(*e) for e in long_edges[chain[-2]]}
    free_first = next(e for e in long_edges[first] if key(*e) not in shared_first)
    free_last = next(e for e in long_edges[last] if key(*e) not in shared_last)
    a, b = free_first
    c, d = free_last
    # orient the far edge so that (a, b, c, d) is a loop, not a bow-tie
    if np.linalg.norm(xyz[d] - xyz[a]) > np.linalg.norm(xyz[c] - xyz[a]):
        c, d = d, c
    return (a, b, c, d)


def _matching_frame(outline, frames, used, xyz) -> int | None:
    """The `SurfacesWithHoles` web whose frame is this web's outline (same plane, same area)."""
    corners = np.array([xyz[c] for c in outline])
    area = polygon_area(corners)
    for fid in sorted(frames):
        if fid in used:
            continue
        frame = np.array([xyz[c] for c in frames[fid]["corners"]])
        if len(frame) != 4:
            continue
        f_area = polygon_area(frame)
        if abs(f_area - area) > 1e-3 * max(area, 1.0):
            continue
        basis = local_frame(frame)
        height = np.abs((corners - basis[0]) @ basis[3])
        if height.max() > 1e-2:
            continue
        uv = to_local(corners, basis)
        fuv = to_local(frame, basis)
        lo, hi = fuv.min(axis=0) - 1e-2, fuv.max(axis=0) + 1e-2
        if np.all((uv >= lo) & (uv <= hi)):
            return fid
    return None
