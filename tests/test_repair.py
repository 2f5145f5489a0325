"""The repair stage: build geometry, repair it and check what came out."""
import json
import math

import numpy as np
import pytest
from OCP.BRep import BRep_Builder, BRep_Tool
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepTools import BRepTools
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
from OCP.TopoDS import TopoDS, TopoDS_Shape

from conftest import FIXTURES, REFERENCE_AREA_M2, reference_file, square_panel
from shipcad.api import load, repair_file
from shipcad.readers import from_data
from shipcad.repair import repair
from shipcad.repair.fuse import shape_map
from shipcad.validate import validate


def repaired_model(doc):
    model = from_data(doc)
    validate(model)
    return repair(model)


def read_brep(path):
    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(path), BRep_Builder())
    return shape


def test_small_panel_is_valid_and_keeps_its_area():
    r = repaired_model(square_panel())
    assert BRepCheck_Analyzer(r.shape).IsValid()
    opening = 200 * 120 + math.pi * 60 ** 2
    expected = 2000 * 1000 + 2000 * 400 - opening
    assert r.report["area"]["output_mm2"] == pytest.approx(expected, rel=1e-3)
    assert abs(r.report["area"]["relative_error"]) < 1e-3


def test_web_is_split_in_four_strips_with_its_opening_in_the_middle_two():
    r = repaired_model(square_panel())
    strips = [f for f in r.manifest.faces if f.role == "web_strip"]
    assert {f.web.strip for f in strips} == {1, 2, 3, 4}
    assert all(f.web.web == 2 and f.web.of == 4 for f in strips)
    opening_edges = [e for e in r.manifest.edges if "opening" in e.roles]
    assert opening_edges
    faces_of_opening = set()
    edge_faces = _edge_face_indices(r.shape)
    for e in opening_edges:
        faces_of_opening.update(edge_faces[e.index])
    assert {r.manifest.face(i).web.strip for i in faces_of_opening} == {2, 3}
    ratios = r.report["webs"]["2"]["ratios"]
    assert len(ratios) == 4 and sum(ratios) == pytest.approx(1.0)


def test_web_strips_come_before_plates_in_meshing_order_and_order_is_index():
    r = repaired_model(square_panel())
    roles = [f.role for f in r.manifest.faces]
    first_other = next(i for i, role in enumerate(roles) if role != "web_strip")
    assert all(role != "web_strip" for role in roles[first_other:])
    assert [f.order for f in r.manifest.faces] == list(range(len(roles)))


def test_rods_are_chains_of_brep_edges_and_response_points_vertices():
    r = repaired_model(square_panel())
    rod_edges = [e for e in r.manifest.edges if e.rod == 1]
    assert rod_edges and "rod" in rod_edges[0].roles
    assert sum(e.length for e in rod_edges) == pytest.approx(2000, rel=1e-6)
    points = [v for v in r.manifest.vertices if "response_point" in v.roles]
    assert len(points) == 1 and np.allclose(points[0].xyz, [500, 800, 0])
    # the response point is embedded in the deck face it lies in
    deck = [f for f in r.manifest.faces if any(s.id == 1 for s in f.sources) and f.role == "regular"]
    assert any(points[0].index in f.embedded_vertices for f in deck)


def test_web_heights_carry_one_division():
    r = repaired_model(square_panel())
    heights = [e for e in r.manifest.edges if "web_height" in e.roles]
    assert heights and all(e.divisions == 1 for e in heights)
    # the two web ends and the virtual stiffeners, each cut into 4 strip pieces
    assert len(heights) % 4 == 0 and len(heights) >= 8
    assert any("virtual_stiffener" in e.roles for e in heights)


def test_provenance_is_complete_and_numbering_matches_the_brep(tmp_path, write_doc):
    path = write_doc(square_panel())
    repair_file(path, tmp_path / "out")
    shape = read_brep(tmp_path / "out" / "geometry.brep")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    faces, edges, vertices = (shape_map(shape, k) for k in (TopAbs_FACE, TopAbs_EDGE, TopAbs_VERTEX))
    assert faces.Extent() == len(manifest["faces"])
    assert edges.Extent() == len(manifest["edges"])
    assert vertices.Extent() == len(manifest["vertices"])
    for f in manifest["faces"]:
        assert f["sources"], f
    for v in manifest["vertices"]:
        p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertices.FindKey(v["index"])))
        assert np.allclose([p.X(), p.Y(), p.Z()], v["xyz"], atol=1e-5)
    report = json.loads((tmp_path / "out" / "repair-report.json").read_text())
    assert report["valid"] and report["counts"]["output"]["faces"] == len(manifest["faces"])


