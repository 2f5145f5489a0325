"""The repaired model for other CAD tools and meshers: STEP, IGES and a BREP in shells.

The BREP keeps a stiffener ending inside a plate and a response point as INTERNAL
sub-shapes of the plate's face. STEP and IGES have no place for them (OCCT's writers
drop INTERNAL wires and vertices), so the shape these files get is split first
(`split_for_exchange`): every face is cut along its inner edges, carried on straight
to the next edge where they end inside it, and along a chord through each inner
vertex, so that every junction and load point is on a face's boundary. The pieces of
one BREP face carry its plates' name (`plate:17/face:12.1`, `.2`, ...), and the
manifest's `step` section says which BREP face each named STEP face is (a piece of).
"""
from __future__ import annotations

from pathlib import Path

from .errors import GeometryError


def read_cad_file(path: str | Path):
    """(shape, face names or None) of a `.brep`, `.step`/`.stp` or `.iges`/`.igs` file,
    read with OCCT's own readers (names through XCAF, in `TopExp::MapShapes` face order)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopoDS import TopoDS_Shape

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".brep":
        shape = TopoDS_Shape()
        if not BRepTools.Read_s(shape, str(path), BRep_Builder()):
            raise ValueError(f"{path}: not readable as BREP")
        return shape, None
    if suffix in (".step", ".stp", ".iges", ".igs"):
        return _read_exchange(path, step=suffix in (".step", ".stp"))
    raise ValueError(f"{path}: unknown CAD format {suffix!r}")


def _read_exchange(path: Path, step: bool):
    """The shape OCCT's STEP or IGES reader makes of the file, and each face's name as
    the file gives it (the entity the face was made from, through the transfer)."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.IGESControl import IGESControl_Reader
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    reader = STEPControl_Reader() if step else IGESControl_Reader()
    if reader.ReadFile(str(path)) != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise ValueError(f"{path}: not readable")
    reader.TransferRoots()
    shape = reader.OneShape()
    transfer = reader.WS().TransferReader()
    faces = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_FACE, faces)
    names = []
    for i in range(1, faces.Extent() + 1):
        entity = transfer.EntityFromShapeResult(faces.FindKey(i), 1)
        names.append(_entity_name(entity))
    return shape, names


def _entity_name(entity) -> str:
    if entity is None:
        return ""
    if hasattr(entity, "NameValue"):  # IGES: the entity's name property
        name = entity.NameValue()
        return name.ToCString() if name is not None else ""
    name = entity.Name() if hasattr(entity, "Name") else None
    return name.ToCString() if name is not None else ""


# -- the split: every inner edge and vertex onto a face boundary

def split_for_exchange(shape, tolerance: float):
    """(split shape, origin, cuts): `shape` with every face that holds INTERNAL edges or
    vertices cut so that they lie on face boundaries; `origin[k]` is the 1-based index of
    the BREP face (in `TopExp::MapShapes` order of `shape`) that face k of the split
    shape (in its own `MapShapes` order) is a piece of; `cuts` counts the added cut
    edges and what stayed inside a face (`left_inside`, 0 when all went well).

    An inner edge that ends inside the face is carried on straight (in the face's
    parameters) to the first edge it meets; an inner vertex gets a chord through it,
    across the face in the direction of one of the face's sides (the shortest such
    chord whose ends keep `tolerance` from the face's vertices). A cut ending within
    `tolerance` of a vertex ends on it. One general fuse of the model with the cuts
    splits the faces and every edge a cut ends on, in all faces that share it."""
    from OCP.BOPAlgo import BOPAlgo_Builder
    from OCP.TopAbs import TopAbs_FACE

    from .repair.fuse import internal_edges, internal_vertices, shape_map, to_list

    faces = shape_map(shape, TopAbs_FACE)
    cuts = []
    for k in range(1, faces.Extent() + 1):
        face = faces.FindKey(k)
        inner_edges, inner_vertices = internal_edges(face), internal_vertices(face)
        if inner_edges or inner_vertices:
            cuts += _face_cuts(face, inner_edges, inner_vertices, tolerance)
    info = {"cut_edges": len(cuts)}
    if not cuts:
        origin = list(range(1, faces.Extent() + 1))
        info["left_inside"] = _left_inside(shape)
        return shape, origin, info
    builder = BOPAlgo_Builder()
    builder.AddArgument(shape)
    for cut in cuts:
        builder.AddArgument(cut)
    builder.SetNonDestructive(True)
    builder.SetRunParallel(False)
    builder.SetToFillHistory(True)
    builder.Perform()
    if builder.HasErrors():
        raise GeometryError("splitting the faces along their inner edges failed")
    result = _faces_and_loose(builder.Shape(), shape, builder)
    split_faces = shape_map(result, TopAbs_FACE)
    origin = [0] * split_faces.Extent()
    for k in range(1, faces.Extent() + 1):
        face = faces.FindKey(k)
        for piece in to_list(builder.Modified(face)) if builder.Modified(face).Size() else [face]:
            i = split_faces.FindIndex(piece)
            if i and not origin[i - 1]:
                origin[i - 1] = k
    if 0 in origin:
        raise GeometryError(f"split face {origin.index(0) + 1} comes from no face of the model")
    info["left_inside"] = _left_inside(result)
    return result, origin, info


