"""The BREP checked before it is meshed: complete, valid, and the one its manifest describes.

A mesher is handed two files it did not write. OpenCASCADE's reader loops forever on
some truncated BREP files (and gmsh's importer is the same reader), so the text is
first checked for completeness (`check_brep_text`), in Python; then it is read
(`read_brep`), checked by `BRepCheck_Analyzer`, and compared with the manifest
(`check_against_manifest`): the counts of faces, edges and vertices, every face's
area and centroid, every edge's length and midpoint, every vertex's position, all in
the manifest's numbering (`TopExp::MapShapes`), and the plates each face claims
against those its edges name. Every refusal is a `BrepError` or a
`GeometryMismatchError` with a one-line message: bad input, not a meshing failure.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .backends import BrepError, GeometryMismatchError
from .manifest import Manifest

_HEADER = re.compile(rb"^CASCADE Topology V\d+", re.MULTILINE)
_ROOT = re.compile(rb"^[+-]\d+ \d+$")
_RECORD_END = re.compile(rb"(?<!\S)\*(?!\S)")
SECTIONS = (b"Locations", b"Curve2ds", b"Curves", b"Polygon3D", b"PolygonOnTriangulations", b"Surfaces",
            b"Triangulations", b"TShapes")
"""The sections of an OpenCASCADE BREP text file, in the order the writer puts them."""

AREA_RTOL = 1e-5


def check_brep_text(path: Path) -> None:
    """The file is a complete OpenCASCADE BREP text: its header, every section in order,
    as many shape records as the TShapes section announces, and the root shape after them."""
    name = path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BrepError(f"{name}: cannot read the BREP: {exc.strerror or exc}") from None
    if not data.strip():
        raise BrepError(f"{name}: the BREP file is empty")
    header = _HEADER.search(data, 0, 4096)
    if header is None:
        raise BrepError(f"{name}: not an OpenCASCADE BREP text file (no 'CASCADE Topology' header)")
    position = header.end()
    for section in SECTIONS:
        found = re.compile(rb"^" + section + rb" (\d+)\s*$", re.MULTILINE).search(data, position)
        if found is None:
            raise BrepError(f"{name}: the BREP is truncated or damaged: its {section.decode()} section is missing")
        position = found.end()
        announced = int(found.group(1))
    complete = 0
    for end in _RECORD_END.finditer(data, position):  # each shape record ends with a lone "*"
        complete += 1
        position = end.end()
        if complete == announced:
            break
    if complete < announced:
        raise BrepError(f"{name}: the BREP is truncated: {announced} shapes announced, {complete} complete")
    root = b" ".join(data[position:].split())
    if not _ROOT.match(root):
        raise BrepError(f"{name}: the BREP is truncated or damaged: no root shape after its {announced} shapes")


def read_brep(path: Path):
    """The BREP's root shape, checked by BRepCheck_Analyzer."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepTools import BRepTools
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    try:
        ok = BRepTools.Read_s(shape, str(path), BRep_Builder())
    except Exception as exc:  # OCCT's Standard_Failure family
        raise BrepError(f"{path.name}: OpenCASCADE cannot read the BREP: {type(exc).__name__}: "
                        f"{' '.join(str(exc).split())}") from None
    if not ok or shape.IsNull():
        raise BrepError(f"{path.name}: OpenCASCADE cannot read the BREP")
    if not BRepCheck_Analyzer(shape).IsValid():
        raise BrepError(f"{path.name}: the BREP is not a valid shape (BRepCheck_Analyzer)")
    return shape


def _indexed_map(shape, kind):
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    shapes = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, shapes)
    return shapes


def _face_properties(face) -> tuple[float, np.ndarray]:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    c = props.CentreOfMass()
    return props.Mass(), np.array([c.X(), c.Y(), c.Z()])


def _edge_properties(edge) -> tuple[float, np.ndarray]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopoDS import TopoDS

    props = GProp_GProps()
    BRepGProp.LinearProperties_s(edge, props)
    curve = BRepAdaptor_Curve(TopoDS.Edge_s(edge))
    p = curve.Value((curve.FirstParameter() + curve.LastParameter()) / 2)
    return props.Mass(), np.array([p.X(), p.Y(), p.Z()])


def _vertex_point(vertex) -> np.ndarray:
    from OCP.BRep import BRep_Tool
    from OCP.TopoDS import TopoDS

    p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertex))
    return np.array([p.X(), p.Y(), p.Z()])


def position_tolerance(manifest: Manifest) -> float:
    """How far a recorded position may be from the BREP's (the manifest rounds to 1e-6 mm)."""
    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 1.0
    return max(1e-6 * diag, 1e-4, 0.05 * float(manifest.tolerance or 0.0))


