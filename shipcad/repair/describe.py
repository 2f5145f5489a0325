"""Describing the fused result for a mesher: the BREP to keep and its manifest.

Every output face, edge and vertex is traced back to the pieces it came from through
the fuse's history (and, for webs, the history of their local split first), then
the faces are put in meshing order and numbered, and the manifest is written from
that numbering. The steps, in order:

1. `collect_faces`: output faces and the pieces (plates) each came from;
2. `classify_strips`: which strip of its web each web face is;
3. `meshing_order`: web strips, then regular faces by descending eta, warped last;
4. `kept_besides_faces`: rod pieces off the plates and response points off everything;
5. `edge_provenance`: roles, sources, divisions and rods of every edge;
6. `face_entries`, `edge_entries`, `vertex_entries`: the manifest;
7. `topology_counts`: shared and free edges, plates connected to nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product

import numpy as np
from OCP.BRep import BRep_Tool
from OCP.BRepGProp import BRepGProp
from OCP.GProp import GProp_GProps
from OCP.TopoDS import TopoDS, TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape

from mesher.manifest import (
    EdgeEntry,
    FaceEntry,
    Manifest,
    MeshSizes,
    PlateEntry,
    RodEntry,
    Source,
    VertexEntry,
    WebStrip,
    share_equal_lists,
)

from ..errors import GeometryError
from ..model import Model
from .faces import Piece
from .fuse import (
    TopAbs_EDGE,
    TopAbs_FACE,
    TopAbs_VERTEX,
    FuseOutput,
    compound,
    internal_vertices,
    outer_and_inner_edges,
    shape_map,
    sub_shapes,
)
from .short_edges import FaceEdges
from .webs import oriented_corners, web_parameters


@dataclass
class OutputFace:
    shape: TopoDS_Shape
    pieces: list[Piece] = field(default_factory=list)
    strip: int | None = None
    area: float = 0.0
    centroid: list[float] = field(default_factory=list)
    eta: float | None = None


@dataclass
class EdgeProvenance:
    sources: dict[int, list[Source]] = field(default_factory=dict)
    roles: dict[int, set[str]] = field(default_factory=dict)
    divisions: dict[int, int] = field(default_factory=dict)
    rod: dict[int, int] = field(default_factory=dict)


class Numbering:
    """The kept shape and the 1-based numbering of its faces, edges and vertices."""

    def __init__(self, shape: TopoDS_Shape):
        self.shape = shape
        self.faces = shape_map(shape, TopAbs_FACE)
        self.edges = shape_map(shape, TopAbs_EDGE)
        self.vertices = shape_map(shape, TopAbs_VERTEX)
        self._faces_of_edge: dict[int, list[int]] | None = None
        self._walked: FaceEdges | None = None

    def faces_of_edge(self, i: int) -> list[int]:
        """The faces an edge bounds, once per time the face holds it (as
        `TopExp::MapShapesAndAncestors` lists them), found for every edge in one walk
        over the faces' edges the first time one is asked for (two steps ask for all)."""
        if self._faces_of_edge is None:
            self._walk()
        return self._faces_of_edge.get(i, [])

    def face_edges(self) -> FaceEdges:
        """Every face's edges as the shape checks take them (`short_edges.FaceEdges`),
        from the same walk as `faces_of_edge` (30 x 30 grid: 1.8 s when walked again)."""
        if self._walked is None:
            self._walk()
        return self._walked

    def _walk(self) -> None:
        self._walked = FaceEdges(self.shape, maps=(self.faces, self.edges, self.vertices))
        found: dict[int, list[int]] = {}
        for k, edges in enumerate(self._walked.of_face, start=1):
            for i in edges:
                found.setdefault(i, []).append(k)
        self._faces_of_edge = found


