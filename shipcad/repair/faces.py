"""Plates to kernel shapes: planar and warped faces, openings, web strips, virtual stiffeners.

Every shape built here is recorded as a `Piece` saying which entity it came from
and what it is for; the general fuse's history then carries that to the output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakePolygon,
    BRepBuilderAPI_MakeVertex,
    BRepBuilderAPI_MakeWire,
)
from OCP.GC import GC_MakeArcOfCircle
from OCP.Geom import Geom_BezierSurface
from OCP.gp import gp_Pnt
from OCP.ShapeFix import ShapeFix_Face
from OCP.TColgp import TColgp_Array2OfPnt
from OCP.TopoDS import TopoDS, TopoDS_Shape

from ..errors import GeometryError
from ..geom import is_warped, local_frame, opening_outline_2d, points_in_polygon, to_local
from ..model import Model, Opening, Plate


@dataclass
class Piece:
    """One argument of the general fuse and where it came from."""

    shape: TopoDS_Shape
    kind: str
    """"face", "rod", "line", "web_split", "virtual_stiffener", "web_cut", "triangle_split",
    "response_point"."""
    entity: tuple[str, int]
    """("plate", 17), ("rod", 3), ... the source entity."""
    role: str = ""
    """For faces: regular | warped | flange | web_strip | web_band."""
    thickness: float | None = None
    web: int | None = None
    strip_heights: tuple[float, ...] = ()
    legacy_strips: tuple[int, ...] = ()
    """Legacy input: the ids of the strips, bottom to top, that a web not re-split keeps."""
    short_edges: list = field(default_factory=list)
    """Edges across the web height (one strip each): meshed with exactly one element."""
    source_plates: tuple[int, ...] = ()
    original: TopoDS_Shape | None = None
    """For a web: its whole face before the local split into strips."""
    local: object | None = None
    """For a web: the local split's history (a FuseOutput; a SplitInSteps for a web split in sections)."""
    faces: list = field(default_factory=list)
    """For a web: its strip faces (what `shape` holds)."""
    split_edges: list = field(default_factory=list)
    stiffener_edges: list = field(default_factory=list)

    def let_go_of_shapes(self) -> None:
        """Free the shapes built and split (what the description keeps of a piece is its
        role, source and sizes): the fuse's result holds what it needs of them."""
        self.shape = self.original = self.local = None
        self.short_edges, self.faces, self.split_edges, self.stiffener_edges = [], [], [], []

    @property
    def own_faces(self) -> list:
        return self.faces if self.faces else [self.shape]

    @property
    def built_face(self):
        """The face as built, before any split (edges of it are traced through history)."""
        return self.original if self.original is not None else self.shape


def pnt(p) -> gp_Pnt:
    return gp_Pnt(float(p[0]), float(p[1]), float(p[2]))


def edge(a, b):
    return BRepBuilderAPI_MakeEdge(pnt(a), pnt(b)).Edge()


def vertex(p):
    return BRepBuilderAPI_MakeVertex(pnt(p)).Vertex()


def polygon_face(corners: np.ndarray, holes=()):
    poly = BRepBuilderAPI_MakePolygon()
    for c in corners:
        poly.Add(pnt(c))
    poly.Close()
    maker = BRepBuilderAPI_MakeFace(poly.Wire(), True)
    if not maker.IsDone():
        raise GeometryError("cannot make a planar face")
    face = maker.Face()
    if holes:
        maker = BRepBuilderAPI_MakeFace(face)
        for wire in holes:
            maker.Add(TopoDS.Wire_s(wire))
        fixer = ShapeFix_Face(maker.Face())
        fixer.FixOrientation()
        fixer.Perform()
        face = fixer.Face()
    return face


def bilinear_face(corners: np.ndarray):
    """One exact bilinear patch (a degree-1 x 1 Bezier surface) through 4 corners."""
    poles = TColgp_Array2OfPnt(1, 2, 1, 2)
    poles.SetValue(1, 1, pnt(corners[0]))
    poles.SetValue(2, 1, pnt(corners[1]))
    poles.SetValue(2, 2, pnt(corners[2]))
    poles.SetValue(1, 2, pnt(corners[3]))
    surface = Geom_BezierSurface(poles)
    maker = BRepBuilderAPI_MakeFace(surface, 1e-7)
    if not maker.IsDone():
        raise GeometryError("cannot make a bilinear face")
    return maker.Face()