def _faces_and_loose(result, original, builder):
    """The fuse's result without the cut edges themselves: the faces, and the model's
    own loose edges and vertices (rods, points) as they came out."""
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS_Iterator

    from .repair.fuse import compound, to_list

    kept = []
    children = TopoDS_Iterator(original)
    while children.More():
        child = children.Value()
        images = to_list(builder.Modified(child)) if builder.Modified(child).Size() else [child]
        if child.ShapeType() == TopAbs_FACE or not builder.IsDeleted(child):
            kept += images
        children.Next()
    return compound(kept)


def _left_inside(shape) -> int:
    from OCP.TopAbs import TopAbs_FACE

    from .repair.fuse import internal_edges, internal_vertices, sub_shapes

    return sum(len(internal_edges(f)) + len(internal_vertices(f)) for f in sub_shapes(shape, TopAbs_FACE))


def _face_cuts(face, inner_edges, inner_vertices, tolerance: float) -> list:
    """The cut edges that put this face's inner edges and vertices on boundaries."""
    import numpy as np
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS

    from .repair.fuse import shape_map, sub_shapes

    face = TopoDS.Face_s(face)
    surface = BRep_Tool.Surface_s(face)
    edges = [TopoDS.Edge_s(e) for e in _unique(sub_shapes(face, TopAbs_EDGE))]
    curves = [_pcurve(e, face) for e in edges]
    corners = np.array([_uv_of(surface, BRep_Tool.Pnt_s(TopoDS.Vertex_s(v)))
                        for v in _unique(sub_shapes(face, TopAbs_VERTEX))])
    reach = _uv_reach(face)
    cuts = []
    made: set = set()
    vertex_index = shape_map(face, TopAbs_VERTEX)
    degree: dict[int, int] = {}
    for e in edges:
        for v in (TopExp.FirstVertex_s(e), TopExp.LastVertex_s(e)):
            degree[vertex_index.FindIndex(v)] = degree.get(vertex_index.FindIndex(v), 0) + 1
    for e in map(TopoDS.Edge_s, inner_edges):
        adaptor = _adaptor2d(e, face)
        for t, v, outward in ((adaptor.LastParameter(), TopExp.LastVertex_s(e), 1.0),
                              (adaptor.FirstParameter(), TopExp.FirstVertex_s(e), -1.0)):
            if degree.get(vertex_index.FindIndex(v), 0) != 1:
                continue  # the end meets another edge of the face
            start, direction = _point_and_tangent(adaptor, t, outward)
            hit = _first_hit(start, direction, curves, e, reach)
            if hit is not None:
                end = _snapped(hit, corners, surface, tolerance)
                key = frozenset(tuple(np.round(_xyz(surface, p), 6)) for p in (start, end))
                if key not in made:  # two dangling ends facing each other: one cut between them
                    made.add(key)
                    cuts.append(_cut(surface, start, end))
    for v in map(TopoDS.Vertex_s, inner_vertices):
        start = _uv_of(surface, BRep_Tool.Pnt_s(v))
        chord = _best_chord(start, face, curves, corners, surface, reach, tolerance)
        if chord is not None:
            cuts += [_cut(surface, start, end) for end in chord]
    return cuts


def _uv_of(surface, point):
    import numpy as np
    from OCP.ShapeAnalysis import ShapeAnalysis_Surface

    uv = ShapeAnalysis_Surface(surface).ValueOfUV(point, 1e-7)
    return np.array([uv.X(), uv.Y()])


def _unique(shapes) -> list:
    from OCP.TopTools import TopTools_IndexedMapOfShape

    seen = TopTools_IndexedMapOfShape()
    for s in shapes:
        seen.Add(s)
    return [seen.FindKey(i) for i in range(1, seen.Extent() + 1)]


