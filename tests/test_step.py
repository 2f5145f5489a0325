"""The STEP (and IGES) other tools get: every junction and load point kept, faces named
and coloured, found through the manifest; checked by re-reading with tools we did not
write (OCP's own readers, plain gmsh without the manifest, netgen, FreeCAD).

The measure that catches a lost junction is the free-edge count of a mesh of the file
(edges used by one element only): a crack adds free edges, while duplicate-node counts
stay at 0. The BREP is the reference: its mesh under the same reader and size must
have exactly as many free edges as the STEP's."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import FIXTURES, REFERENCE, square_panel
from mesher import manifest as manifest_io
from shipcad import reread as rr
from shipcad.api import repair_file
from shipcad.cad_export import read_cad_file, split_for_exchange, write_extra_formats

MODELS = ("deck_panel", "double_bottom", "warped_patch", "G1", "W1")
ROOT = Path(__file__).resolve().parents[1]
MESH_SIZE = 2.0
"""The re-read meshes are made at this many times the manifest's target size (fewer elements, same topology)."""


def _source(name: str) -> Path:
    if name in ("G1", "W1"):
        path = REFERENCE / f"{name}.json"
        if not path.exists():
            pytest.skip(f"../shared/reference/{name}.json is not here")
        return path
    return FIXTURES / f"{name}.json"


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """model name -> its repaired folder, with geometry.iges and geometry-shells.brep."""
    cache = {}

    def get(name: str) -> Path:
        if name not in cache:
            out = tmp_path_factory.mktemp(name) / "out"
            repair_file(_source(name), out)
            write_extra_formats(out)
            cache[name] = out
        return cache[name]

    return get


@pytest.fixture(scope="module")
def gmsh_seen(folder):
    """(model, file) -> what plain gmsh saw and meshed, once per module."""
    cache = {}

    def get(name: str, file: str) -> dict:
        if (name, file) not in cache:
            out = folder(name)
            manifest = manifest_io.read(out / "manifest.json")
            cache[name, file] = rr.reread("gmsh", out / file, MESH_SIZE * manifest.sizes.target_size,
                                          _points(manifest), reference=out / "geometry.brep")
            assert "error" not in cache[name, file], cache[name, file]
        return cache[name, file]

    return get


def _points(manifest) -> list:
    return [v.xyz for v in manifest.vertices if "response_point" in v.roles]


def _inner(manifest) -> tuple[int, int]:
    return (sum(len(f.embedded_edges) for f in manifest.faces), sum(len(f.embedded_vertices) for f in manifest.faces))


@pytest.mark.parametrize("name", MODELS)
def test_gmsh_meshes_the_step_with_the_brep_free_edges_and_every_point_a_node(gmsh_seen, folder, name):
    manifest = manifest_io.read(folder(name) / "manifest.json")
    brep, step = gmsh_seen(name, "geometry.brep"), gmsh_seen(name, "geometry.step")
    assert step["free_mesh_edges"] == brep["free_mesh_edges"], (brep, step)
    assert step["cracks"] == 0 and brep["cracks"] == 0
    assert step["points_missing"] == 0 and brep["points_missing"] == 0
    assert step["elements"] > 0
    # the split added faces exactly where the BREP had inner edges or vertices
    edges, vertices = _inner(manifest)
    assert (step["faces"] > len(manifest.faces)) == bool(edges or vertices)


@pytest.mark.parametrize("name", ("deck_panel", "G1"))
def test_gmsh_meshes_the_iges_as_the_brep(gmsh_seen, name):
    iges = gmsh_seen(name, "geometry.iges")
    assert iges["free_mesh_edges"] == gmsh_seen(name, "geometry.brep")["free_mesh_edges"]
    assert iges["cracks"] == 0 and iges["points_missing"] == 0
    assert iges["faces"] == gmsh_seen(name, "geometry.step")["faces"]


