"""Edges' curves on the planes of their faces (p-curves), stored for the general fuse
and left out of geometry.brep.

OpenCASCADE stores no p-curve for an edge of a planar face made from a wire: wherever
one is asked for (`BRep_Tool::CurveOnSurface`), it projects the edge's 3D curve onto
the plane again. The general fuse runs non-destructively (`fuse.general_fuse_shapes`),
so it never stores them either, and asks for them at every interference, face split,
wire split and point classification: on the 30 x 30 grid, under a profiler, 8 % of the
repair's time went on projecting the same edges again.

`store_on_planes` stores each edge's projection once, before a fuse: what OpenCASCADE
would have computed each time, so the fuse gives the same result. The fuse's split
edges carry copies of them, and the repaired shape keeps them for its checks, its
description and the STEP (which is written without p-curves). `drop_on_planes` takes
every p-curve on a plane off a shape's edges, for geometry.brep
(`outputs.write_repaired_brep`): a reader computes them as exactly, and the file stays
as it was (the 30 x 30 grid's edges would carry 260,000)."""
from __future__ import annotations

from OCP.BRepLib import BRepLib
from OCP.Geom import Geom_Plane
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopTools import TopTools_IndexedMapOfShape
from OCP.TopoDS import TopoDS, TopoDS_Shape


def store_on_planes(shapes: list[TopoDS_Shape]) -> None:
    """Every edge of a planar face of `shapes` given its p-curve on that face's plane,
    where it has none (`BRepLib::BuildPCurveForEdgeOnPlane`, which leaves other faces)."""
    build, as_face, as_edge = BRepLib.BuildPCurveForEdgeOnPlane_s, TopoDS.Face_s, TopoDS.Edge_s
    for shape in shapes:
        faces = TopExp_Explorer(shape, TopAbs_FACE)
        while faces.More():
            face = as_face(faces.Current())
            edges = TopExp_Explorer(face, TopAbs_EDGE)
            while edges.More():
                build(as_edge(edges.Current()), face)
                edges.Next()
            faces.Next()


def drop_on_planes(shape: TopoDS_Shape) -> None:
    """Every p-curve on a plane taken off the edges of `shape`, whichever face it was
    stored for. Tolerances, 3D curves and p-curves on other surfaces are kept, in their
    order. pybind gives no iterator over an OCCT list (iterating one costs about 200 us):
    each edge's list is rotated once, every curve kept put back at its end."""
    edges = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_EDGE, edges)
    find, as_edge = edges.FindKey, TopoDS.Edge_s
    for i in range(1, edges.Extent() + 1):
        curves = as_edge(find(i)).TShape().ChangeCurves()
        count = curves.Size()
        if count < 2:
            continue
        for _ in range(count):
            curve = curves.First()
            curves.RemoveFirst()
            if not (curve.IsCurveOnSurface() and isinstance(curve.Surface(), Geom_Plane)):
                curves.Append(curve)