def _adaptor2d(edge, face):
    from OCP.BRepAdaptor import BRepAdaptor_Curve2d

    return BRepAdaptor_Curve2d(edge, face)


def _pcurve(edge, face):
    from OCP.BRep import BRep_Tool
    from OCP.Geom2d import Geom2d_TrimmedCurve

    first, last = BRep_Tool.Range_s(edge, face)
    return edge, Geom2d_TrimmedCurve(BRep_Tool.CurveOnSurface_s(edge, face, first, last), first, last)


def _point_and_tangent(adaptor, t: float, outward: float):
    import numpy as np
    from OCP.gp import gp_Pnt2d, gp_Vec2d

    p, d = gp_Pnt2d(), gp_Vec2d()
    adaptor.D1(t, p, d)
    direction = np.array([d.X(), d.Y()]) * outward
    return np.array([p.X(), p.Y()]), direction / np.linalg.norm(direction)


def _uv_reach(face) -> float:
    from OCP.BRepTools import BRepTools

    u0, u1, v0, v1 = BRepTools.UVBounds_s(face)
    return 2.0 * float(((u1 - u0) ** 2 + (v1 - v0) ** 2) ** 0.5) + 1.0


def _first_hit(start, direction, curves, own_edge, reach: float):
    """The nearest point where the ray from `start` along `direction` meets one of the
    face's edges (not `own_edge`), as (u, v); None if it meets none."""
    import numpy as np
    from OCP.Geom2d import Geom2d_Line, Geom2d_TrimmedCurve
    from OCP.Geom2dAPI import Geom2dAPI_InterCurveCurve
    from OCP.gp import gp_Dir2d, gp_Pnt2d

    ray = Geom2d_TrimmedCurve(Geom2d_Line(gp_Pnt2d(*start), gp_Dir2d(*direction)), 0.0, reach)
    best = None
    for edge, curve in curves:
        if own_edge is not None and edge.IsSame(own_edge):
            continue
        found = Geom2dAPI_InterCurveCurve(ray, curve, 1e-7)
        points = [found.Point(i) for i in range(1, found.NbPoints() + 1)]
        intersector = found.Intersector()
        for i in range(1, (intersector.NbSegments() if intersector.IsDone() else 0) + 1):  # the ray runs along the edge: its near end
            segment = intersector.Segment(i)
            points += [ends.Value() for has, ends in ((segment.HasFirstPoint(), segment.FirstPoint),
                                                      (segment.HasLastPoint(), segment.LastPoint)) if has
                       for ends in [ends()]]
        for t in (curve.FirstParameter(), curve.LastParameter()):  # an end on the ray: an edge along it
            q = curve.Value(t)
            offset = np.array([q.X(), q.Y()]) - start
            if abs(offset[0] * direction[1] - offset[1] * direction[0]) < 1e-7 * (1 + np.abs(offset).max()):
                points.append(q)
        for q in points:
            q = np.array([q.X(), q.Y()])
            t = float(np.dot(q - start, direction))
            if t > 1e-6 and (best is None or t < best[0]):
                best = (t, q)
    return None if best is None else best[1]


def _snapped(point, corners, surface, tolerance: float):
    """`point`, or the face's vertex nearer to it than `tolerance` (in 3D)."""
    import numpy as np

    if len(corners) == 0:
        return point
    where = _xyz(surface, point)
    distances = [np.linalg.norm(_xyz(surface, c) - where) for c in corners]
    k = int(np.argmin(distances))
    return corners[k] if distances[k] < tolerance else point


def _xyz(surface, uv):
    import numpy as np

    p = surface.Value(float(uv[0]), float(uv[1]))
    return np.array([p.X(), p.Y(), p.Z()])


def _best_chord(start, face, curves, corners, surface, reach: float, tolerance: float):
    """The two ends of the shortest chord through `start` along one of the face's side
    directions whose ends keep `tolerance` from the face's vertices (else the shortest)."""
    import numpy as np
    from OCP.TopoDS import TopoDS

    from .repair.fuse import outer_and_inner_edges

    outer, _ = outer_and_inner_edges(face)
    directions = []
    for e in outer:
        adaptor = _adaptor2d(TopoDS.Edge_s(e), face)
        _, d = _point_and_tangent(adaptor, 0.5 * (adaptor.FirstParameter() + adaptor.LastParameter()), 1.0)
        if not any(abs(float(np.dot(d, o))) > 1 - 1e-9 for o in directions):
            directions.append(d)
    candidates = []
    for d in directions:
        ends = [_first_hit(start, s * d, curves, None, reach) for s in (1.0, -1.0)]
        if any(end is None for end in ends):
            continue
        length = sum(np.linalg.norm(_xyz(surface, end) - _xyz(surface, start)) for end in ends)
        clear = all(min((np.linalg.norm(_xyz(surface, c) - _xyz(surface, end)) for c in corners),
                        default=np.inf) >= tolerance for end in ends)
        candidates.append((not clear, length, ends))
    if not candidates:
        return None
    candidates.sort(key=lambda c: (c[0], c[1]))
    return candidates[0][2]