def describe(model: Model, pieces: list[Piece], fused: FuseOutput, layouts, sizes: MeshSizes,
             input_model: Model | None = None, on_shape=None, history_done=None):
    """`input_model`: the model as read, whose corner and end order the decks' side
    numbering and flange default follow (the repair works on a canonical order).
    `on_shape(shape)`: called with the result's shape as soon as it is made, before the
    manifest is (`shipcad run`'s repair writes geometry.brep there, for the meshing
    process to read while the rest is described). `history_done()`: called once nothing
    more is asked of the fuse's history or of the pieces' shapes, before the manifest's
    entries are made (the caller may free them then: `pipeline.repair`)."""
    warnings: list[str] = []
    fixes: list[dict] = []
    faces = collect_faces(pieces, fused, warnings, fixes, model.label)
    classify_strips(model, faces, layouts)
    ordered = meshing_order(faces)
    face_shapes = [f.shape for f in ordered]
    free_edges, free_vertices = kept_besides_faces(pieces, fused, face_shapes, warnings)
    numbering = Numbering(compound(face_shapes + free_edges + free_vertices))
    if on_shape is not None:
        on_shape(numbering.shape)

    provenance = edge_provenance(pieces, fused, numbering)
    vertices = vertex_entries(model, pieces, fused, numbering)
    if history_done is not None:
        history_done()
    mark_strip_boundaries(ordered, numbering, provenance)
    manifest = share_equal_lists(Manifest(
        units=model.units, tolerance=model.tolerance, sizes=sizes,
        faces=face_entries(model, ordered, numbering, sizes), edges=edge_entries(numbering, provenance),
        vertices=vertices, model=model.name,
        **deck_entries(model, input_model or model),
    ))
    counts = topology_counts(model, numbering, provenance, manifest.faces, warnings)
    counts["free_rod_edges"] = len(free_edges)
    counts["embedded_edges"] = sum(len(f.embedded_edges) for f in manifest.faces)
    return numbering.shape, manifest, {"warnings": warnings, "fixes": fixes, "webs": web_summary(model, layouts),
                                       "counts": counts, "face_edges": numbering.face_edges()}


# --- faces -------------------------------------------------------------------------------

def collect_faces(pieces, fused: FuseOutput, warnings, fixes, label) -> dict[int, OutputFace]:
    """Output faces (by their index in the fuse result) and the pieces they came from;
    `label(kind, id)` names an entity as the input file does."""
    result_faces = shape_map(fused.result, TopAbs_FACE)
    faces: dict[int, OutputFace] = {}
    for piece in pieces:
        if piece.kind != "face":
            continue
        images = [image for own in piece.own_faces for image in fused.images(own, piece)]
        if not images:
            warnings.append(f"{label(*piece.entity)}: lost in the fuse (cut away entirely)")
        for image in images:
            k = result_faces.FindIndex(image)
            if k:
                faces.setdefault(k, OutputFace(result_faces.FindKey(k))).pieces.append(piece)
    for k, f in sorted(faces.items()):
        f.area, f.centroid = _props(f.shape, True)
        plates = sorted({p for piece in f.pieces for p in piece.source_plates})
        if len(plates) > 1:
            fixes.append({"kind": "merged_overlap", "entities": [label("plate", p) for p in plates],
                          "distance": 0.0, "detail": "overlapping plates became one shared face"})
    return faces


def classify_strips(model: Model, faces: dict[int, OutputFace], layouts) -> None:
    """Which strip each web face is: its centroid's place between the web's split lines."""
    by_web: dict[int, list[int]] = {}
    for k, f in sorted(faces.items()):
        if f.pieces[0].role == "web_strip":
            by_web.setdefault(f.pieces[0].web, []).append(k)
    for web_id, keys in by_web.items():
        corners = np.array([model.points[c].xyz for c in model.plates[web_id].corners], dtype=float)
        c, _ = oriented_corners(corners)
        st = web_parameters(c, np.array([faces[k].centroid for k in keys]))
        lay = layouts[web_id]
        for k, (s_c, t) in zip(keys, st):
            faces[k].strip = 1 + int(np.searchsorted(lay.fractions_at(float(np.clip(s_c, 0, 1))), t))