@pytest.mark.parametrize("name", MODELS)
def test_every_step_face_is_named_and_found_through_the_manifest(folder, name):
    """OCP's STEP reader gives every face the name the manifest lists, the names are
    unique, and the pieces of each BREP face add up to its area."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_FACE

    from shipcad.repair.fuse import shape_map

    out = folder(name)
    manifest = manifest_io.read(out / "manifest.json")
    assert manifest.step is not None and manifest.step.file == "geometry.step"
    assert manifest.step.left_inside == 0
    listed = [f.name for f in manifest.step.faces]
    shape, names = read_cad_file(out / "geometry.step")
    assert all(names) and len(set(names)) == len(names)
    assert sorted(names) == sorted(listed)  # found by name: readers need not keep the file's order
    faces = shape_map(shape, TopAbs_FACE)
    brep_face = {f.name: f.face for f in manifest.step.faces}
    area: dict[int, float] = {}
    for i, name_read in enumerate(names, start=1):
        entry = manifest.face(brep_face[name_read])
        plates = name_read.split("/")[0].split("+")
        assert plates == [f"plate:{p}" for p in sorted({s.id for s in entry.sources if s.kind == "plate"})]
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(faces.FindKey(i), props)
        area[entry.index] = area.get(entry.index, 0.0) + props.Mass()
    assert sorted(area) == [f.index for f in manifest.faces]
    for f in manifest.faces:
        assert area[f.index] == pytest.approx(f.area, rel=1e-6)


def test_step_faces_carry_the_colour_of_their_kind(folder):
    text = (folder("deck_panel") / "geometry.step").read_text(encoding="latin-1")
    manifest = manifest_io.read(folder("deck_panel") / "manifest.json")
    kinds = {manifest.face(f.face).role for f in manifest.step.faces}
    assert {"web_strip", "regular"} <= kinds
    colours = {line.split("(", 1)[1] for line in text.splitlines() if "COLOUR_RGB" in line}
    assert len(colours) >= 2  # plating and web at least
    assert text.count("STYLED_ITEM") >= len(manifest.step.faces)


def test_manifest_keeps_the_brep_numbering_and_checks_the_step_field(folder, tmp_path):
    out = folder("deck_panel")
    data = json.loads((out / "manifest.json").read_text())
    shape, _ = read_cad_file(out / "geometry.brep")
    _, origin, info = split_for_exchange(shape, data["tolerance"])
    assert info["left_inside"] == 0
    assert sorted(set(origin)) == [f["index"] for f in data["faces"]]
    data["step"]["faces"][0]["face"] = len(data["faces"]) + 1
    bad = tmp_path / "manifest.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(manifest_io.ManifestError, match=r"step face 1 .*: face \d+ is not an index"):
        manifest_io.read(bad)


@pytest.mark.parametrize("name", MODELS)
def test_ocp_reads_the_step_iges_and_shells_valid(folder, name):
    out = folder(name)
    manifest = manifest_io.read(out / "manifest.json")
    step = rr.ocp_seen(out / "geometry.step")
    iges = rr.ocp_seen(out / "geometry.iges")
    shells = rr.ocp_seen(out / "geometry-shells.brep")
    assert step["valid"] and iges["valid"] and shells["valid"], (step, iges, shells)
    assert (iges["faces"], iges["edges"], iges["vertices"]) == (step["faces"], step["edges"], step["vertices"])
    assert iges["named_faces"] == iges["faces"]
    assert (shells["faces"], shells["edges"], shells["vertices"]) == \
        (len(manifest.faces), len(manifest.edges), len(manifest.vertices))


@pytest.mark.parametrize("name", ("warped_patch", "G1"))
def test_the_step_has_no_pcurves_and_the_reader_still_gets_every_face_on_its_surface(folder, name):
    """The writer leaves out the 2D curves of edges on faces (half the file); OCCT's reader
    rebuilds them, warped (B-spline) faces included, and the faces check valid."""
    out = folder(name)
    text = (out / "geometry.step").read_bytes()
    assert b"PCURVE" not in text and b"DEFINITIONAL_REPRESENTATION" not in text
    assert text.count(b"ADVANCED_FACE(") == len(manifest_io.read(out / "manifest.json").step.faces)
    seen = rr.ocp_seen(out / "geometry.step")
    assert seen["valid"] and seen["faces"] == text.count(b"ADVANCED_FACE(")


@pytest.mark.skipif(not rr.available("freecad"), reason="freecadcmd is not installed")
@pytest.mark.parametrize("name", ("deck_panel", "warped_patch", "G1", "W1"))
def test_freecad_reads_the_step_valid(folder, name):
    out = folder(name)
    seen = rr.reread("freecad", out / "geometry.step", 0)
    ocp = rr.ocp_seen(out / "geometry.step")
    assert seen.get("valid") is True, seen
    assert (seen["faces"], seen["edges"], seen["vertices"]) == (ocp["faces"], ocp["edges"], ocp["vertices"])


@pytest.mark.skipif(not rr.available("netgen"), reason="netgen-mesher is not installed")
@pytest.mark.parametrize("name", ("deck_panel", "warped_patch", "G1"))
def test_netgen_meshes_the_step_without_cracks_and_every_point_a_node(folder, name):
    out = folder(name)
    manifest = manifest_io.read(out / "manifest.json")
    size, points = MESH_SIZE * manifest.sizes.target_size, _points(manifest)
    brep = rr.reread("netgen", out / "geometry.brep", size, points, reference=out / "geometry.brep")
    step = rr.reread("netgen", out / "geometry.step", size, points, reference=out / "geometry.brep")
    assert "error" not in brep and "error" not in step, (brep, step)
    # netgen's mesh of the split faces differs along the free edges too, so the counts
    # may differ by a few; a crack is a free mesh edge off the BREP's free edges
    assert step["cracks"] == 0 and brep["cracks"] == 0, (brep, step)
    assert step["points_missing"] == 0 and brep["points_missing"] == 0


def test_a_stiffener_ending_inside_a_plate_becomes_a_shared_edge_in_the_step(tmp_path, write_doc):
    """The smallest case: a rod that stops half-way across a plate and a response point
    in it. The BREP holds them INTERNAL in the plate's face; the STEP's faces share them."""
    doc = square_panel()
    doc["points"] += [{"id": 11, "xyz": [500, 100, 0]}, {"id": 12, "xyz": [1200, 100, 0]}]
    doc["rods"] = [{"id": 1, "points": [11, 12]}]
    out = tmp_path / "out"
    repaired = repair_file(write_doc(doc), out)
    inner_edges, inner_vertices = _inner(repaired.manifest)
    assert inner_edges >= 1 and inner_vertices >= 1
    shape, names = read_cad_file(out / "geometry.step")
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE

    from shipcad.repair.fuse import ancestors, internal_edges, internal_vertices, shape_map, sub_shapes

    assert not any(internal_edges(f) or internal_vertices(f) for f in sub_shapes(shape, TopAbs_FACE))
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    rod = next(e for e in repaired.manifest.edges if e.rod is not None and abs(e.midpoint[1] - 100) < 1e-6)
    shared = [i for i in range(1, edge_faces.Extent() + 1) if edge_faces.FindFromIndex(i).Size() == 2
              and _on_segment(edge_faces.FindKey(i), (500, 100, 0), (1200, 100, 0))]
    assert shared, f"the rod's edge (length {rod.length}) is not shared by two STEP faces"
    gmsh_brep = rr.reread("gmsh", out / "geometry.brep", 100, _points(repaired.manifest), reference=out / "geometry.brep")
    gmsh_step = rr.reread("gmsh", out / "geometry.step", 100, _points(repaired.manifest), reference=out / "geometry.brep")
    assert gmsh_step["free_mesh_edges"] == gmsh_brep["free_mesh_edges"] and gmsh_step["points_missing"] == 0
    assert gmsh_step["cracks"] == 0


def _on_segment(edge, a, b) -> bool:
    import numpy as np
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.TopoDS import TopoDS

    curve = BRepAdaptor_Curve(TopoDS.Edge_s(edge))
    p = curve.Value(0.5 * (curve.FirstParameter() + curve.LastParameter()))
    a, b, p = np.array(a, float), np.array(b, float), np.array([p.X(), p.Y(), p.Z()])
    t = np.dot(p - a, b - a) / np.dot(b - a, b - a)
    return 0 < t < 1 and np.linalg.norm(a + t * (b - a) - p) < 1e-6


def test_iges_and_shells_repeat_byte_for_byte(tmp_path):
    outs = []
    for run in ("a", "b"):
        out = tmp_path / run
        repair_file(FIXTURES / "deck_panel.json", out)
        write_extra_formats(out)
        outs.append(out)
    for name in ("geometry.step", "geometry.iges", "geometry-shells.brep"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_the_extra_formats_command_refuses_a_folder_without_manifest_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "shipcad.cad_export", str(tmp_path)], capture_output=True,
                          text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "manifest.json" in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ("deck_panel", "G1", "W1"))
def test_repair_report_gives_the_smallest_entities_and_loosest_tolerances(folder, name):
    out = folder(name)
    report = json.loads((out / "repair-report.json").read_text())
    manifest = manifest_io.read(out / "manifest.json")
    found = report["extremes"]
    assert found["smallest_edge"]["length_mm"] == pytest.approx(min(e.length for e in manifest.edges), abs=1e-6)
    assert found["smallest_face"]["area_mm2"] == pytest.approx(min(f.area for f in manifest.faces), abs=1e-3)
    assert 0 < found["narrowest_face"]["width_mm"]
    for key in ("largest_vertex_tolerance", "largest_edge_tolerance"):
        assert found[key]["tolerance_mm"] <= manifest.tolerance
    assert found["over_tolerance"] == {"vertices": [], "edges": []}
    assert report["short_edges"]["count"] == 0 and found["thin_faces"] == []


def _colours_read_back(path: Path) -> dict:
    """Face name -> its surface colour (sRGB, 6 decimals) as OCCT's XCAF reader reads the file."""
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDF import TDF_LabelSequence
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    _, names = read_cad_file(path)
    doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    reader = STEPCAFControl_Reader()
    reader.SetColorMode(True)
    reader.ReadFile(str(path))
    reader.Transfer(doc)
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colours = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    roots = TDF_LabelSequence()
    shapes.GetFreeShapes(roots)
    assert roots.Length() == 1
    faces = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shapes.GetShape_s(roots.Value(1)), TopAbs_FACE, faces)
    out = {}
    for i in range(1, faces.Extent() + 1):
        colour = Quantity_Color()
        found = colours.GetColor(faces.FindKey(i), XCAFDoc_ColorType.XCAFDoc_ColorSurf, colour)
        out[names[i - 1]] = tuple(round(v, 6) for v in colour.Values(Quantity_TypeOfColor.Quantity_TOC_sRGB)) \
            if found else None
    return out


