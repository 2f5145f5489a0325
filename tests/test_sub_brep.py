"""A BREP of some faces of a larger one (mesher.sub_brep), cut without OpenCASCADE: read
back by gmsh and by OpenCASCADE it holds those faces, their curves and vertices and
nothing else, with the same geometry and the same face orientation."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher import manifest as manifest_mod  # noqa: E402
from mesher.brep_text import read_numbering, read_text  # noqa: E402
from mesher.engines.gmsh.session import HEALING_OFF  # noqa: E402
from mesher.sub_brep import read_source, sub_brep  # noqa: E402

gmsh = pytest.importorskip("gmsh")


def numbering_of(folder):
    """The manifest's numbering of the BREP's records, read on its own (brep_text)."""
    return read_numbering(read_text(folder / "geometry.brep"))


def vertices_of(numbering, edges):
    """Vertex indices below the edges, from the records (independently of gmsh)."""
    records = numbering.records
    at_vertex = {at: i for i, at in enumerate(numbering.vertices, start=1)}
    out = set()
    for e in edges:
        for child in records.children[numbering.edges[e - 1]]:
            out.add(at_vertex[child])
    return sorted(out)


class Gmsh:
    """gmsh with a model read from a BREP file, healing off (as the mesher reads it)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        gmsh.initialize([], readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        for name in HEALING_OFF:
            gmsh.option.setNumber(name, 0)
        gmsh.model.occ.importShapes(str(self.path), highestDimOnly=False)
        gmsh.model.occ.synchronize()
        return gmsh

    def __exit__(self, *exc):
        gmsh.finalize()
        return False


def face_centres_and_normals(g):
    out = {}
    for _, t in g.model.getEntities(2):
        lo, hi = g.model.getParametrizationBounds(2, t)
        middle = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])]
        out[t] = (np.array(g.model.occ.getCenterOfMass(2, t)), g.model.occ.getMass(2, t),
                  np.array(g.model.getNormal(t, middle)))
    return out


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom"])
def test_a_few_faces_read_back_with_their_curves_and_vertices_only(repaired, tmp_path, name):
    folder = repaired(name)
    man = manifest_mod.read(folder / "manifest.json")
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    faces = [3, 4, 5, len(man.faces)]  # a run and the last face, in manifest order
    edges = sorted({e for f in faces for e in numbering.face_edges[f]})
    vertices = vertices_of(numbering, edges)
    part = tmp_path / "part.brep"
    part.write_bytes(sub_brep(source, faces, edges, vertices))

    with Gmsh(folder / "geometry.brep") as g:
        whole = face_centres_and_normals(g)
    with Gmsh(part) as g:
        assert [len(g.model.getEntities(d)) for d in (0, 1, 2)] == [len(vertices), len(edges), len(faces)]
        got = face_centres_and_normals(g)
        # faces come in the order given; gmsh's tags of the whole BREP are the manifest's
        for tag, f in zip(sorted(got), faces):
            centre, area, normal = got[tag]
            w_centre, w_area, w_normal = whole[f]
            assert np.allclose(centre, man.faces[f - 1].centroid, atol=1e-6)
            assert np.allclose(centre, w_centre, atol=1e-9) and area == pytest.approx(w_area, rel=1e-12)
            assert np.allclose(normal, w_normal, atol=1e-12), f"face {f} turned over"
        mids = []
        for _, t in g.model.getEntities(1):
            lo, hi = g.model.getParametrizationBounds(1, t)
            mids.append(g.model.getValue(1, t, [0.5 * (lo[0] + hi[0])]))
        want = np.array([man.edges[e - 1].midpoint for e in edges])
        assert np.allclose(sorted_rows(np.array(mids)), sorted_rows(want), atol=1e-6)
        points = np.array([g.model.getValue(0, t, []) for _, t in g.model.getEntities(0)])
        wanted = np.array([man.vertices[v - 1].xyz for v in vertices])
        assert np.allclose(sorted_rows(points), sorted_rows(wanted), atol=1e-6)


