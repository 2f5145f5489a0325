"""Cutting the repaired model's faces so that every inner sub-shape is on a face boundary.

The BREP keeps a stiffener ending inside a plate and a response point as INTERNAL
sub-shapes of the plate's face. STEP and IGES have no place for them (OCCT's writers
drop INTERNAL wires and vertices), so the shape these files get is split first: every
face is cut along its inner edges, carried on straight to the next edge where they end
inside it, and along a chord through each inner vertex.
"""
from __future__ import annotations

from .errors import GeometryError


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
    split, origin, info, _ = split_and_walk(shape, tolerance)
    return split, origin, info


def split_and_walk(shape, tolerance: float):
    """`split_for_exchange`'s three, and the `exchange_walk.FaceWalk` of the split shape
    (the shape's own where nothing was cut: it is walked once)."""
    from OCP.BOPAlgo import BOPAlgo_Builder
    from OCP.TopAbs import TopAbs_FACE

    from .exchange_walk import walk_faces
    from .repair.fuse import shape_map, to_list

    walk = walk_faces(shape)
    faces = walk.faces
    cuts = []
    for k in sorted(set(walk.inner_edges) | set(walk.inner_vertices)):
        cuts += _face_cuts(faces.FindKey(k), walk.inner_edges.get(k, []), walk.inner_vertices.get(k, []), tolerance)
    info = {"cut_edges": len(cuts)}
    if not cuts:
        origin = list(range(1, faces.Extent() + 1))
        info["left_inside"] = walk.inner_count
        return shape, origin, info, walk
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
    walk = walk_faces(result)
    info["left_inside"] = walk.inner_count
    return result, origin, info, walk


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