@pytest.mark.parametrize("name", ["deck_panel", "warped_patch"])
def test_faces_coloured_on_the_text_read_back_as_the_writers_colours(name, tmp_path):
    """The colours put on the written text (one style per colour, a styled item per face)
    are, face by face, the ones OCCT's writer gives when it colours the faces itself, as
    OCCT's XCAF reader reads them back: the kind's colour on every face, on the text
    route and on the model route of the shells' regrouping alike."""
    import re

    from shipcad import exchange_step_text
    from shipcad.api import load, repair
    from shipcad.cad_export import KIND_COLOURS, prepare_step

    model, _ = load(FIXTURES / f"{name}.json")
    repaired = repair(model)

    names = []

    def written(path: Path, by_writer: bool = False) -> Path:
        step = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance, colours_by_writer=by_writer)
        names[:] = [f.name for f in step.faces]
        step.write(path)
        return path

    by_writer = _colours_read_back(written(tmp_path / "writer.step", by_writer=True))
    on_text = written(tmp_path / "text.step")
    assert _colours_read_back(on_text) == by_writer
    assert set(by_writer) == set(names)
    assert None not in by_writer.values() and len(set(by_writer.values())) >= 2
    text = on_text.read_bytes()
    assert text.count(b"= STYLED_ITEM(") == len(by_writer)
    assert text.count(b"= COLOUR_RGB(") == len(set(by_writer.values())) <= len(KIND_COLOURS)
    regrouped = exchange_step_text.regroup_shells
    try:  # the model route: the same bytes
        exchange_step_text.regroup_shells = lambda *args: False
        assert written(tmp_path / "model.step").read_bytes() == text
    finally:
        exchange_step_text.regroup_shells = regrouped
    assert re.search(rb"MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION\('',\(", text)