def sorted_rows(a):
    return a[np.lexsort(np.round(a, 4).T[::-1])]


def test_opencascade_reads_it_valid_with_the_same_counts(repaired, tmp_path):
    """Checked with a reader we did not write: OpenCASCADE's, and its validity check."""
    BRepTools = pytest.importorskip("OCP.BRepTools")
    from OCP.BRep import BRep_Builder
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.GProp import GProp_GProps
    from OCP.BRepGProp import BRepGProp
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS_Shape
    from OCP.TopTools import TopTools_IndexedMapOfShape

    folder = repaired("deck_panel")
    man = manifest_mod.read(folder / "manifest.json")
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    faces = list(range(10, 22))
    edges = sorted({e for f in faces for e in numbering.face_edges[f]})
    vertices = vertices_of(numbering, edges)
    for carrier in (False, True):
        part = tmp_path / f"part-{carrier}.brep"
        part.write_bytes(sub_brep(source, faces, edges, vertices, edge_carrier=carrier))
        shape = TopoDS_Shape()
        assert BRepTools.BRepTools.Read_s(shape, str(part), BRep_Builder())
        counts = []
        for kind in (TopAbs_FACE, TopAbs_EDGE, TopAbs_VERTEX):
            found = TopTools_IndexedMapOfShape()
            TopExp.MapShapes_s(shape, kind, found)
            counts.append(found.Extent())
        assert counts == [len(faces) + carrier, len(edges), len(vertices)]
        if not carrier:  # the carrier is no face to check; it is removed once read
            assert BRepCheck_Analyzer(shape).IsValid()
            props = GProp_GProps()
            BRepGProp.SurfaceProperties_s(shape, props)
            assert props.Mass() == pytest.approx(sum(man.faces[f - 1].area for f in faces), rel=1e-9)


def test_the_carrier_makes_gmsh_number_the_curves_in_the_order_given(repaired, tmp_path):
    """gmsh numbers curves as it first meets them below the faces; with the carrier face
    first, in the order given (here reversed), whatever order the faces meet them in."""
    folder = repaired("deck_panel")
    man = manifest_mod.read(folder / "manifest.json")
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    faces = [7, 8, 9]
    edges = sorted({e for f in faces for e in numbering.face_edges[f]}, reverse=True)
    part = tmp_path / "part.brep"
    part.write_bytes(sub_brep(source, faces, edges, vertices_of(numbering, edges), edge_carrier=True))
    with Gmsh(part) as g:
        assert len(g.model.getEntities(2)) == len(faces) + 1
        g.model.removeEntities([(2, 1)])
        assert [t for _, t in g.model.getEntities(2)] == [2, 3, 4]
        mids = []
        for _, t in g.model.getEntities(1):
            lo, hi = g.model.getParametrizationBounds(1, t)
            mids.append(g.model.getValue(1, t, [0.5 * (lo[0] + hi[0])]))
        assert np.allclose(np.array(mids), np.array([man.edges[e - 1].midpoint for e in edges]), atol=1e-6)


def test_the_source_numbers_records_as_the_manifest(repaired):
    """read_source's own walk of the records gives the manifest's numbering (that of
    brep_text.read_numbering, `TopExp::MapShapes`)."""
    folder = repaired("double_bottom")
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    assert source.faces.tolist() == numbering.faces
    assert source.edges.tolist() == numbering.edges
    assert source.vertices.tolist() == numbering.vertices