def meshing_order(faces: dict[int, OutputFace]) -> list[OutputFace]:
    """Web strips, then regular faces by descending eta, warped last; ties by place."""
    keyed = []
    for f, eta in zip(faces.values(), outline_etas([f.shape for f in faces.values()])):
        f.eta = eta
    for f in faces.values():
        role = f.pieces[0].role
        group = 0 if role == "web_strip" else (2 if role == "warped" else 1)
        key = (group, -(round(f.eta, 6) if f.eta is not None else -1.0), tuple(_rounded(f.centroid, 3)),
               round(f.area, 3))
        keyed.append((key, f))
    keyed.sort(key=lambda item: item[0])
    return [f for _, f in keyed]


def kept_besides_faces(pieces, fused: FuseOutput, face_shapes, warnings) -> tuple[list, list]:
    """Rod pieces off the plates (beams on their own) and response points off everything."""
    in_faces = compound(face_shapes)
    face_edges = shape_map(in_faces, TopAbs_EDGE)
    face_vertices = shape_map(in_faces, TopAbs_VERTEX)
    free_map = TopTools_IndexedMapOfShape()
    free_edges = []
    for piece in pieces:
        if piece.kind not in ("rod", "line"):
            continue
        images = fused.images(piece.shape, piece)
        on_plates = [e for e in images if face_edges.Contains(e)]
        kind, ident = piece.entity
        if piece.kind == "line":
            if not on_plates:
                warnings.append(f"line {ident}: lies on no plate; it is dropped")
            elif len(on_plates) < len(images):
                warnings.append(f"line {ident}: partly off the plates; the part off them is dropped")
            continue
        if not on_plates:
            warnings.append(f"rod {ident}: touches no plate; it is meshed as beams on its own")
        for e in images:
            if not face_edges.Contains(e) and not free_map.Contains(e):
                free_map.Add(e)
                free_edges.append(e)
    rod_vertices = shape_map(compound(free_edges), TopAbs_VERTEX)
    free_vertices = []
    for piece in pieces:
        if piece.kind != "response_point":
            continue
        for v in fused.images(piece.shape, piece):
            if not face_vertices.Contains(v) and not rod_vertices.Contains(v):
                warnings.append(f"response point {piece.entity[1]}: lies on no plate or rod")
                free_vertices.append(v)
    return free_edges, free_vertices


# --- edges -------------------------------------------------------------------------------

def edge_provenance(pieces, fused: FuseOutput, numbering: Numbering) -> EdgeProvenance:
    """Roles and sources of every edge, from the history of the pieces' own edges."""
    out = EdgeProvenance()

    def mark(shape, role, source=None, divisions=None, rod=None, local=None):
        for image in fused.images_through(local, shape, piece):
            i = numbering.edges.FindIndex(image)
            if i == 0:
                continue
            out.roles.setdefault(i, set()).add(role)
            if source is not None and source not in out.sources.setdefault(i, []):
                out.sources[i].append(source)
            if divisions is not None:
                out.divisions[i] = divisions
            if rod is not None:
                out.rod.setdefault(i, rod)

    for piece in pieces:
        kind, ident = piece.entity
        if piece.kind == "face":
            source = Source("plate", ident)
            outer, inner = outer_and_inner_edges(piece.built_face)
            for e in outer:
                mark(e, "plate_boundary", source, local=piece.local)
            for e in inner:
                mark(e, "opening", source, local=piece.local)
            if piece.role == "web_strip":
                for e in _edges_matching(piece.built_face, piece.short_edges):
                    mark(e, "web_height", source, divisions=1, local=piece.local)
                for e in piece.split_edges:
                    mark(e, "web_strip_boundary", source, local=piece.local)
                for e in piece.stiffener_edges:
                    mark(e, "virtual_stiffener", source, divisions=1, local=piece.local)
                    mark(e, "web_height", local=piece.local)
        elif piece.kind == "rod":
            mark(piece.shape, "rod", Source("rod", ident), rod=ident)
        elif piece.kind == "line":
            mark(piece.shape, "imprint_line", Source("line", ident))
        elif piece.kind == "web_cut":  # a web's cut carried across its flange
            mark(piece.shape, "virtual_stiffener", Source("plate", ident))
        elif piece.kind == "triangle_split":  # a triangular plate cut into three quads
            mark(piece.shape, "triangle_split", Source("plate", ident))
    return out