def test_floating_stiffener_and_short_plate_are_closed():
    doc = square_panel()
    # the web stops 1 mm short of the deck, the stiffener floats 0.8 mm above it
    for p in doc["points"]:
        if p["id"] in (5, 6):
            p["xyz"][2] = -1.0
        if p["id"] in (9, 10):
            p["xyz"][2] = 0.8
    r = repaired_model(doc)
    clean = repaired_model(square_panel())
    assert BRepCheck_Analyzer(r.shape).IsValid()
    assert r.report["counts"]["output"]["shared_edges"] == clean.report["counts"]["output"]["shared_edges"]
    assert r.report["counts"]["output"]["free_edges"] == clean.report["counts"]["output"]["free_edges"]
    assert len(r.manifest.faces) == len(clean.manifest.faces)
    kinds = {f["kind"] for f in r.report["fixes"]}
    assert "snapped_to_plate" in kinds


def test_warped_plate_is_one_non_planar_face():
    doc = {
        "format": "shipcad", "version": 1,
        "points": [{"id": 1, "xyz": [0, 0, 0]}, {"id": 2, "xyz": [1000, 0, 0]},
                   {"id": 3, "xyz": [1000, 1000, 150]}, {"id": 4, "xyz": [0, 1000, 0]}],
        "plates": [{"id": 7, "corners": [1, 2, 3, 4]}],
    }
    r = repaired_model(doc)
    assert len(r.manifest.faces) == 1 and r.manifest.faces[0].role == "warped"
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Plane

    face = TopoDS.Face_s(shape_map(r.shape, TopAbs_FACE).FindKey(1))
    assert BRepAdaptor_Surface(face).GetType() != GeomAbs_Plane
    from shipcad.geom import bilinear_area

    expected = bilinear_area(np.array([[0, 0, 0], [1000, 0, 0], [1000, 1000, 150], [0, 1000, 0]], float))
    assert r.manifest.faces[0].area == pytest.approx(expected, rel=1e-6)


def test_duplicated_plate_is_merged():
    doc = square_panel()
    doc["plates"].append({"id": 9, "corners": [1, 2, 3, 4], "thickness": 10})
    r = repaired_model(doc)
    clean = repaired_model(square_panel())
    assert len(r.manifest.faces) == len(clean.manifest.faces)
    merged = [f for f in r.report["fixes"] if f["kind"] == "merged_duplicate"]
    assert [f["entities"] for f in merged] == [["plate 9", "plate 1"]], r.report["fixes"]
    assert r.report["area"]["relative_error"] == pytest.approx(clean.report["area"]["relative_error"], abs=1e-9)
    assert r.report["area"]["duplicates_mm2"] == pytest.approx(2000 * 1000)


def test_same_input_gives_same_brep_bytes_and_order_does_not_matter(tmp_path, write_doc):
    doc = square_panel()
    repair_file(write_doc(doc, "a.json"), tmp_path / "a")
    repair_file(write_doc(doc, "b.json"), tmp_path / "b")
    shuffled = dict(doc, points=list(reversed(doc["points"])), plates=list(reversed(doc["plates"])))
    repair_file(write_doc(shuffled, "c.json"), tmp_path / "c")
    a = (tmp_path / "a" / "geometry.brep").read_bytes()
    assert a == (tmp_path / "b" / "geometry.brep").read_bytes()
    assert a == (tmp_path / "c" / "geometry.brep").read_bytes()
    assert (tmp_path / "a" / "geometry.step").read_bytes() == (tmp_path / "b" / "geometry.step").read_bytes()