@pytest.mark.parametrize("name", ["double_bottom", "warped_patch"])
@pytest.mark.parametrize("line_end", [b"\n", b"\r\n"])
def test_the_record_table_made_from_the_numbering_is_the_one_parsed(repaired, tmp_path, name, line_end):
    """`read_record_table(records=)` (the records `read_numbering` parsed already, as the
    meshing process reads a file ahead) gives the very arrays a parse of its own gives,
    with either line end, and the source made from it the same faces, edges and vertices."""
    from mesher.brep_text import read_record_table
    from mesher.sub_brep import source_of

    path = tmp_path / "geometry.brep"
    path.write_bytes((repaired(name) / "geometry.brep").read_bytes().replace(b"\n", line_end))
    text = read_text(path)
    records = read_numbering(text).records
    parsed, made = read_record_table(text), read_record_table(text, records=records)
    for field in ("text_start", "text_end", "child_start", "child_at"):
        a, b = getattr(parsed, field), getattr(made, field)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), field
    assert (parsed.child_way, parsed.kind) == (made.child_way, made.kind)
    assert [text.data[a:b] for a, b in zip(made.text_start[:50], made.text_end[:50])] == \
        [text.data[a:b] for a, b in zip(parsed.text_start[:50], parsed.text_end[:50])]
    one, other = source_of(text), source_of(text, records=records)
    for field in ("faces", "edges", "vertices"):
        assert getattr(one, field).tolist() == getattr(other, field).tolist()
    assert one.orientation == other.orientation