def mark_strip_boundaries(ordered: list[OutputFace], numbering: Numbering, provenance: EdgeProvenance) -> None:
    """Long edges shared by two strips of the same web."""
    strip_of_face = {numbering.faces.FindIndex(f.shape): (f.pieces[0].web, f.strip)
                     for f in ordered if f.strip is not None}
    for i in range(1, numbering.edges.Extent() + 1):
        webs = [strip_of_face.get(k) for k in numbering.faces_of_edge(i)]
        webs = [w for w in webs if w is not None]
        if len({w[0] for w in webs}) == 1 and len({w[1] for w in webs}) == 2:
            provenance.roles.setdefault(i, set()).add("web_strip_boundary")


def _edges_matching(face, segments, tol: float = 1e-6):
    """The face's edges whose end points are the given segments' (built by us, exact)."""
    out = []
    for e in sub_shapes(face, TopAbs_EDGE):
        vs = sub_shapes(e, TopAbs_VERTEX)
        if len(vs) < 2:
            continue
        pts = [_point(v) for v in vs[:2]]
        for a, b in segments:
            if (np.linalg.norm(pts[0] - a) < tol and np.linalg.norm(pts[1] - b) < tol) or (
                np.linalg.norm(pts[0] - b) < tol and np.linalg.norm(pts[1] - a) < tol
            ):
                out.append(e)
                break
    return out


# --- the manifest ------------------------------------------------------------------------

def face_entries(model: Model, ordered: list[OutputFace], numbering: Numbering, sizes: MeshSizes) -> list[FaceEntry]:
    """The manifest's faces, in meshing order (face k of the numbering is the k-th); a
    face's embedded edges are the INTERNAL ones the numbering's walk met in it
    (`FaceEdges.internal`: walking the faces again for them took 1.1 s of the 30 x 30
    grid's description)."""
    embedded = numbering.face_edges().internal
    entries = []
    for order, f in enumerate(ordered):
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
            target = min(target, max(first.strip_heights[f.strip - 1], sizes.min_size))
        index = numbering.faces.FindIndex(f.shape)
        entries.append(FaceEntry(
            index=index, sources=sources, role=first.role, thickness=first.thickness,
            target_size=round(target, 6), order=order, area=round(f.area, 6), centroid=_rounded(f.centroid),
            web=web, eta=None if f.eta is None else round(f.eta, 6),
            embedded_edges=sorted(embedded.get(index, ())),
            embedded_vertices=sorted(numbering.vertices.FindIndex(v) for v in _inner_vertices(f.shape)),
        ))
    if [f.index for f in entries] != list(range(1, len(entries) + 1)):
        raise GeometryError("internal: face numbering does not follow the meshing order")
    return entries


def edge_entries(numbering: Numbering, provenance: EdgeProvenance) -> list[EdgeEntry]:
    entries = []
    for i in range(1, numbering.edges.Extent() + 1):
        e = numbering.edges.FindKey(i)
        length, _ = _props(e, False)
        entries.append(EdgeEntry(
            index=i, sources=provenance.sources.get(i, []), roles=sorted(provenance.roles.get(i, {"plate_boundary"})),
            length=round(length, 6), midpoint=_rounded(_edge_midpoint(e)), divisions=provenance.divisions.get(i),
            rod=provenance.rod.get(i),
        ))
    return entries