def _far(got: np.ndarray, want, tol: float) -> bool:
    return not float(np.linalg.norm(got - np.asarray(want, dtype=float))) <= tol


def _fmt(p) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in p) + "]"


def check_against_manifest(shape, manifest: Manifest, name: str = "geometry.brep") -> None:
    """The manifest describes this BREP, entity by entity, in its own numbering."""
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX

    maps = {kind: _indexed_map(shape, code)
            for kind, code in (("face", TopAbs_FACE), ("edge", TopAbs_EDGE), ("vertex", TopAbs_VERTEX))}
    listed = {"face": manifest.faces, "edge": manifest.edges, "vertex": manifest.vertices}
    for kind, shapes in maps.items():
        if shapes.Extent() != len(listed[kind]):
            raise GeometryMismatchError(
                f"{name} has {shapes.Extent()} {kind}s, the manifest lists {len(listed[kind])}: "
                f"the manifest does not describe this BREP")
    tol = position_tolerance(manifest)
    for entry in manifest.faces:
        area, centroid = _face_properties(maps["face"].FindKey(entry.index))
        if not abs(area - entry.area) <= AREA_RTOL * max(abs(area), abs(entry.area)) + tol * tol:
            raise GeometryMismatchError(f"face {entry.index}: area {area:.6g} mm2 in {name}, the manifest says "
                                        f"{entry.area:.6g}: the manifest does not describe this BREP")
        if _far(centroid, entry.centroid, tol):
            raise GeometryMismatchError(f"face {entry.index}: centroid {_fmt(centroid)} in {name}, the manifest "
                                        f"says {_fmt(entry.centroid)}: the manifest does not describe this BREP")
    for entry in manifest.edges:
        length, midpoint = _edge_properties(maps["edge"].FindKey(entry.index))
        if not abs(length - entry.length) <= AREA_RTOL * max(length, abs(entry.length)) + tol:
            raise GeometryMismatchError(f"edge {entry.index}: length {length:.6g} mm in {name}, the manifest says "
                                        f"{entry.length:.6g}: the manifest does not describe this BREP")
        if _far(midpoint, entry.midpoint, tol):
            raise GeometryMismatchError(f"edge {entry.index}: midpoint {_fmt(midpoint)} in {name}, the manifest "
                                        f"says {_fmt(entry.midpoint)}: the manifest does not describe this BREP")
    for entry in manifest.vertices:
        xyz = _vertex_point(maps["vertex"].FindKey(entry.index))
        if _far(xyz, entry.xyz, tol):
            raise GeometryMismatchError(f"vertex {entry.index}: at {_fmt(xyz)} in {name}, the manifest says "
                                        f"{_fmt(entry.xyz)}: the manifest does not describe this BREP")
    check_face_sources(manifest, face_edges(maps["face"], maps["edge"]))


def face_edges(faces, edges) -> dict[int, list[int]]:
    """Manifest face index -> the manifest indices of its edges (boundary and embedded)."""
    from OCP.TopAbs import TopAbs_EDGE

    out = {}
    for i in range(1, faces.Extent() + 1):
        own = _indexed_map(faces.FindKey(i), TopAbs_EDGE)
        out[i] = sorted(edges.FindIndex(own.FindKey(k)) for k in range(1, own.Extent() + 1))
    return out


def check_face_sources(manifest: Manifest, edges_of_face: dict[int, list[int]]) -> None:
    """The plates the faces claim are the plates the edges name: every edge records the
    plates it bounds (a legacy web's strips keep their own ids, their edges name the web),
    so a face claiming a plate no edge knows was relabelled. (Not each face against its own
    edges: a merged plate's face may be bounded only by its neighbours' edges.)"""
    named = {s.id for e in manifest.edges for s in e.sources if s.kind == "plate"}
    for f in manifest.faces:
        claimed = {s.id for s in f.sources if s.kind == "plate"}
        if not claimed:
            continue
        known = claimed | ({f.web.web} if f.web is not None else set())
        if not known & named:
            plates = ", ".join(str(p) for p in sorted(claimed))
            raise GeometryMismatchError(f"face {f.index}: the manifest says plate {plates}, which no edge "
                                        f"names: the manifest does not describe this BREP")
    embedded = [(f.index, e) for f in manifest.faces for e in f.embedded_edges
                if e not in edges_of_face.get(f.index, ())]
    if embedded:
        face, edge = embedded[0]
        raise GeometryMismatchError(f"face {face}: embedded edge {edge} is not an edge of that face in the BREP")


def check_brep(path: Path, manifest: Manifest) -> None:
    """All the checks, in order: complete text, a valid shape, the manifest's shape."""
    check_brep_text(path)
    shape = read_brep(path)
    check_against_manifest(shape, manifest, path.name)


__all__ = ["check_brep", "check_brep_text", "read_brep", "check_against_manifest"]
