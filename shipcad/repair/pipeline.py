"""The repair stage: Model -> one clean BREP + manifest + report.

1. snap points (merge close points, land near-miss points on plates, drop duplicates);
2. build every plate as a face (webs as strips), rods/lines as edges, response points
   as vertices;
3. ONE tolerant general fuse of all of them;
4. keep what belongs to the structure, order the faces for meshing, and describe
   every face, edge and vertex of the result from the fuse's history.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from OCP.BRep import BRep_Tool
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepGProp import BRepGProp
from OCP.GProp import GProp_GProps
from OCP.TopoDS import TopoDS, TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape

from mesher.manifest import (
    EdgeEntry,
    FaceEntry,
    Manifest,
    MeshSizes,
    Source,
    VertexEntry,
    WebStrip,
)

from ..errors import GeometryError
from ..geom import outline_eta
from ..model import DEFAULT_THICKNESS, Model
from .faces import Piece, edge, plate_pieces, vertex
from .fuse import (
    TopAbs_EDGE,
    TopAbs_FACE,
    TopAbs_VERTEX,
    FuseOutput,
    ancestors,
    compound,
    general_fuse,
    internal_edges,
    internal_vertices,
    outer_and_inner_edges,
    shape_map,
    sub_shapes,
    to_list,
)
from .snap import Fix, snap
from .alignment import align
from .webs import oriented_corners, web_layout, web_parameters, web_pieces


@dataclass
class Repaired:
    shape: TopoDS_Shape
    manifest: Manifest
    report: dict
    model: Model
    """The snapped model the geometry was built from."""


@dataclass
class _Face:
    shape: TopoDS_Shape
    pieces: list[Piece] = field(default_factory=list)
    strip: int | None = None


def _progress(callback, message):
    if callback:
        callback(message)


def repair(model: Model, *, progress=None, parallel: bool = True) -> Repaired:
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    snapped, fixes = snap(model)
    timings["snap"] = time.perf_counter() - t0
    _progress(progress, f"snapped: {len(fixes)} fix(es)")

    t = time.perf_counter()
    try:
        pieces, layouts, warnings, notes = build_pieces(snapped)
    except GeometryError as exc:
        raise GeometryError(f"{model.name}: repair stage, building the plates: {exc}") from None
    timings["build"] = time.perf_counter() - t
    _progress(progress, f"built {len(pieces)} shapes; fusing with fuzzy value {snapped.tolerance:g} mm")

    t = time.perf_counter()
    try:
        fused, fuzzy = fuse_until_valid(pieces, snapped.tolerance, parallel, warnings)
    except GeometryError as exc:
        raise GeometryError(f"{model.name}: repair stage, general fuse: {exc}") from None
    timings["fuse"] = time.perf_counter() - t
    warnings += fused.warnings
    _progress(progress, f"fused in {timings['fuse']:.2f} s")

    t = time.perf_counter()
    shape, manifest, extra = describe(snapped, pieces, fused, layouts)
    timings["describe"] = time.perf_counter() - t
    warnings += extra["warnings"]
    fixes_out = [f.to_dict() for f in fixes] + extra["fixes"]

    t = time.perf_counter()
    # the result keeps a subset of the fuse's (checked) faces and edges: valid if it was
    valid = fused.valid
    timings["check"] = time.perf_counter() - t
    if not valid:
        raise GeometryError(f"{model.name}: the repaired shape is not valid (BRepCheck_Analyzer)")
    timings["total"] = time.perf_counter() - t0

    area_in = input_area(model)
    area_out = sum(f.area for f in manifest.faces)
    report = {
        "model": model.name,
        "tolerance": model.tolerance,
        "fuzzy_value": fuzzy,
        "valid": valid,
        "counts": {
            "input": {
                "points": len(model.points), "plates": len(model.plates), "rods": len(model.rods),
                "lines": len(model.lines), "response_points": len(model.response_points),
                "webs": sum(1 for p in model.plates.values() if p.kind == "web"),
                "openings": sum(len(p.openings) for p in model.plates.values()),
            },
            "output": {"faces": len(manifest.faces), "edges": len(manifest.edges),
                       "vertices": len(manifest.vertices), **extra["counts"]},
        },
        "area": {"input_mm2": area_in, "output_mm2": area_out,
                 "relative_error": (area_out - area_in) / area_in if area_in else 0.0},
        "fixes": fixes_out,
        "warnings": warnings,
        "notes": list(model.notes) + notes,
        "webs": {str(k): v for k, v in sorted(extra["webs"].items())},
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
    }
    return Repaired(shape, manifest, report, snapped)


def fuse_until_valid(pieces, tolerance: float, parallel: bool, warnings: list[str]):
    """The general fuse with fuzzy value = tolerance; where OCCT's fuzzy intersection
    leaves an invalid face, the fuse is repeated with a tenth of the fuzzy value (the
    snapping before it has already closed the gaps at the points)."""
    fuzzy = tolerance
    while True:
        fused = general_fuse(pieces, fuzzy, parallel=parallel)
        fused.valid = BRepCheck_Analyzer(fused.result).IsValid()
        if fused.valid or fuzzy < 1e-4:
            return fused, fuzzy
        warnings.append(f"the fuse with fuzzy value {fuzzy:g} mm gave an invalid face; repeated with {fuzzy / 10:g} mm")
        fuzzy /= 10


def plate_thickness(model: Model, plate) -> float:
    return plate.thickness if plate.thickness is not None else DEFAULT_THICKNESS


def input_area(model: Model) -> float:
    """Plates (warped ones as bilinear patches) minus the part of every opening inside them."""
    from ..geom import corners_array, local_frame, opening_area_in, polygon_area, to_local

    total = 0.0
    for p in model.plates.values():
        corners = corners_array(model, p)
        total += polygon_area(corners)
        if p.openings:
            outline = to_local(corners, local_frame(corners))
            total -= sum(opening_area_in(o, outline) for o in p.openings)
    return total


def build_pieces(model: Model):
    pieces: list[Piece] = []
    layouts = {}
    warnings: list[str] = []
    notes: list[str] = []
    n = model.hints.elements_across_web
    defaulted = []
    webs = {}
    all_points = np.array([model.points[i].xyz for i in sorted(model.points)], dtype=float)
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if plate.kind == "web":
            corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
            webs[ident] = (oriented_corners(corners)[0], web_layout(plate, corners, n, model.tolerance, all_points))
    aligned = align(webs, model.tolerance, n)
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if plate.thickness is None:
            defaulted.append(ident)
        thickness = plate_thickness(model, plate)
        try:
            if plate.kind == "web":
                corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
                web, lay = web_pieces(plate, corners, thickness, n, model.tolerance, aligned[ident])
                pieces += web
                layouts[ident] = lay
                warnings += list(lay.problems)
            else:
                pieces += plate_pieces(model, plate, thickness)
        except GeometryError as exc:
            raise GeometryError(f"plate {ident}: {exc}") from None
    if defaulted:
        notes.append(f"{len(defaulted)} plate(s) carry no thickness and take the default {DEFAULT_THICKNESS:g} mm")
    for ident in sorted(model.rods):
        a, b = model.rods[ident].points
        pieces.append(Piece(edge(model.xyz(a), model.xyz(b)), "rod", ("rod", ident)))
    for ident in sorted(model.lines):
        a, b = model.lines[ident].points
        pieces.append(Piece(edge(model.xyz(a), model.xyz(b)), "line", ("line", ident)))
    for ident in sorted(model.response_points):
        xyz = _land_on_structure(model, np.array(model.response_points[ident].xyz))
        pieces.append(Piece(vertex(xyz), "response_point", ("response_point", ident)))
    return pieces, layouts, warnings, notes


def _land_on_structure(model: Model, xyz: np.ndarray) -> np.ndarray:
    """Project a response point within the tolerance of a planar plate onto it."""
    from ..geom import corners_array, distance_point_to_polygon, is_warped, local_frame

    best, best_point = math.inf, xyz
    for ident in sorted(model.plates):
        corners = corners_array(model, model.plates[ident])
        lo, hi = corners.min(axis=0) - model.tolerance, corners.max(axis=0) + model.tolerance
        if np.any(xyz < lo) or np.any(xyz > hi) or (len(corners) == 4 and is_warped(corners)):
            continue
        d = distance_point_to_polygon(xyz, corners)
        if d < best:
            origin, _, _, normal = local_frame(corners)
            best, best_point = d, xyz - np.dot(xyz - origin, normal) * normal
    return best_point if best <= model.tolerance else xyz


# --- describing the result ---------------------------------------------------------------

def _props(shape, surface: bool):
    props = GProp_GProps()
    if surface:
        BRepGProp.SurfaceProperties_s(shape, props)
    else:
        BRepGProp.LinearProperties_s(shape, props)
    c = props.CentreOfMass()
    return props.Mass(), [c.X(), c.Y(), c.Z()]


def _edge_midpoint(e) -> list[float]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    curve = BRepAdaptor_Curve(TopoDS.Edge_s(e))
    p = curve.Value((curve.FirstParameter() + curve.LastParameter()) / 2)
    return [p.X(), p.Y(), p.Z()]


def _rounded(values, digits=6):
    return [round(float(v), digits) for v in values]


def _face_outline_eta(face) -> float | None:
    """eta of the face's outer outline reduced to its corners (straight runs merged)."""
    from OCP.BRepTools import BRepTools, BRepTools_WireExplorer

    wire = BRepTools.OuterWire_s(TopoDS.Face_s(face))
    explorer = BRepTools_WireExplorer(wire)
    pts = []
    while explorer.More():
        v = explorer.CurrentVertex()
        p = BRep_Tool.Pnt_s(v)
        pts.append(np.array([p.X(), p.Y(), p.Z()]))
        explorer.Next()
    if len(pts) < 3:
        return None
    corners = []
    for i in range(len(pts)):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
        d1, d2 = b - a, c - b
        n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
        if n1 == 0 or n2 == 0:
            continue
        if np.dot(d1, d2) / (n1 * n2) < math.cos(math.radians(5)):
            corners.append(b)
    if len(corners) != 4:
        return None
    return outline_eta(np.array(corners))