def vertex_entries(model: Model, pieces, fused: FuseOutput, numbering: Numbering) -> list[VertexEntry]:
    sources: dict[int, list[Source]] = {}
    roles: dict[int, set[str]] = {}
    for piece in pieces:
        kind, ident = piece.entity
        if piece.kind == "response_point":
            for image in fused.images(piece.shape, piece):
                i = numbering.vertices.FindIndex(image)
                if i:
                    sources.setdefault(i, []).append(Source("response_point", ident))
                    roles.setdefault(i, set()).add("response_point")
        elif piece.kind == "rod":
            for v in sub_shapes(piece.shape, TopAbs_VERTEX):
                for image in fused.images(v, piece):
                    i = numbering.vertices.FindIndex(image)
                    if i:
                        roles.setdefault(i, set()).add("rod_end")
    points = np.array([_point(numbering.vertices.FindKey(i)) for i in range(1, numbering.vertices.Extent() + 1)],
                      dtype=float).reshape(-1, 3)
    corners = CornerLookup(model).find_all(points)
    entries = []
    for i, (xyz, pid) in enumerate(zip(points, corners), start=1):
        here_sources = sources.get(i, [])
        here_roles = roles.get(i, set())
        if pid is not None:
            here_sources = [Source("point", pid)] + here_sources
            here_roles = here_roles | {"corner"}
        entries.append(VertexEntry(index=i, xyz=_rounded(xyz), sources=here_sources, roles=sorted(here_roles)))
    return entries


class CornerLookup:
    """The input point a vertex of the result stands at. The fuse may leave a vertex a
    few millionths of a mm off its point (where it merged coincident vertices of
    several plates), so a vertex not at a point to 6 decimals takes the nearest point
    within `CORNER_REACH`."""

    CORNER_REACH = 1e-3

    def __init__(self, model: Model):
        self.exact: dict[tuple, int] = {}
        self.near: dict[tuple, list[tuple[np.ndarray, int]]] = {}
        for ident in sorted(model.plates):
            for c in model.plates[ident].corners:
                xyz = np.asarray(model.points[c].xyz, dtype=float)
                self.exact[tuple(np.round(xyz, 6))] = c
                self.near.setdefault(self._cell(xyz), []).append((xyz, c))
        self.reached = self._reached(np.array([xyz for here in self.near.values() for xyz, _ in here]))

    REACHED_CELL = 8 * CORNER_REACH

    def _reached(self, points: np.ndarray) -> set[tuple]:
        """The cells of side `REACHED_CELL` (centred on its multiples, as round coordinates
        are) that hold a point within twice the reach of an input point: mostly the one
        holding the point. A vertex in no such cell is beyond the reach of every point,
        as most vertices of the result are (where the fuse split an edge): those need no
        search of the 27 cells around them."""
        reached: set[tuple] = set()
        if len(points) == 0:
            return reached
        low = self._reach_cells(points - 2 * self.CORNER_REACH).tolist()
        high = self._reach_cells(points + 2 * self.CORNER_REACH).tolist()
        for (x0, y0, z0), (x1, y1, z1) in zip(low, high):
            reached.update(product(range(x0, x1 + 1), range(y0, y1 + 1), range(z0, z1 + 1)))
        return reached

    def _reach_cells(self, points: np.ndarray) -> np.ndarray:
        return np.floor(points / self.REACHED_CELL + 0.5).astype(np.int64)

    def _cell(self, xyz) -> tuple:
        return tuple(int(v) for v in np.floor(np.asarray(xyz) / self.CORNER_REACH))

    def find_all(self, points: np.ndarray, chunk: int = 4096) -> list[int | None]:
        """`find` of each row of `points` ((n, 3)), rounded and placed in cells `chunk`
        rows at a time."""
        out: list[int | None] = []
        for start in range(0, len(points), chunk):
            rows = points[start:start + chunk]
            keys = np.round(rows, 6).tolist()
            cells = self._reach_cells(rows).tolist()
            for xyz, key, cell in zip(rows, keys, cells):
                found = self.exact.get(tuple(key))
                if found is None and tuple(cell) in self.reached:
                    found = self.find(xyz)
                out.append(found)
        return out

    def find(self, xyz: np.ndarray) -> int | None:
        found = self.exact.get(tuple(np.round(xyz, 6)))
        if found is not None:
            return found
        cx, cy, cz = self._cell(xyz)
        best = None
        for key in ((cx + i, cy + j, cz + k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)):
            for point, c in self.near.get(key, ()):
                d = float(np.linalg.norm(point - xyz))
                if d <= self.CORNER_REACH and (best is None or (d, c) < best):
                    best = (d, c)
        return None if best is None else best[1]