def test_a_step_file_without_its_shape_representation_is_not_coloured(tmp_path):
    from shipcad.exchange_step_text import colour_faces, colour_records

    assert colour_records(5, [], [], 9) == b""  # no faces (rods alone): no empty presentation

    source = tmp_path / "in.step"
    source.write_bytes(b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n"
                       b"#1 = SHELL_BASED_SURFACE_MODEL('',(#2));\n#2 = OPEN_SHELL('',(#4));\n"
                       b"#4 = ADVANCED_FACE('a',(#6),#7,.T.);\nENDSEC;\nEND-ISO-10303-21;\n")
    out = tmp_path / "out.step"
    assert colour_faces(source, out, {"a": (0.5, 0.5, 0.5)}) is False
    assert not out.exists()
    source.write_bytes(source.read_bytes().replace(b"#4 = ADVANCED", b"#3 = SHAPE_REPRESENTATION('',(#1),#9);\n#4 = ADVANCED"))
    assert colour_faces(source, out, {"a": (0.5, 0.5, 0.5), "b": (1.0, 0.0, 0.0)}) is False  # face b is not there
    assert colour_faces(source, out, {"a": (0.5, 0.5, 0.5)}) is True
    assert b"= STYLED_ITEM('color',(#11),#4);" in out.read_bytes()
    assert b"#13 = MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#12)\n    ,#9);\n" in out.read_bytes()