@pytest.mark.parametrize("name", ["double_bottom", "warped_patch"])
def test_the_record_ends_are_the_lone_stars_the_pattern_finds(repaired, tmp_path, name):
    """`record_ends` (one pass over the bytes) finds where the pattern `_RECORD_END` ends
    its matches: in a real file, in every cut of it, and in texts with stars next to
    other characters, at their ends and after the starting position; `read_text`
    refuses a file cut within its records as truncated, and reads it whole."""
    import re

    from mesher.backends import BrepError
    from mesher.brep_text import _RECORD_END, record_ends

    def by_pattern(data: bytes, position: int) -> list[int]:
        return [m.end() for m in _RECORD_END.finditer(data, position)]

    data = (repaired(name) / "geometry.brep").read_bytes()
    samples = [(data, 0), (data, len(data) // 3)]
    samples += [(data[:cut], 0) for cut in range(len(data) // 2, len(data), max(1, len(data) // 97))]
    samples += [(text, at) for text in (b"*", b" * ", b"a*", b"*a", b"\t*\n*\r\n* *x x* **", b"\f*\v", b"", b"x")
                for at in (0, 1, 2)]
    for text, at in samples:
        assert record_ends(text, at).tolist() == by_pattern(text, at), (text[-40:], at)

    def refusal(text: bytes) -> str:
        path = tmp_path / "cut.brep"
        path.write_bytes(text)
        try:
            read_text(path)
        except BrepError as exc:
            return str(exc)
        return "read"

    cut = data[:data.rindex(b"*", 0, len(data) - 200)]
    assert re.search(r"truncated: \d+ shapes announced, \d+ complete", refusal(cut))
    assert refusal(data) == "read"


def section_counts(text: bytes) -> dict[str, int]:
    """The geometry sections' announced counts, from a BREP text's header lines."""
    head = text[:text.index(b"\nTShapes ")]
    return {line.split()[0].decode(): int(line.split()[1]) for line in head.split(b"\n")
            if line.split()[:1] and line.split()[0] in (b"Curve2ds", b"Curves", b"Surfaces")}


def occ_shape(path):
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(path), BRep_Builder())
    return shape


def occ_geometry(shape) -> list:
    """Per face (explorer order): its area and its surface's points at a few (u, v); per
    edge: its curve's points at its ends and middle: what the geometry sections hold."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out = []
    faces = TopExp_Explorer(shape, TopAbs_FACE)
    while faces.More():
        face = TopoDS.Face_s(faces.Current())
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(face, props)
        surface = BRep_Tool.Surface_s(face)
        points = [surface.Value(u, v) for u in (0.0, 0.5, 1.0) for v in (0.0, 0.25)]
        out.append(("face", props.Mass(), [(p.X(), p.Y(), p.Z()) for p in points]))
        faces.Next()
    edges = TopExp_Explorer(shape, TopAbs_EDGE)
    while edges.More():
        edge = TopoDS.Edge_s(edges.Current())
        curve, (first, last) = BRep_Tool.Curve_s(edge, 0.0, 0.0), BRep_Tool.Range_s(edge)
        points = [curve.Value(t) for t in (first, 0.5 * (first + last), last)]
        out.append(("edge", first, last, [(p.X(), p.Y(), p.Z()) for p in points]))
        edges.Next()
    return out


def whole_sections(source):
    import dataclasses

    return dataclasses.replace(source, geometry=None)


@pytest.mark.parametrize("name", ["deck_panel", "warped_patch"])
def test_the_geometry_sections_hold_only_what_the_records_use(repaired, tmp_path, name):
    """A sub-BREP carries only the curves and surfaces its records use, renumbered:
    OpenCASCADE reads it valid, with the same geometry, bit for bit, as the sub-BREP with
    the whole sections. Sections whose entries span lines (warped_patch's B-spline
    surfaces and trimmed 2D curves) are kept whole, as OpenCASCADE wrote them."""
    pytest.importorskip("OCP")
    from OCP.BRepCheck import BRepCheck_Analyzer

    folder = repaired(name)
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    whole_text = (folder / "geometry.brep").read_bytes()
    faces = [2, 3, 5, 8]
    edges = sorted({e for f in faces for e in numbering.face_edges[f]})
    vertices = vertices_of(numbering, edges)
    cut, whole = tmp_path / "cut.brep", tmp_path / "whole.brep"
    cut.write_bytes(sub_brep(source, faces, edges, vertices))
    whole.write_bytes(sub_brep(whole_sections(source), faces, edges, vertices))
    counts, all_counts = section_counts(cut.read_bytes()), section_counts(whole_text)
    assert section_counts(whole.read_bytes()) == all_counts
    assert counts["Curves"] == len({numbering.edge_curves[e - 1][0] for e in edges}) < all_counts["Curves"]
    multi_line = {n for n in ("Curve2ds", "Surfaces") if source.geometry is not None
                  and n.encode() not in source.geometry.lines and all_counts[n]}
    assert (multi_line == {"Curve2ds", "Surfaces"}) == (name == "warped_patch")
    for section in multi_line:  # whole, byte for byte
        assert counts[section] == all_counts[section]
        start = whole_text.index(b"\n%s " % section.encode())
        end = whole_text.index(b"\n", whole_text.index(b"\n", start + 1) + 1)
        assert whole_text[start:end] in cut.read_bytes()
    if "Surfaces" not in multi_line:  # a face record: type, then "restriction tolerance surface location"
        surfaces = {numbering.records.bodies[numbering.faces[f - 1]].strip().split(b"\n")[1].split()[2] for f in faces}
        assert counts["Surfaces"] == len(surfaces) < all_counts["Surfaces"]
    a, b = occ_shape(cut), occ_shape(whole)
    assert BRepCheck_Analyzer(a).IsValid()
    assert occ_geometry(a) == occ_geometry(b)


def test_curves_on_surfaces_are_renumbered_and_version_2_texts_kept_whole(tmp_path):
    """Edges with curves on surfaces (2D curves, a seam's two of them on a closed surface,
    its continuity glued to the second one's number: "3  3 4CN 1 0 0 20"): OpenCASCADE's
    version 3 text is cut, its version 2 text, where a line of end points follows each
    curve on a surface, is kept whole (a line the walk does not know)."""
    pytest.importorskip("OCP")
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.BRepTools import BRepTools
    from OCP.TopTools import TopTools_FormatVersion

    cylinder = BRepPrimAPI_MakeCylinder(10.0, 20.0).Shape()
    for version, cuts in (("VERSION_3", True), ("VERSION_2", False)):
        path = tmp_path / f"cylinder-{version}.brep"
        BRepTools.Write_s(cylinder, str(path), False, False, getattr(TopTools_FormatVersion, f"TopTools_FormatVersion_{version}"))
        source, numbering = read_source(path), read_numbering(read_text(path))
        assert source.geometry is not None  # each section's entries are one line
        for face in range(1, len(numbering.faces) + 1):
            edges = numbering.face_edges[face]
            vertices = vertices_of(numbering, edges)
            cut, whole = tmp_path / "cut.brep", tmp_path / "whole.brep"
            cut.write_bytes(sub_brep(source, [face], edges, vertices))
            whole.write_bytes(sub_brep(whole_sections(source), [face], edges, vertices))
            assert occ_geometry(occ_shape(cut)) == occ_geometry(occ_shape(whole))
            smaller = section_counts(cut.read_bytes()) != section_counts(whole.read_bytes())
            assert smaller == (cuts and face > 1), (version, face)  # face 1, the side, uses every curve
            if not cuts:
                assert cut.read_bytes() == whole.read_bytes()


def test_a_brep_with_triangulations_keeps_its_sections_whole(tmp_path):
    """Polygons on triangulations share their lines' shapes with other representations,
    so a BREP that carries a triangulation is never cut (read back by OpenCASCADE)."""
    pytest.importorskip("OCP")
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.BRepTools import BRepTools
    from OCP.TopTools import TopTools_FormatVersion

    box = BRepPrimAPI_MakeBox(10.0, 20.0, 30.0).Shape()
    BRepMesh_IncrementalMesh(box, 1.0)
    path = tmp_path / "box.brep"
    BRepTools.Write_s(box, str(path), True, False, TopTools_FormatVersion.TopTools_FormatVersion_VERSION_3)
    assert read_text(path).counts[b"Triangulations"] > 0
    source, numbering = read_source(path), read_numbering(read_text(path))
    assert source.geometry is None
    edges = numbering.face_edges[1]
    text = sub_brep(source, [1], edges, vertices_of(numbering, edges))
    assert text.startswith(source.head)
    part = tmp_path / "part.brep"
    part.write_bytes(text)
    assert [kind for kind, *_ in occ_geometry(occ_shape(part))].count("face") == 1


def plane_surfaces_and_lines(text: bytes) -> tuple[set[int], set[int]]:
    """The numbers of the planes in the Surfaces section and of the lines in the Curves
    section of a BREP text, read line by line (each entry on one line here)."""
    found = []
    for name, fields in ((b"Surfaces", 13), (b"Curves", 7)):
        start = text.index(b"\n%s " % name) + 1
        count = int(text[start:text.index(b"\n", start)].split()[1])
        lines = text[text.index(b"\n", start) + 1:].split(b"\n")[:count]
        found.append({k for k, line in enumerate(lines, start=1)
                      if line.split()[:1] == [b"1"] and len(line.split()) == fields})
    return found[0], found[1]


def stored_curves_on_surfaces(path) -> int:
    """How many curves on surfaces OpenCASCADE holds for the edges of the BREP at `path`
    (not those it computes on demand for a plane)."""
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    edges = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(occ_shape(path), TopAbs_EDGE, edges)
    return sum(1 for k in range(1, edges.Extent() + 1) for representation in edges.FindKey(k).TShape().Curves()
               if representation.IsCurveOnSurface())


def curves_on_faces(shape) -> list:
    """Per face and edge below it (explorer order): the edge's curve on the face's
    surface as OpenCASCADE gives it (stored, or computed for a plane), a 2D line's point,
    direction and range bit for bit."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve2d
    from OCP.Geom2d import Geom2d_Line
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out = []
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face_s(explorer.Current())
        edge_explorer = TopExp_Explorer(face, TopAbs_EDGE)
        while edge_explorer.More():
            edge = TopoDS.Edge_s(edge_explorer.Current())
            curve = BRep_Tool.CurveOnSurface_s(edge, face, 0.0, 0.0)
            ends = BRepAdaptor_Curve2d(edge, face)
            if isinstance(curve, Geom2d_Line):
                line = curve.Lin2d()
                out.append((line.Location().X(), line.Location().Y(), line.Direction().X(),
                            line.Direction().Y(), ends.FirstParameter(), ends.LastParameter()))
            else:
                out.append((type(curve).__name__, ends.FirstParameter(), ends.LastParameter()))
            edge_explorer.Next()
        explorer.Next()
    return out


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom_dirty"])
def test_line_edges_of_plane_faces_carry_the_curves_opencascade_computes_on_them(repaired, tmp_path, name):
    """Each line edge of a plane face gets its curve in that plane (a 2D line), once per
    plane, whatever the number of faces on it: OpenCASCADE reads them stored, valid, and
    equal bit for bit to the curves it computes on demand where the BREP holds none
    (those gmsh meshed with so far); the sub-BREP without them, read likewise, is the
    reference."""
    pytest.importorskip("OCP")
    import dataclasses

    from OCP.BRepCheck import BRepCheck_Analyzer

    folder = repaired(name)
    whole_text = (folder / "geometry.brep").read_bytes()
    source, numbering = read_source(folder / "geometry.brep"), numbering_of(folder)
    assert source.plane_lines is not None
    faces = list(range(1, min(40, len(numbering.faces)) + 1))
    edges = sorted({e for f in faces for e in numbering.face_edges[f]})
    vertices = vertices_of(numbering, edges)
    with_curves, without = tmp_path / "with.brep", tmp_path / "without.brep"
    with_curves.write_bytes(sub_brep(source, faces, edges, vertices))
    without.write_bytes(sub_brep(dataclasses.replace(source, plane_lines=None), faces, edges, vertices))

    planes, lines = plane_surfaces_and_lines(whole_text)
    bodies = numbering.records.bodies
    expected = set()
    for f in faces:
        restriction, tolerance, surface, location = bodies[numbering.faces[f - 1]].strip().split(b"\n")[1].split()
        if int(surface) in planes and location == b"0":
            expected |= {(e, int(surface)) for e in numbering.face_edges[f] if numbering.edge_curves[e - 1]
                         and numbering.edge_curves[e - 1][0] in lines}
    assert len(expected) > len(faces)
    assert section_counts(with_curves.read_bytes())["Curve2ds"] == len(expected)
    assert section_counts(without.read_bytes())["Curve2ds"] == 0

    shape, reference = occ_shape(with_curves), occ_shape(without)
    assert BRepCheck_Analyzer(shape).IsValid()
    got, want = curves_on_faces(shape), curves_on_faces(reference)
    assert got == want
    assert sum(isinstance(c[0], float) for c in got) >= len(expected)
    assert occ_geometry(shape) == occ_geometry(reference)
    assert stored_curves_on_surfaces(with_curves) == len(expected)
    assert stored_curves_on_surfaces(without) == 0


def slanted_breps(tmp_path, turns: int) -> list[tuple[Path, int]]:
    """BREPs of a box and of a polygon face turned about skew axes (random, seeded), their
    stored curves on planes taken off as the repair does: planes and lines in no axis'
    direction. Each with the number of faces on each of its edges."""
    import math
    import random

    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon, BRepBuilderAPI_Transform
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.BRepTools import BRepTools
    from OCP.gp import gp_Ax1, gp_Dir, gp_Pnt, gp_Trsf
    from OCP.TopTools import TopTools_FormatVersion

    from shipcad.repair.pcurves import drop_on_planes

    pick = random.Random(17)
    out = []
    for k in range(turns):
        turn = gp_Trsf()
        turn.SetRotation(gp_Ax1(gp_Pnt(*(pick.uniform(-1e4, 1e4) for _ in range(3))),
                                gp_Dir(*(pick.uniform(-1.0, 1.0) for _ in range(3)))), pick.uniform(0.1, 6.2))
        sides = pick.randint(3, 9)
        polygon = BRepBuilderAPI_MakePolygon()
        for j in range(sides):
            radius, angle = pick.uniform(500.0, 3000.0), 2 * math.pi * j / sides
            polygon.Add(gp_Pnt(1234.5 + radius * math.cos(angle), 777.7 + radius * math.sin(angle), 333.3))
        polygon.Close()
        box = BRepPrimAPI_MakeBox(*(pick.uniform(10.0, 3000.0) for _ in range(3))).Shape()
        for name, solid, faces_per_edge in ((f"box{k}", box, 2), (f"polygon{k}", BRepBuilderAPI_MakeFace(polygon.Wire()).Face(), 1)):
            shape = BRepBuilderAPI_Transform(solid, turn, True).Shape()
            drop_on_planes(shape)
            path = tmp_path / f"{name}.brep"
            BRepTools.Write_s(shape, str(path), False, False, TopTools_FormatVersion.TopTools_FormatVersion_VERSION_3)
            out.append((path, faces_per_edge))
    return out


def with_and_without_curves_on_planes(path: Path) -> tuple[bytes, bytes, int]:
    """The sub-BREP of every face of the BREP at `path`, with the curves on planes and
    without; and its number of edges."""
    import dataclasses

    source, numbering = read_source(path), read_numbering(read_text(path))
    assert read_text(path).counts[b"Curve2ds"] == 0
    faces = list(range(1, len(numbering.faces) + 1))
    edges = sorted({e for f in faces for e in numbering.face_edges[f]})
    vertices = vertices_of(numbering, edges)
    return (sub_brep(source, faces, edges, vertices),
            sub_brep(dataclasses.replace(source, plane_lines=None), faces, edges, vertices), len(edges))


def test_slanted_lines_on_slanted_planes_get_the_curves_opencascade_computes(tmp_path):
    """The same on planes and lines in no axis' direction: point, unit direction and
    range are OpenCASCADE's, bit for bit."""
    pytest.importorskip("OCP")
    from OCP.BRepCheck import BRepCheck_Analyzer

    slanted = 0
    for path, faces_per_edge in slanted_breps(tmp_path, 12):
        text, reference, edges = with_and_without_curves_on_planes(path)
        with_curves, without = path.with_suffix(".with.brep"), path.with_suffix(".without.brep")
        with_curves.write_bytes(text)
        without.write_bytes(reference)
        assert stored_curves_on_surfaces(with_curves) == faces_per_edge * edges
        got, want = curves_on_faces(occ_shape(with_curves)), curves_on_faces(occ_shape(without))
        assert got == want and all(isinstance(c[0], float) for c in got)
        assert BRepCheck_Analyzer(occ_shape(with_curves)).IsValid()
        slanted += sum(0.01 < abs(c[2]) < 0.99 for c in got)  # slanted in their planes
    assert slanted >= 24


def test_gmsh_places_points_on_faces_as_it_did_without_the_curves_on_planes(tmp_path):
    """gmsh (its own OpenCASCADE, not OCP's) puts every curve's points on its faces at
    the same (u, v), bit for bit, whether it reads the curves on the planes or computes
    them: what its face meshing uses them for."""
    pytest.importorskip("OCP")
    for path, _ in slanted_breps(tmp_path, 12):
        text, reference, _ = with_and_without_curves_on_planes(path)
        points = []
        for variant, data in (("with", text), ("without", reference)):
            part = path.with_suffix(f".{variant}.brep")
            part.write_bytes(data)
            with Gmsh(part) as g:
                here = []
                for _, face in g.model.getEntities(2):
                    for _, curve in g.model.getBoundary([(2, face)], oriented=False):
                        lo, hi = g.model.getParametrizationBounds(1, abs(curve))
                        ts = [lo[0] + (hi[0] - lo[0]) * k / 7 for k in range(8)]
                        here.append(list(g.model.reparametrizeOnSurface(1, abs(curve), ts, face)))
                points.append(here)
        assert points[0] == points[1] and len(points[0]) >= 3