def deck_entries(model: Model, input_model: Model) -> dict:
    """The materials, plates and rods as the decks need them (manifest fields): the
    repaired positions, in the order the input lists corners and ends."""
    def direction(v):
        return None if v is None else [float(c) for c in v]

    def as_written(ids, written):
        """The repaired points `ids` turned (never reversed) to start where the input's loop does."""
        here = np.array([model.xyz(i) for i in ids])
        if written is None or len(written) != len(ids):
            return [_rounded(p) for p in here]
        there = np.array([input_model.xyz(i) for i in written])
        shift = min(range(len(ids)), key=lambda k: (float(np.linalg.norm(np.roll(here, -k, axis=0) - there)), k))
        return [_rounded(p) for p in np.roll(here, -shift, axis=0)]

    def ends_as_written(rod):
        written = input_model.rods.get(rod.id)
        here = [model.xyz(i) for i in rod.points]
        if written is not None:
            first = np.array(input_model.xyz(written.points[0]))
            if np.linalg.norm(np.subtract(here[1], first)) < np.linalg.norm(np.subtract(here[0], first)):
                here = here[::-1]
        return [_rounded(p) for p in here]

    plates = []
    for _, p in sorted(model.plates.items()):
        written = input_model.plates.get(p.id)
        corners = as_written(p.corners, written.corners if written is not None else None)
        plates.append(PlateEntry(id=p.id, material=p.material, normal=direction(p.normal), corners=corners))
    return {
        "materials": [model.materials[name] for name in sorted(model.materials)],
        "plates": plates,
        "rods": [RodEntry(id=r.id, kind=r.kind, material=r.material, profile=r.profile, side=direction(r.side),
                          flange=direction(r.flange), points=ends_as_written(r))
                 for _, r in sorted(model.rods.items())],
    }


# --- counts and summaries ------------------------------------------------------------------

def topology_counts(model: Model, numbering: Numbering, provenance: EdgeProvenance, faces: list[FaceEntry],
                    warnings: list[str]) -> dict:
    """Shared and free edges (opening edges are not free edges), plates connected to nothing."""
    free_edges = shared_edges = 0
    neighbours: dict[int, set[int]] = {}
    for i in range(1, numbering.edges.Extent() + 1):
        adjacent = sorted(set(numbering.faces_of_edge(i)))
        if not adjacent:
            continue
        if len(adjacent) == 1:
            free_edges += 1 if "opening" not in provenance.roles.get(i, ()) else 0
        else:
            shared_edges += 1
        plates_here = {s.id for f in adjacent for s in faces[f - 1].sources}
        for p in plates_here:
            neighbours.setdefault(p, set()).update(plates_here - {p})
    for p in sorted(neighbours):
        if not neighbours[p] and len(model.plates) > 1:
            warnings.append(f"plate {p}: connected to no other plate")
    return {"shared_edges": shared_edges, "free_edges": free_edges}


def web_summary(model: Model, layouts) -> dict:
    return {
        ident: {"ratios": list(lay.ratios), "ratios_at_end": list(lay.ratios_end), "resplit": lay.resplit,
                "aligned_with": list(lay.aligned_with), "virtual_stiffeners": len(lay.stiffeners),
                "replaces_strips": list(model.plates[ident].legacy_strips) if lay.resplit else []}
        for ident, lay in layouts.items()
    }