def _cut(surface, start, end):
    """The edge on the face's surface along the straight (u, v) segment start -> end."""
    import numpy as np
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.BRepLib import BRepLib
    from OCP.Geom2d import Geom2d_Line
    from OCP.gp import gp_Dir2d, gp_Pnt2d

    length = float(np.linalg.norm(np.asarray(end) - np.asarray(start)))
    direction = (np.asarray(end) - np.asarray(start)) / length
    line = Geom2d_Line(gp_Pnt2d(*map(float, start)), gp_Dir2d(*map(float, direction)))
    edge = BRepBuilderAPI_MakeEdge(line, surface, 0.0, length).Edge()
    BRepLib.BuildCurves3d_s(edge)
    return edge


# -- names, colours and shells

KIND_COLOURS = {
    "plating": (0.62, 0.68, 0.74),
    "web": (0.85, 0.62, 0.35),
    "flange": (0.45, 0.58, 0.75),
}
"""Colour (RGB 0..1) of each kind of face in the STEP and IGES files."""


def face_kind(role: str) -> str:
    return {"web_strip": "web", "flange": "flange"}.get(role, "plating")


def face_names(manifest, origin: list[int]) -> list[str]:
    """`<plates>/face:<index>` for each split face (its BREP face `origin[k]`), with
    `.<piece>` where that BREP face was split (pieces numbered in split order)."""
    pieces: dict[int, int] = {}
    for k in origin:
        pieces[k] = pieces.get(k, 0) + 1
    seen: dict[int, int] = {}
    names = []
    for k in origin:
        entry = manifest.face(k)
        plates = sorted({s.id for s in entry.sources if s.kind == "plate"})
        owner = "+".join(f"plate:{p}" for p in plates) or "+".join(f"{s.kind}:{s.id}" for s in entry.sources)
        seen[k] = seen.get(k, 0) + 1
        names.append(f"{owner}/face:{k}" + (f".{seen[k]}" if pieces[k] > 1 else ""))
    return names


def connected_shells(shape):
    """The faces of `shape` as one open shell per set of faces connected through shared
    edges (a file's shell then holds every edge its faces share), beside the shape's
    loose edges and vertices; faces in `TopExp::MapShapes` order within each shell,
    shells by their first face."""
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopoDS import TopoDS_Compound, TopoDS_Iterator, TopoDS_Shell

    from .repair.fuse import ancestors, shape_map

    faces = shape_map(shape, TopAbs_FACE)
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    parent = list(range(faces.Extent() + 1))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    from .repair.fuse import to_list

    for i in range(1, edge_faces.Extent() + 1):
        around = [faces.FindIndex(f) for f in to_list(edge_faces.FindFromIndex(i))]
        for other in around[1:]:
            a, b = find(around[0]), find(other)
            if a != b:
                parent[max(a, b)] = min(a, b)
    groups: dict[int, list[int]] = {}
    for k in range(1, faces.Extent() + 1):
        groups.setdefault(find(k), []).append(k)
    builder = BRep_Builder()
    out = TopoDS_Compound()
    builder.MakeCompound(out)
    for root in sorted(groups):
        shell = TopoDS_Shell()
        builder.MakeShell(shell)
        for k in groups[root]:
            builder.Add(shell, faces.FindKey(k))
        builder.Add(out, shell)
    children = TopoDS_Iterator(shape)
    while children.More():
        if children.Value().ShapeType() != TopAbs_FACE:
            builder.Add(out, children.Value())
        children.Next()
    return out