def test_step_rereads_with_the_faces_the_manifest_lists(tmp_path, write_doc):
    """The STEP's faces are the BREP's, split where a face held inner edges or vertices
    (here the response point): as many as `manifest.step` lists, covering every BREP face."""
    repaired = repair_file(write_doc(square_panel()), tmp_path / "out")
    from OCP.STEPControl import STEPControl_Reader

    reader = STEPControl_Reader()
    reader.ReadFile(str(tmp_path / "out" / "geometry.step"))
    reader.TransferRoots()
    step = reader.OneShape()
    brep = read_brep(tmp_path / "out" / "geometry.brep")
    listed = repaired.manifest.step.faces
    assert shape_map(step, TopAbs_FACE).Extent() == len(listed) > shape_map(brep, TopAbs_FACE).Extent()
    assert {f.face for f in listed} == set(range(1, shape_map(brep, TopAbs_FACE).Extent() + 1))
    assert shape_map(step, TopAbs_EDGE).Extent() > shape_map(brep, TopAbs_EDGE).Extent()


def _edge_face_indices(shape):
    from shipcad.repair.fuse import ancestors

    faces = shape_map(shape, TopAbs_FACE)
    edges = shape_map(shape, TopAbs_EDGE)
    anc = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    out = {}
    for i in range(1, edges.Extent() + 1):
        e = edges.FindKey(i)
        out[i] = {faces.FindIndex(f) for f in anc.FindFromKey(e)} if anc.Contains(e) else set()
    return out


# --- our fixtures and their dirty twins --------------------------------------------------

FIXTURE_NAMES = ["deck_panel", "double_bottom", "warped_patch"]


@pytest.fixture(scope="module")
def repaired_fixtures(tmp_path_factory):
    out = {}
    for name in FIXTURE_NAMES:
        for suffix in ("", "_dirty"):
            path = FIXTURES / f"{name}{suffix}.json"
            model, _ = load(path)
            out[name + suffix] = (model, repair(model))
    return out


@pytest.mark.parametrize("name", FIXTURE_NAMES)
def test_fixture_repairs_valid_with_area_kept(repaired_fixtures, name):
    model, r = repaired_fixtures[name]
    assert r.report["valid"]
    assert abs(r.report["area"]["relative_error"]) < 1e-3
    rods_on_edges = {e.rod for e in r.manifest.edges if e.rod is not None}
    assert rods_on_edges == set(model.rods)


@pytest.mark.parametrize("name", FIXTURE_NAMES)
def test_dirty_twin_repairs_to_the_same_topology(repaired_fixtures, name):
    _, clean = repaired_fixtures[name]
    _, dirty = repaired_fixtures[name + "_dirty"]
    c, d = clean.report["counts"]["output"], dirty.report["counts"]["output"]
    assert (d["faces"], d["shared_edges"], d["free_edges"]) == (c["faces"], c["shared_edges"], c["free_edges"])
    assert dirty.report["fixes"]
    assert dirty.report["area"]["output_mm2"] == pytest.approx(clean.report["area"]["output_mm2"], rel=1e-3)


def test_warped_fixture_keeps_warped_plates_whole(repaired_fixtures):
    model, r = repaired_fixtures["warped_patch"]
    from shipcad.geom import corners_array, is_warped

    warped = {p.id for p in model.plates.values() if len(p.corners) == 4 and is_warped(corners_array(model, p))}
    assert warped
    warped_faces = [f for f in r.manifest.faces if f.role == "warped"]
    assert {f.sources[0].id for f in warped_faces} == warped


# --- the reference geometries (skip when ../shared/reference is absent) ---------------------

@pytest.mark.parametrize("name", ["G1", "G2", "W1"])
def test_reference_geometry_repairs_with_the_documented_area(name):
    model, _ = load(reference_file(name))
    r = repair(model)
    assert r.report["valid"]
    assert r.report["area"]["input_mm2"] / 1e6 == pytest.approx(REFERENCE_AREA_M2[name], abs=1e-3)
    assert r.report["area"]["output_mm2"] / 1e6 == pytest.approx(REFERENCE_AREA_M2[name], rel=1e-3)
    webs_with_openings = [p for p in model.plates.values() if p.kind == "web" and p.openings]
    for web in webs_with_openings:
        entry = r.report["webs"][str(web.id)]
        assert entry["resplit"] and entry["replaces_strips"]
    assert {e.rod for e in r.manifest.edges if e.rod is not None} == set(model.rods)
    response = [v for v in r.manifest.vertices if "response_point" in v.roles]
    assert len(response) == len(model.response_points)