# --- small kernel helpers ------------------------------------------------------------------

def _props(shape, surface: bool):
    props = GProp_GProps()
    if surface:
        BRepGProp.SurfaceProperties_s(shape, props)
    else:
        BRepGProp.LinearProperties_s(shape, props)
    return props.Mass(), list(props.CentreOfMass().Coord())


def _point(vertex) -> np.ndarray:
    return np.array(BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertex)).Coord())


def _edge_midpoint(e) -> list[float]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    curve = BRepAdaptor_Curve(TopoDS.Edge_s(e))
    return list(curve.Value((curve.FirstParameter() + curve.LastParameter()) / 2).Coord())


def _inner_vertices(face) -> list:
    """`internal_vertices`, asked only of a face with a vertex outside its edges (nearly
    none has one): it builds a map of the face's edge ends first."""
    from OCP.TopExp import TopExp_Explorer

    if not TopExp_Explorer(face, TopAbs_VERTEX, TopAbs_EDGE).More():
        return []
    return internal_vertices(face)


def _rounded(values, digits=6):
    return [round(float(v), digits) for v in values]


def outline_etas(faces) -> list[float | None]:
    """eta of each face's outer outline reduced to its corners (straight runs merged),
    None where the outline has not 4 corners; the quads' eta computed in one call."""
    from metrics.quality import quad_eta

    corners = outline_corners(faces)
    quads = [i for i, c in enumerate(corners) if c is not None and len(c) == 4]
    out: list[float | None] = [None] * len(faces)
    if quads:
        points = np.concatenate([corners[i] for i in quads])
        etas = quad_eta(points, np.arange(len(points)).reshape(-1, 4))
        for i, eta in zip(quads, etas):
            out[i] = float(eta)
    return out


def outline_corners(faces) -> list[np.ndarray | None]:
    """Per face, the corners of its outer wire: the vertices where it turns by more than 5
    degrees (None for a wire of fewer than 3 vertices). The turns of all the faces are
    measured in one pass: per vertex, the same arithmetic as face by face."""
    from OCP.BRepTools import BRepTools, BRepTools_WireExplorer

    loops: list[list[tuple[float, float, float]]] = []
    point, outer, as_face = BRep_Tool.Pnt_s, BRepTools.OuterWire_s, TopoDS.Face_s
    for face in faces:  # 257,712 vertices on the 30 x 30 grid: as few calls a vertex as can be
        explorer = BRepTools_WireExplorer(outer(as_face(face)))
        more, current, step = explorer.More, explorer.CurrentVertex, explorer.Next
        pts = []
        while more():
            pts.append(point(current()).Coord())
            step()
        loops.append(pts)
    sizes = np.array([len(pts) for pts in loops], dtype=np.int64)
    p = np.array([xyz for pts in loops for xyz in pts], dtype=float).reshape(-1, 3)
    face_start = np.cumsum(sizes) - sizes
    start = np.repeat(face_start, sizes)
    size = np.repeat(sizes, sizes)
    local = np.arange(len(p)) - start
    before, after = start + (local - 1) % np.maximum(size, 1), start + (local + 1) % np.maximum(size, 1)
    d_in, d_out = p - p[before], p[after] - p
    n_in, n_out = np.linalg.norm(d_in, axis=1), np.linalg.norm(d_out, axis=1)
    ok = (n_in > 0) & (n_out > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = np.einsum("ij,ij->i", d_in, d_out) / (n_in * n_out)
    corner = ok & (cosine < math.cos(math.radians(5)))
    out: list[np.ndarray | None] = []
    for k, n in enumerate(sizes.tolist()):
        if n < 3:
            out.append(None)
            continue
        here = slice(int(face_start[k]), int(face_start[k]) + n)
        out.append(p[here][corner[here]])
    return out


def _outline_corners(face) -> np.ndarray | None:
    """`outline_corners` of one face."""
    return outline_corners([face])[0]