def exchange_document(shape, manifest, tolerance: float):
    """The XCAF document the STEP and IGES writers take: the split shape in connected
    shells, every face named and coloured; the `StepFace` list in file order; and how
    many inner edges and vertices stayed inside a face (the file lacks them)."""
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_FACE
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    from mesher.manifest import StepFace

    from .repair.fuse import shape_map

    split, origin, info = split_for_exchange(shape, tolerance)
    shelled = connected_shells(split)
    split_faces, shelled_faces = shape_map(split, TopAbs_FACE), shape_map(shelled, TopAbs_FACE)
    origin = [origin[split_faces.FindIndex(shelled_faces.FindKey(i)) - 1] for i in range(1, shelled_faces.Extent() + 1)]
    names = face_names(manifest, origin)
    doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colours = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    label = shapes.AddShape(shelled, False)
    TDataStd_Name.Set_s(label, TCollection_ExtendedString(manifest.model or "shipcad"))
    for i in range(1, shelled_faces.Extent() + 1):
        sub = shapes.AddSubShape(label, shelled_faces.FindKey(i))
        if sub.IsNull():
            raise GeometryError(f"face {i} of the exchange shape has no label")
        TDataStd_Name.Set_s(sub, TCollection_ExtendedString(names[i - 1]))
        rgb = KIND_COLOURS[face_kind(manifest.face(origin[i - 1]).role)]
        colours.SetColor(sub, Quantity_Color(*rgb, Quantity_TypeOfColor.Quantity_TOC_RGB),
                         XCAFDoc_ColorType.XCAFDoc_ColorSurf)
    return doc, [StepFace(name=n, face=k) for n, k in zip(names, origin)], info["left_inside"]


def manifold_shells(shape):
    """The faces of `shape` in shells, one per manifold patch: faces joined across every
    edge that exactly two faces of the model share (an edge three or more plates meet
    at, a junction, bounds the patches), each face turned so that its neighbours in the
    patch run their shared edges the other way (an orientable patch: a proper open
    shell). Loose edges and vertices (rods, points) stay beside the shells. The faces
    are the same faces (the same TShapes, INTERNAL sub-shapes kept); only their
    grouping and orientation change. Returns (shape, number of shells, faces left in
    their own shell because they could not be turned to agree with a neighbour)."""
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_FORWARD, TopAbs_REVERSED
    from OCP.TopoDS import TopoDS_Compound, TopoDS_Iterator, TopoDS_Shell

    from .repair.fuse import ancestors, shape_map, sub_shapes, to_list

    faces = shape_map(shape, TopAbs_FACE)
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    edges = shape_map(shape, TopAbs_EDGE)

    def sense(face, edge_index):
        """How `face` (as oriented) runs edge `edge_index`: +1, -1, or 0 (inside it / twice)."""
        found = [e for e in sub_shapes(face, TopAbs_EDGE) if edges.FindIndex(e) == edge_index]
        if len(found) != 1 or found[0].Orientation() not in (TopAbs_FORWARD, TopAbs_REVERSED):
            return 0
        return -1 if found[0].Orientation() == TopAbs_REVERSED else 1

    neighbours: dict[int, list[tuple[int, int]]] = {k: [] for k in range(1, faces.Extent() + 1)}
    for i in range(1, edge_faces.Extent() + 1):
        around = sorted({faces.FindIndex(f) for f in to_list(edge_faces.FindFromIndex(i))})
        if len(around) == 2:
            e = edges.FindIndex(edge_faces.FindKey(i))
            neighbours[around[0]].append((around[1], e))
            neighbours[around[1]].append((around[0], e))
    turned: dict[int, object] = {}
    patches: list[list[int]] = []
    conflicts = 0
    for seed in range(1, faces.Extent() + 1):
        if seed in turned:
            continue
        turned[seed] = faces.FindKey(seed)
        patch, queue = [seed], [seed]
        while queue:
            k = queue.pop(0)
            for other, e in sorted(neighbours[k]):
                a = sense(turned[k], e)
                if other in turned:
                    if other in patch and a and a == sense(turned[other], e):
                        conflicts += 1
                    continue
                face = faces.FindKey(other)
                b = sense(face, e)
                if a == 0 or b == 0:
                    continue
                turned[other] = face.Reversed() if a == b else face
                patch.append(other)
                queue.append(other)
        patches.append(sorted(patch))
    builder = BRep_Builder()
    out = TopoDS_Compound()
    builder.MakeCompound(out)
    for patch in patches:
        shell = TopoDS_Shell()
        builder.MakeShell(shell)
        for k in patch:
            builder.Add(shell, turned[k])
        builder.Add(out, shell)
    children = TopoDS_Iterator(shape)
    while children.More():
        if children.Value().ShapeType() != TopAbs_FACE:
            builder.Add(out, children.Value())
        children.Next()
    return out, len(patches), conflicts