def describe(model: Model, pieces: list[Piece], fused: FuseOutput, layouts):
    result_faces = shape_map(fused.result, TopAbs_FACE)
    warnings: list[str] = []
    fixes: list[dict] = []

    # faces: every output face and the pieces it came from
    faces: dict[int, _Face] = {}
    for piece in pieces:
        if piece.kind != "face":
            continue
        images = [image for own in piece.own_faces for image in fused.images(own)]
        if not images:
            warnings.append(f"{piece.entity[0]} {piece.entity[1]}: lost in the fuse (cut away entirely)")
        for image in images:
            k = result_faces.FindIndex(image)
            if k == 0:
                continue
            faces.setdefault(k, _Face(result_faces.FindKey(k))).pieces.append(piece)
    props = {k: _props(f.shape, True) for k, f in faces.items()}
    by_web: dict[int, list[int]] = {}
    for k, f in sorted(faces.items()):
        plates = sorted({p for piece in f.pieces for p in piece.source_plates})
        if len(plates) > 1:
            fixes.append({"kind": "merged_overlap", "entities": [f"plate {p}" for p in plates],
                          "distance": 0.0, "detail": "overlapping plates became one shared face"})
        if f.pieces[0].role == "web_strip":
            by_web.setdefault(f.pieces[0].web, []).append(k)
    # which strip each web face is: its centroid's place between the web's split lines
    for web_id, keys in by_web.items():
        corners = np.array([model.points[c].xyz for c in model.plates[web_id].corners], dtype=float)
        c, _ = oriented_corners(corners)
        st = web_parameters(c, np.array([props[k][1] for k in keys]))
        lay = layouts[web_id]
        for k, (s_c, t) in zip(keys, st):
            faces[k].strip = 1 + int(np.searchsorted(lay.fractions_at(float(np.clip(s_c, 0, 1))), t))

    # the faces' meshing order: web strips, then regular faces by descending eta, warped last
    entries = []
    for k, f in faces.items():
        area, centroid = props[k]
        role = f.pieces[0].role
        eta = _face_outline_eta(f.shape)
        group = 0 if role == "web_strip" else (2 if role == "warped" else 1)
        key = (group, -(round(eta, 6) if eta is not None else -1.0), tuple(_rounded(centroid, 3)), round(area, 3))
        entries.append((key, k, f, area, centroid, eta))
    entries.sort(key=lambda e: e[0])

    # what is kept besides the faces: rod pieces off the plates, response points
    face_shapes = [e[2].shape for e in entries]
    in_faces = compound(face_shapes)
    face_edges = shape_map(in_faces, TopAbs_EDGE)
    face_vertices = shape_map(in_faces, TopAbs_VERTEX)
    free_rod_edges = []
    for piece in pieces:
        if piece.kind != "rod":
            continue
        images = fused.images(piece.shape)
        on_plates = [e for e in images if face_edges.Contains(e)]
        if not on_plates:
            warnings.append(f"rod {piece.entity[1]}: touches no plate; it is meshed as beams on its own")
        for e in images:
            if not face_edges.Contains(e):
                free_rod_edges.append(e)
    for piece in pieces:
        if piece.kind == "line":
            images = fused.images(piece.shape)
            if not any(face_edges.Contains(e) for e in images):
                warnings.append(f"line {piece.entity[1]}: lies on no plate; it is dropped")
            elif not all(face_edges.Contains(e) for e in images):
                warnings.append(f"line {piece.entity[1]}: partly off the plates; the part off them is dropped")
    free_edge_map = TopTools_IndexedMapOfShape()
    unique_free = []
    for e in free_rod_edges:
        if not free_edge_map.Contains(e):
            free_edge_map.Add(e)
            unique_free.append(e)
    rod_vertices = shape_map(compound(unique_free), TopAbs_VERTEX) if unique_free else TopTools_IndexedMapOfShape()
    free_vertices = []
    for piece in pieces:
        if piece.kind != "response_point":
            continue
        images = fused.images(piece.shape)
        for v in images:
            if not face_vertices.Contains(v) and not rod_vertices.Contains(v):
                warnings.append(f"response point {piece.entity[1]}: lies on no plate or rod")
                free_vertices.append(v)

    final = compound(face_shapes + unique_free + free_vertices)
    fmap = shape_map(final, TopAbs_FACE)
    emap = shape_map(final, TopAbs_EDGE)
    vmap = shape_map(final, TopAbs_VERTEX)

    # edges: roles and sources from the history of the pieces' own edges
    edge_sources: dict[int, list[Source]] = {}
    edge_roles: dict[int, set[str]] = {}
    edge_divisions: dict[int, int] = {}
    edge_rod: dict[int, int] = {}

    def mark(shape, role, source=None, divisions=None, rod=None, local=None):
        for image in fused.images_through(local, shape):
            i = emap.FindIndex(image)
            if i == 0:
                continue
            edge_roles.setdefault(i, set()).add(role)
            if source is not None and source not in edge_sources.setdefault(i, []):
                edge_sources[i].append(source)
            if divisions is not None:
                edge_divisions[i] = divisions
            if rod is not None:
                edge_rod.setdefault(i, rod)

    for piece in pieces:
        kind, ident = piece.entity
        if piece.kind == "face":
            outer, inner = outer_and_inner_edges(piece.built_face)
            for e in outer:
                mark(e, "plate_boundary", Source("plate", ident), local=piece.local)
            for e in inner:
                mark(e, "opening", Source("plate", ident), local=piece.local)
            if piece.role == "web_strip":
                for e in _edges_matching(piece.built_face, piece.short_edges):
                    mark(e, "web_height", Source("plate", ident), divisions=1, local=piece.local)
                for e in piece.split_edges:
                    mark(e, "web_strip_boundary", Source("plate", ident), local=piece.local)
                for e in piece.stiffener_edges:
                    mark(e, "virtual_stiffener", Source("plate", ident), divisions=1, local=piece.local)
                    mark(e, "web_height", local=piece.local)
        elif piece.kind == "rod":
            mark(piece.shape, "rod", Source("rod", ident), rod=ident)
        elif piece.kind == "line":
            mark(piece.shape, "imprint_line", Source("line", ident))

    # long edges shared by two strips of the same web
    edge_faces = ancestors(final, TopAbs_EDGE, TopAbs_FACE)
    face_index_of = {id(e[2]): fmap.FindIndex(e[2].shape) for e in entries}
    strip_of_face: dict[int, tuple[int, int]] = {}
    for e in entries:
        f = e[2]
        if f.strip is not None:
            strip_of_face[face_index_of[id(f)]] = (f.pieces[0].web, f.strip)
    for i in range(1, emap.Extent() + 1):
        key = emap.FindKey(i)
        if not edge_faces.Contains(key):
            continue
        webs = [strip_of_face.get(fmap.FindIndex(face)) for face in to_list(edge_faces.FindFromKey(key))]
        webs = [w for w in webs if w is not None]
        if len({w[0] for w in webs}) == 1 and len({w[1] for w in webs}) == 2:
            edge_roles.setdefault(i, set()).add("web_strip_boundary")

    # embedded (internal) edges and vertices of each face, as a mesher must embed them
    face_entries: list[FaceEntry] = []
    sizes = mesh_sizes(model, layouts)
    for order, (key, k, f, area, centroid, eta) in enumerate(entries):
        index = fmap.FindIndex(f.shape)
        first = f.pieces[0]
        sources = []
        if first.role == "web_strip" and first.legacy_strips:
            sources.append(Source("plate", first.legacy_strips[f.strip - 1]))
        for piece in f.pieces:
            if piece.legacy_strips:
                continue  # the strip's own legacy id stands for this web
            for p in piece.source_plates:
                if Source("plate", p) not in sources:
                    sources.append(Source("plate", p))
        web = None
        target = sizes.target_size
        if first.role == "web_strip":
            web = WebStrip(first.web, f.strip, model.hints.elements_across_web)
            height = first.strip_heights[f.strip - 1]
            target = min(target, max(height, sizes.min_size))
        face_entries.append(FaceEntry(
            index=index, sources=sources, role=first.role, thickness=first.thickness, target_size=round(target, 6),
            order=order, area=round(area, 6), centroid=_rounded(centroid), web=web,
            eta=None if eta is None else round(eta, 6),
            embedded_edges=sorted(emap.FindIndex(e) for e in internal_edges(f.shape)),
            embedded_vertices=sorted(vmap.FindIndex(v) for v in internal_vertices(f.shape)),
        ))
    if [f.index for f in face_entries] != list(range(1, len(face_entries) + 1)):
        raise GeometryError("internal: face numbering does not follow the meshing order")

    edge_entries = []
    for i in range(1, emap.Extent() + 1):
        e = emap.FindKey(i)
        length, _ = _props(e, False)
        roles = sorted(edge_roles.get(i, set()))
        if not roles:
            roles = ["plate_boundary"]
        edge_entries.append(EdgeEntry(
            index=i, sources=edge_sources.get(i, []), roles=roles, length=round(length, 6),
            midpoint=_rounded(_edge_midpoint(e)), divisions=edge_divisions.get(i), rod=edge_rod.get(i),
        ))

    vertex_sources: dict[int, list[Source]] = {}
    vertex_roles: dict[int, set[str]] = {}
    for piece in pieces:
        kind, ident = piece.entity
        if piece.kind == "response_point":
            for image in fused.images(piece.shape):
                i = vmap.FindIndex(image)
                if i:
                    vertex_sources.setdefault(i, []).append(Source("response_point", ident))
                    vertex_roles.setdefault(i, set()).add("response_point")
        elif piece.kind == "rod":
            for v in sub_shapes(piece.shape, TopAbs_VERTEX):
                for image in fused.images(v):
                    i = vmap.FindIndex(image)
                    if i:
                        vertex_roles.setdefault(i, set()).add("rod_end")
    corner_xyz = {}
    for ident in sorted(model.plates):
        for c in model.plates[ident].corners:
            corner_xyz[c] = model.points[c].xyz
    corner_lookup = {tuple(np.round(xyz, 6)): pid for pid, xyz in corner_xyz.items()}
    vertex_entries = []
    for i in range(1, vmap.Extent() + 1):
        p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(vmap.FindKey(i)))
        xyz = [p.X(), p.Y(), p.Z()]
        sources = vertex_sources.get(i, [])
        roles = vertex_roles.get(i, set())
        pid = corner_lookup.get(tuple(np.round(xyz, 6)))
        if pid is not None:
            sources = [Source("point", pid)] + sources
            roles = roles | {"corner"}
        vertex_entries.append(VertexEntry(index=i, xyz=_rounded(xyz), sources=sources, roles=sorted(roles)))

    manifest = Manifest(
        units=model.units, tolerance=model.tolerance, sizes=sizes, faces=face_entries, edges=edge_entries,
        vertices=vertex_entries, model=model.name,
    )

    # topology counts: shared and free edges, plates connected to nothing
    free_edges = shared_edges = 0
    plate_neighbours: dict[int, set[int]] = {}
    for i in range(1, emap.Extent() + 1):
        key = emap.FindKey(i)
        if not edge_faces.Contains(key):
            continue
        adjacent = [fmap.FindIndex(face) for face in to_list(edge_faces.FindFromKey(key))]
        unique = sorted(set(adjacent))
        if len(unique) == 1:
            free_edges += 1 if "opening" not in edge_roles.get(i, ()) else 0
        else:
            shared_edges += 1
        plates_here = {s.id for f in unique for s in face_entries[f - 1].sources}
        for p in plates_here:
            plate_neighbours.setdefault(p, set()).update(plates_here - {p})
    for p in sorted(plate_neighbours):
        if not plate_neighbours[p] and len(model.plates) > 1:
            warnings.append(f"plate {p}: connected to no other plate")
    webs = {
        ident: {"ratios": list(lay.ratios), "ratios_at_end": list(lay.ratios_end), "resplit": lay.resplit,
                "aligned_with": list(lay.aligned_with), "virtual_stiffeners": len(lay.stiffeners),
                "replaces_strips": list(model.plates[ident].legacy_strips) if lay.resplit else []}
        for ident, lay in layouts.items()
    }
    counts = {"shared_edges": shared_edges, "free_edges": free_edges,
              "free_rod_edges": len(unique_free), "embedded_edges": sum(len(f.embedded_edges) for f in face_entries)}
    return final, manifest, {"warnings": warnings, "fixes": fixes, "webs": webs, "counts": counts}