def test_web_ending_on_a_shallower_web_lines_up_its_strips_with_it():
    doc = {
        "format": "shipcad", "version": 1,
        "points": [
            {"id": 1, "xyz": [0, 0, 0]}, {"id": 2, "xyz": [2000, 0, 0]}, {"id": 3, "xyz": [2000, 2000, 0]},
            {"id": 4, "xyz": [0, 2000, 0]},
            {"id": 11, "xyz": [0, 1000, -400]}, {"id": 12, "xyz": [2000, 1000, -400]},
            {"id": 13, "xyz": [2000, 1000, 0]}, {"id": 14, "xyz": [0, 1000, 0]},
            {"id": 21, "xyz": [1000, 0, -450]}, {"id": 22, "xyz": [1000, 1000, -450]},
            {"id": 23, "xyz": [1000, 1000, 0]}, {"id": 24, "xyz": [1000, 0, 0]},
        ],
        "plates": [
            {"id": 1, "corners": [1, 2, 3, 4]},
            {"id": 2, "corners": [11, 12, 13, 14], "kind": "web"},
            {"id": 3, "corners": [21, 22, 23, 24], "kind": "web"},
        ],
    }
    r = repaired_model(doc)
    webs = r.report["webs"]
    assert webs["3"]["aligned_with"] == [2]
    assert webs["3"]["ratios"] == pytest.approx([0.25] * 4)
    # the deeper web's end takes the shallower web's boundaries (100, 200, 300 mm below the deck)
    assert webs["3"]["ratios_at_end"] == pytest.approx([150 / 450, 100 / 450, 100 / 450, 100 / 450], abs=1e-6)
    assert webs["2"]["aligned_with"] == []
    # so no strip end of the shallower web is cut twice by the deeper one's boundaries
    heights = [e for e in r.manifest.edges if "web_height" in e.roles]
    assert all(e.length > 40 for e in heights)


def test_opening_across_a_plate_edge_is_cut_where_it_overlaps():
    doc = square_panel()
    doc["plates"][0]["openings"] = [{"x": 0, "y": 800, "r": 100}]  # half of it hangs off the deck
    model = from_data(doc)
    assert any("crosses the plate edge" in w for w in validate(model))
    r = repair(model)
    assert BRepCheck_Analyzer(r.shape).IsValid()
    half_circle = math.pi * 100 ** 2 / 2
    deck = 2000 * 1000 - half_circle
    web = 2000 * 400 - (200 * 120 + math.pi * 60 ** 2)
    assert r.report["area"]["output_mm2"] == pytest.approx(deck + web, rel=1e-4)
    assert abs(r.report["area"]["relative_error"]) < 1e-4


def test_the_outline_corners_of_all_faces_at_once_are_each_faces_own():
    """`describe.outline_corners` measures every face's turns in one pass: the corners
    (hence the etas and the meshing order) are those of one face at a time."""
    from OCP.BRepTools import BRepTools_WireExplorer

    from shipcad.repair.describe import outline_corners

    model, _ = load(FIXTURES / "deck_panel.json")
    shape = repair(model).shape
    faces = shape_map(shape, TopAbs_FACE)
    faces = [faces.FindKey(i) for i in range(1, faces.Extent() + 1)]
    got = outline_corners(faces)
    assert len(got) == len(faces)
    four_cornered = 0
    for face, corners in zip(faces, got):
        explorer = BRepTools_WireExplorer(BRepTools.OuterWire_s(TopoDS.Face_s(face)))
        pts = []
        while explorer.More():
            p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(explorer.CurrentVertex()))
            pts.append([p.X(), p.Y(), p.Z()])
            explorer.Next()
        p = np.array(pts)
        d_in, d_out = p - np.roll(p, 1, axis=0), np.roll(p, -1, axis=0) - p
        n_in, n_out = np.linalg.norm(d_in, axis=1), np.linalg.norm(d_out, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cosine = np.einsum("ij,ij->i", d_in, d_out) / (n_in * n_out)
        expected = p[(n_in > 0) & (n_out > 0) & (cosine < math.cos(math.radians(5)))]
        assert corners is not None and np.array_equal(corners, expected)
        four_cornered += len(corners) == 4
    assert four_cornered > len(faces) / 2  # most faces of a deck panel are four-cornered