def write_iges(path: Path, shape, manifest, tolerance: float) -> list:
    """IGES 5.3 of the split shape (as the STEP), faces as BRep entities (MSBO, type
    186/514) with their names and colours; returns the `StepFace` list in file order."""
    from OCP.IGESCAFControl import IGESCAFControl_Writer
    from OCP.IGESControl import IGESControl_Controller
    from OCP.Interface import Interface_Static

    from .outputs import _loosest_tolerance, _quiet_kernel_messages

    _quiet_kernel_messages()
    IGESControl_Controller.Init_s()
    Interface_Static.SetIVal_s("write.iges.brep.mode", 1)
    Interface_Static.SetCVal_s("write.iges.unit", "MM")
    Interface_Static.SetIVal_s("write.precision.mode", 2)  # the declared resolution: the loosest tolerance
    Interface_Static.SetRVal_s("write.precision.val", _loosest_tolerance(shape))
    doc, faces, _ = exchange_document(shape, manifest, tolerance)
    writer = IGESCAFControl_Writer()
    writer.SetNameMode(True)
    writer.SetColorMode(True)
    if not writer.Transfer(doc):
        raise GeometryError(f"cannot write {path}")
    _names_in_order(writer.Model())
    from .outputs import atomic_path

    with atomic_path(Path(path)) as tmp:
        if not writer.Write(str(tmp)):
            raise GeometryError(f"cannot write {path}")
        _fix_iges_date(tmp)
    return faces


def _names_in_order(model) -> None:
    """OCCT's IGES writer adds the faces' name entities (type 406 form 15) in an order
    that changes from run to run; put them in the order of their names."""
    def names():
        found = []
        for i in range(1, model.NbEntities() + 1):
            entity = model.Entity(i)
            if entity.TypeNumber() == 406 and entity.FormNumber() == 15:
                found.append((i, entity.Value().ToCString() if hasattr(entity, "Value") else ""))
        return found

    wanted = sorted(name for _, name in names())
    for k, name in enumerate(wanted):
        slots = names()
        target = slots[k][0]
        current = next(i for i, n in slots[k:] if n == name)
        if current != target:
            model.ChangeOrder(current, target)


def _fix_iges_date(path: Path) -> None:
    """IGES's global section carries the write time twice; fix it so the same input gives
    the same bytes (the global section's lines are fixed-width, so the date keeps its length)."""
    import re

    lines = path.read_text(encoding="latin-1").split("\n")
    for i, line in enumerate(lines):
        if len(line) >= 73 and line[72] == "G":
            lines[i] = re.sub(r"(\d{2})?\d{6}\.\d{6}", lambda m: "0" * len(m.group(0)[:-7]) + ".000000", line)
    path.write_text("\n".join(lines), encoding="latin-1")


EXTRA_FILES = ("geometry.iges", "geometry-shells.brep")


def write_extra_formats(folder: str | Path) -> dict:
    """Next to a repaired folder's geometry.brep and manifest.json: `geometry.iges` (the
    STEP's split, named and coloured faces) and `geometry-shells.brep` (the BREP's faces
    in manifold shells, `manifold_shells`). Returns what was written: file -> counts."""
    from mesher import manifest as manifest_io

    from .errors import InputError
    from .outputs import write_brep

    folder = Path(folder)
    try:
        manifest = manifest_io.read(folder / "manifest.json")
    except manifest_io.ManifestError as exc:
        raise InputError(str(exc).split(": ", 1)[-1], f"{folder}/manifest.json") from None
    try:
        shape, _ = read_cad_file(folder / manifest.geometry)
    except (OSError, ValueError):
        raise InputError("not readable as BREP", f"{folder}/{manifest.geometry}") from None
    faces = write_iges(folder / "geometry.iges", shape, manifest, manifest.tolerance)
    shelled, shells, conflicts = manifold_shells(shape)
    write_brep(folder / "geometry-shells.brep", shelled)
    return {"geometry.iges": {"faces": len(faces)},
            "geometry-shells.brep": {"shells": shells, "orientation_conflicts": conflicts}}


def main(argv=None) -> int:
    """python -m shipcad.cad_export FOLDER...: IGES and the shells BREP for repaired folders."""
    import sys

    from .errors import InputError

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: python -m shipcad.cad_export REPAIRED_FOLDER... (writes geometry.iges, geometry-shells.brep)")
        return 0 if args else 2
    for folder in args:
        try:
            written = write_extra_formats(folder)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{folder}: " + ", ".join(f"{name} {info}" for name, info in written.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