def _edges_matching(face, segments, tol: float = 1e-6):
    """The face's edges whose end points are the given segments' (built by us, exact)."""
    out = []
    for e in sub_shapes(face, TopAbs_EDGE):
        vs = sub_shapes(e, TopAbs_VERTEX)
        if len(vs) < 2:
            continue
        pts = []
        for v in vs[:2]:
            p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(v))
            pts.append(np.array([p.X(), p.Y(), p.Z()]))
        for a, b in segments:
            if (np.linalg.norm(pts[0] - a) < tol and np.linalg.norm(pts[1] - b) < tol) or (
                np.linalg.norm(pts[0] - b) < tol and np.linalg.norm(pts[1] - a) < tol
            ):
                out.append(e)
                break
    return out


def mesh_sizes(model: Model, layouts) -> MeshSizes:
    h = model.hints
    strip_heights = [lay.height * min(lay.ratios) for lay in layouts.values()]
    if h.target_size is not None:
        target = h.target_size
    else:
        from ..geom import corners_array

        spans = [np.ptp(corners_array(model, p), axis=0).max() for p in model.plates.values()]
        target = float(np.median(spans)) / 8 if spans else 100.0
        if strip_heights:
            target = min(target, max(strip_heights) * 1.5)
    min_size = h.min_size if h.min_size is not None else target / 10
    max_size = h.max_size if h.max_size is not None else target * 2
    max_size = max(max_size, target)
    min_size = min(min_size, target)
    return MeshSizes(target_size=float(target), min_size=float(min_size), max_size=float(max_size),
                     elements_across_web=h.elements_across_web)