def opening_wire(opening: Opening, frame, along: float = 0.0):
    """The opening's outline as a closed wire of lines and circular arcs, in 3D.
    `along`: the angle (radians, in the frame's u, v) of the plate's length, that a
    web's split lines follow."""
    origin, u, v, _ = frame
    c, s = math.cos(math.radians(opening.phi)), math.sin(math.radians(opening.phi))

    def to3d(x, y):
        xr, yr = c * x - s * y + opening.x, s * x + c * y + opening.y
        return origin + xr * u + yr * v

    a, b, r = opening.a, opening.b, opening.r
    wire = BRepBuilderAPI_MakeWire()
    if r == 0:
        pts = [to3d(-a / 2, -b / 2), to3d(a / 2, -b / 2), to3d(a / 2, b / 2), to3d(-a / 2, b / 2)]
        for i in range(4):
            wire.Add(edge(pts[i], pts[(i + 1) % 4]))
        return wire.Wire()
    if a == 0 and b == 0:
        # two half arcs whose vertices lie across `along`: a web's middle split line
        # runs along it through the hole's centre, nearly but not quite through
        # vertices on that axis, and would leave edges of hundredths of a mm there
        seam = along + math.pi / 2 - math.radians(opening.phi)
        for k in range(2):
            wire.Add(_arc(to3d, 0.0, 0.0, r, seam + k * math.pi, seam + (k + 1) * math.pi))
        return wire.Wire()
    # rounded rectangle or slot: straight sides between quarter arcs (a slot's tip is
    # a vertex: the middle split line of an untapered web runs through it exactly)
    centres = [(a / 2, -b / 2), (a / 2, b / 2), (-a / 2, b / 2), (-a / 2, -b / 2)]
    start_angles = [-math.pi / 2, 0.0, math.pi / 2, math.pi]
    prev_end = None
    first_start = None
    for (cx, cy), t0 in zip(centres, start_angles):
        t1 = t0 + math.pi / 2
        p0 = to3d(cx + r * math.cos(t0), cy + r * math.sin(t0))
        p1 = to3d(cx + r * math.cos(t1), cy + r * math.sin(t1))
        if prev_end is not None and np.linalg.norm(prev_end - p0) > 1e-9:
            wire.Add(edge(prev_end, p0))
        if first_start is None:
            first_start = p0
        wire.Add(_arc(to3d, cx, cy, r, t0, t1))
        prev_end = p1
    if np.linalg.norm(prev_end - first_start) > 1e-9:
        wire.Add(edge(prev_end, first_start))
    if not wire.IsDone():
        raise GeometryError("cannot close the outline of an opening")
    return wire.Wire()


def _arc(to3d, cx: float, cy: float, r: float, t0: float, t1: float):
    """The circular arc about (cx, cy) from angle t0 to t1 (radians, t1 > t0), in 3D."""
    p0, pm, p1 = (to3d(cx + r * math.cos(t), cy + r * math.sin(t)) for t in (t0, (t0 + t1) / 2, t1))
    return BRepBuilderAPI_MakeEdge(GC_MakeArcOfCircle(pnt(p0), pnt(pm), pnt(p1)).Value()).Edge()


def plate_role(plate: Plate, corners: np.ndarray) -> str:
    if plate.kind == "flange":
        return "flange"
    if len(corners) == 4 and is_warped(corners):
        return "warped"
    return "regular"


def plate_pieces(model: Model, plate: Plate, thickness: float, edge_vertices=()) -> list[Piece]:
    """`edge_vertices`: `snap.EdgeVertex`es to add to a planar plate's outline."""
    corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
    entity = ("plate", plate.id)
    role = plate_role(plate, corners)
    if role == "warped":
        return [Piece(bilinear_face(corners), "face", entity, role, thickness=thickness, source_plates=(plate.id,))]
    face = face_with_openings(with_edge_vertices(corners, edge_vertices), corners, local_frame(corners), plate.openings)
    return [Piece(face, "face", entity, role, thickness=thickness, source_plates=(plate.id,))]


def with_edge_vertices(corners: np.ndarray, edge_vertices) -> np.ndarray:
    """The corner loop with the added vertices in place (each after its edge's first corner)."""
    if not edge_vertices:
        return corners
    out = []
    for i, corner in enumerate(corners):
        out.append(corner)
        out += [np.array(v.xyz) for v in sorted(edge_vertices, key=lambda v: v.along) if v.edge == i]
    return np.array(out)


def face_with_openings(outline: np.ndarray, corners: np.ndarray, frame, openings) -> TopoDS_Shape:
    """A planar face with its openings: inner loops where they lie inside the plate,
    cut away where they cross its edge. `corners` are the plate's input corners, whose
    frame places the openings; `outline` the face's own loop (the same corners, maybe
    in another order)."""
    outline_2d = to_local(corners, frame)
    first_side = to_local(outline[:2], frame)
    along = math.atan2(*(first_side[1] - first_side[0])[::-1])
    inside, crossing = [], []
    for opening in openings:
        hole = points_in_polygon(opening_outline_2d(opening), outline_2d)
        (inside if hole.all() else crossing).append(opening_wire(opening, frame, along))
    # a hole's wire is added reversed (inner loop); ShapeFix_Face sorts orientation out
    face = polygon_face(outline, [w.Reversed() for w in inside])
    return _cut_openings(face, crossing) if crossing else face


def _cut_openings(face, wires):
    """Openings that cross the plate's edge: cut where they overlap it (the validation
    has warned); the plate's outline then runs along part of the opening."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopTools import TopTools_ListOfShape

    tools = TopTools_ListOfShape()
    for wire in wires:
        tools.Append(BRepBuilderAPI_MakeFace(TopoDS.Wire_s(wire), True).Face())
    arguments = TopTools_ListOfShape()
    arguments.Append(face)
    cut = BRepAlgoAPI_Cut()
    cut.SetArguments(arguments)
    cut.SetTools(tools)
    cut.Build()
    if not cut.IsDone():
        raise GeometryError("cannot cut an opening that crosses the plate's edge")
    explorer = TopExp_Explorer(cut.Shape(), TopAbs_FACE)
    if not explorer.More():
        raise GeometryError("its openings cut it away entirely")
    result = explorer.Current()
    explorer.Next()
    if explorer.More():
        raise GeometryError("its openings cut it in pieces")
    return result
