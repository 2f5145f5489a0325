"""No sliver edges from the repair, and one fuse: the near misses that made them are
built here in small structures (after W1's), repaired, and the BREP checked."""
import numpy as np
import pytest
from OCP.BRepCheck import BRepCheck_Analyzer

from conftest import reference_file
from shipcad.api import load
from shipcad.readers import from_data
from shipcad.repair import repair
from shipcad.repair.fuse import general_fuse
from shipcad.repair.pipeline import build_pieces
from shipcad.repair.snap import edge_crossings
from shipcad.validate import validate


def _doc(points: dict, plates: list, name: str) -> dict:
    return {"format": "shipcad", "version": 1, "name": name,
            "points": [{"id": i, "xyz": list(xyz)} for i, xyz in points.items()],
            "plates": plates, "mesh": {"target_size": 100}, "tolerance": 2.0}


def flange_end_under_slanted_plate(warped: bool = False) -> dict:
    """W1 around x = 4000: a web whose bottom rises 28 mm over its length, with a 75 mm
    flange strip, and a plate running diagonally from another web's end to this web's
    end, its bottom edge passing 0.3 mm under the flange's end corner region. With
    `warped`, the diagonal plate is warped (W1's plate 15 at x = 3000: 0.6 mm)."""
    points = {
        1: (4000, 2160, 8400), 2: (4000, 3926, 8400), 3: (4000, 3926, 8113), 4: (4000, 2160, 8085),
        5: (3925, 2160, 8085), 6: (3925, 3926, 8113),
        7: (3000, 3472, 8400), 8: (3000, 3472, 8102),
    }
    plates = [
        {"id": 1, "corners": [1, 2, 3, 4], "kind": "web", "thickness": 8},
        {"id": 2, "corners": [5, 6, 3, 4], "kind": "flange", "thickness": 10},
        {"id": 3, "corners": [2, 7, 8, 3], "thickness": 8},
    ]
    if warped:
        points = {
            1: (3000, 2160, 8400), 2: (3000, 3472, 8400), 3: (3000, 3472, 8102), 4: (3000, 2160, 8085),
            5: (2925, 2160, 8085), 6: (2925, 3472, 8102),
            7: (2234, 2510, 8400), 8: (1695, 2510, 8100),
        }
        plates[2] = {"id": 3, "corners": [2, 7, 8, 3], "thickness": 8}
    return _doc(points, plates, "flange_end")


def tapered_web_with_hole() -> dict:
    """W1's webs: the bottom drops from 8139 to 8085 mm along the web, a 100 mm hole
    150 mm below the deck; the web's middle split line crosses the hole through its
    centre, 0.03 mm from where a vertex on the hole's horizontal axis would be."""
    points = {1: (6500, 2160, 8400), 2: (6500, 4889, 8400), 3: (6500, 4889, 8139), 4: (6500, 2160, 8085),
              5: (5500, 2160, 8400), 6: (5500, 4889, 8400)}
    plates = [
        {"id": 1, "corners": [1, 2, 3, 4], "kind": "web", "thickness": 8,
         "openings": [{"x": 900, "y": 150, "r": 50}]},
        {"id": 2, "corners": [5, 6, 2, 1], "thickness": 10},
    ]
    return _doc(points, plates, "tapered_web")


def repaired(doc):
    model = from_data(doc)
    validate(model)
    return repair(model)


def test_hole_in_a_tapered_web_leaves_no_edge_below_the_tolerance():
    r = repaired(tapered_web_with_hole())
    assert r.report["short_edges"]["count"] == 0, r.report["short_edges"]["edges"]
    opening_edges = [e for e in r.manifest.edges if "opening" in e.roles]
    assert min(e.length for e in opening_edges) > 10 * r.report["tolerance"]
    strips = {f.web.strip for f in r.manifest.faces if f.role == "web_strip"}
    assert strips == {1, 2, 3, 4}


def test_a_plate_edge_passing_under_a_flange_end_gets_the_crossing_as_a_vertex_and_one_fuse():
    doc = flange_end_under_slanted_plate()
    model = from_data(doc)
    vertices, fixes = edge_crossings(model)
    assert [(v.plate, v.crossing) for v in vertices[3]] == [(3, 2)]
    assert 0.2 < vertices[3][0].distance < 0.4
    # the case is real: without the vertex the 2 mm fuse gives an invalid face
    pieces, *_ = build_pieces(model)
    assert not BRepCheck_Analyzer(general_fuse(pieces, model.tolerance).result).IsValid()

    r = repaired(doc)
    assert r.report["fuse"] == {"runs": 1, "raised_edges": []}
    assert r.report["fuzzy_value"] == 2.0 and r.report["valid"]
    assert BRepCheck_Analyzer(r.shape).IsValid()
    assert r.report["short_edges"]["count"] == 0
    assert any(f["kind"] == "vertex_on_crossing" for f in r.report["fixes"])
    # the flange is cut where the plate's edge crosses it: a triangle at its end
    flange_faces = sorted(f.area for f in r.manifest.faces if any(s.id == 2 for s in f.sources))
    assert len(flange_faces) == 2 and flange_faces[0] == pytest.approx(0.5 * 75 * 34.05, rel=0.01)


def test_a_warped_plate_over_a_flange_end_is_fused_once_with_the_edge_tolerance_raised():
    doc = flange_end_under_slanted_plate(warped=True)
    model = from_data(doc)
    pieces, *_ = build_pieces(model)
    assert not BRepCheck_Analyzer(general_fuse(pieces, model.tolerance).result).IsValid()

    r = repaired(doc)
    assert r.report["fuse"]["runs"] == 1 and r.report["fuzzy_value"] == 2.0
    raised = r.report["fuse"]["raised_edges"]
    assert len(raised) == 1 and 0.5 < raised[0]["raised_to_mm"] <= 2.0
    assert BRepCheck_Analyzer(r.shape).IsValid()
    assert r.report["short_edges"]["count"] == 0
    assert not any("gave an invalid face" in w for w in r.report["warnings"])


def test_crossing_vertices_do_not_depend_on_the_order_of_the_plates():
    doc = flange_end_under_slanted_plate()
    backwards = dict(doc, plates=list(reversed(doc["plates"])), points=list(reversed(doc["points"])))
    a, b = repaired(doc), repaired(backwards)
    assert a.report["fixes"] == b.report["fixes"]
    assert [(f.area, f.centroid) for f in a.manifest.faces] == [(f.area, f.centroid) for f in b.manifest.faces]


def test_W1_is_fused_once_at_the_tolerance_with_no_edge_below_it():
    model, _ = load(reference_file("W1"))
    r = repair(model)
    assert r.report["fuse"]["runs"] == 1
    assert r.report["fuzzy_value"] == model.tolerance
    assert r.report["short_edges"]["count"] == 0, r.report["short_edges"]["edges"][:3]
    assert abs(r.report["area"]["relative_error"]) < 1e-3


def test_validate_predicts_the_crossing_vertices_on_W1():
    from shipcad.validate import is_predicted_fix

    model, warnings = load(reference_file("W1"))
    report = repair(model).report
    crossings = sorted(f["entities"][0] for f in report["fixes"] if f["kind"] == "vertex_on_crossing")
    assert crossings == ["Surfaces 4", "Surfaces 6", "Surfaces 8"]
    predicted = sorted(w.split(":")[0] for w in warnings if is_predicted_fix(w) and "crosses its plane" in w)
    assert predicted == crossings


def flange_through_sloping_roof(shared_corner: bool = False) -> dict:
    """W1 at x = 5500: a 30 mm strip standing under a roof that rises 0.32 mm per mm;
    its top edge meets the roof at x = 5500 and stands 9.6 mm above it at x = 5470.
    With `shared_corner`, a second strip uses the overshooting corner."""
    points = {1: (4500, 3500, 8730), 2: (5500, 3500, 9050), 3: (5500, 3900, 9050), 4: (4500, 3900, 8730),
              5: (5470, 3713, 9050), 6: (5470, 3713, 8400), 7: (5500, 3713, 8400), 8: (5500, 3713, 9050),
              9: (5470, 3813, 9050), 10: (5470, 3813, 8400)}
    plates = [{"id": 1, "corners": [1, 2, 3, 4], "thickness": 10},
              {"id": 2, "corners": [5, 6, 7, 8], "kind": "flange", "thickness": 10}]
    if shared_corner:
        plates.append({"id": 3, "corners": [5, 9, 10, 6], "thickness": 10})
    return _doc(points, plates, "overshoot")


def test_a_strip_poking_through_a_plate_is_trimmed_onto_it_and_leaves_no_flap():
    before = from_data(flange_through_sloping_roof())
    r = repaired(flange_through_sloping_roof())
    trims = [f for f in r.report["fixes"] if f["kind"] == "trimmed_overshoot"]
    assert [(f["entities"], f["distance"]) for f in trims] == [(["point 5", "plate 1"], pytest.approx(9.6))]
    assert r.model.points[5].xyz == pytest.approx((5470, 3713, 9040.4))
    strip_faces = [f for f in r.manifest.faces if any(s.id == 2 for s in f.sources)]
    assert len(strip_faces) == 1  # no 30 x 9.6 mm triangle above the roof
    assert strip_faces[0].area == pytest.approx(30 * 650 - 0.5 * 30 * 9.6, rel=1e-6)
    assert r.report["short_edges"]["count"] == 0 and r.report["fuse"]["runs"] == 1
    assert before.points[5].xyz == (5470, 3713, 9050)


def test_a_corner_another_plate_uses_is_not_trimmed():
    r = repaired(flange_through_sloping_roof(shared_corner=True))
    assert not [f for f in r.report["fixes"] if f["kind"] == "trimmed_overshoot"]
    assert r.model.points[5].xyz == (5470, 3713, 9050)


def test_validate_predicts_the_trimmed_corner_on_W1():
    from shipcad.validate import is_predicted_fix

    model, warnings = load(reference_file("W1"))
    report = repair(model).report
    trims = [f["entities"] for f in report["fixes"] if f["kind"] == "trimmed_overshoot"]
    assert trims == [["Points 90", "Surfaces 29"]]
    assert [w.split(":")[0] for w in warnings if is_predicted_fix(w) and "through" in w] == ["Points 90"]


def test_edges_meeting_at_a_few_degrees_on_one_face_are_reported_as_a_sharp_corner():
    """W1's roof triangle 28, whose edge runs 6.45 degrees off the top edge of the flange
    strip 54 it lies on: a real feature, listed with its plates and place."""
    points = {1: (5500, 3713, 9050), 2: (6500, 3600, 9056), 3: (5500, 3913, 9050),
              4: (5500, 3713, 8400), 5: (5530, 3713, 8400), 6: (5530, 3713, 9050)}
    plates = [{"id": 28, "corners": [1, 2, 3], "thickness": 10},
              {"id": 54, "corners": [1, 4, 5, 6], "kind": "flange", "thickness": 10}]
    doc = _doc(points, plates, "sharp")
    doc["mesh"] = {"target_size": 20}  # 3.4 mm is beyond 0.15 x 20: the repair leaves it
    r = repaired(doc)
    corners = r.report["sharp_corners"]["corners"]
    assert r.report["sharp_corners"]["count"] == len(corners) >= 1
    sharpest = corners[0]
    assert sharpest["angle_deg"] == pytest.approx(6.45, abs=0.05)
    assert sharpest["xyz"] == pytest.approx([5500, 3713, 9050])
    assert sharpest["face_sources"] == ["plate 28"] and "plate 54" in sharpest["edge_sources"]
    assert any("sharp corner" in w for w in r.report["warnings"])


def test_a_plain_panel_has_no_sharp_corner():
    from conftest import square_panel

    r = repaired(square_panel())
    assert r.report["sharp_corners"] == {"limit_deg": 10.0, "count": 0, "corners": []}


@pytest.mark.parametrize("name", ["warped_patch", "warped_patch_dirty"])
def test_the_warped_patch_meshes_with_no_element_below_10_degrees_or_above_aspect_10(repaired, name):
    """Its webs' holes left edges of 0.03 mm beside the middle split line, and a triangle
    of 0.5 degrees and aspect ratio 107 (before the holes' vertices moved off that line)."""
    import json

    from metrics import worst_elements
    from mesher.run import mesh_folder

    folder = repaired(name)
    report = json.loads((folder / "repair-report.json").read_text())
    assert report["short_edges"]["count"] == 0 and report["fuse"]["runs"] == 1
    mesh = mesh_folder(folder).mesh
    worst = worst_elements(mesh.nodes, mesh.quads, mesh.trias, 1)
    assert worst["by_angle"][0]["min_angle_deg"] >= 10
    assert worst["by_aspect"][0]["aspect_ratio"] <= 10


def test_a_plate_edge_leaving_a_corner_at_a_few_degrees_goes_into_the_outline():
    """The same roof and flange: the flange's far top corner, 3.4 mm inside the roof,
    becomes a vertex of the roof's outline, and no corner below 10 degrees is left."""
    points = {1: (5500, 3713, 9050), 2: (6500, 3600, 9056), 3: (5500, 3913, 9050),
              4: (5500, 3713, 8400), 5: (5530, 3713, 8400), 6: (5530, 3713, 9050)}
    plates = [{"id": 28, "corners": [1, 2, 3], "thickness": 10},
              {"id": 54, "corners": [1, 4, 5, 6], "kind": "flange", "thickness": 10}]
    r = repaired(_doc(points, plates, "sharp"))
    fixes = [f for f in r.report["fixes"] if f["kind"] == "vertex_at_sharp_corner"]
    assert [(f["entities"], round(f["distance"], 1)) for f in fixes] == [(["plate 28", "point 6"], 3.4)]
    assert r.report["sharp_corners"]["count"] == 0
    assert r.report["fuse"]["runs"] == 1 and r.report["short_edges"]["count"] == 0
    roof = [f for f in r.manifest.faces if any(s.id == 28 for s in f.sources)]
    triangle = 0.5 * abs(np.cross(np.subtract(points[2], points[1]), np.subtract(points[3], points[1]))[2])
    # the roof's edge now runs from the flange's corner straight to its far corner
    assert sum(f.area for f in roof) == pytest.approx(triangle - 0.5 * 30 * 113, rel=1e-4)


def test_validate_predicts_every_fix_the_repair_makes_on_W1():
    from shipcad.validate import is_predicted_fix

    model, warnings = load(reference_file("W1"))
    report = repair(model).report
    kinds = {f["kind"] for f in report["fixes"]}
    assert {"trimmed_overshoot", "vertex_on_crossing", "vertex_at_sharp_corner"} <= kinds
    assert sorted(w.split(":")[0] for w in warnings if is_predicted_fix(w)) == \
        sorted(f["entities"][0] for f in report["fixes"])


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom_dirty", "warped_patch"])
@pytest.mark.parametrize("limit", [45.0, 90.5, 120.0])
def test_sharp_corners_found_through_the_chords_are_those_the_tangents_give(name, limit, monkeypatch):
    """The chords of straight edges only tell which pairs are far from the limit; the
    angles reported, and which pairs are, come from the curves' tangents: the same list
    as with every direction taken from the tangents (limits through the fixtures' right
    angles, so that pairs sit on both sides of them and on them)."""
    from conftest import FIXTURES
    from shipcad.repair import short_edges

    model, _ = load(FIXTURES / f"{name}.json")
    r = repair(model)
    walked = short_edges.FaceEdges(r.shape)
    through_chords = short_edges.sharp_corners(r.shape, r.manifest, limit, walked)
    monkeypatch.setattr(short_edges, "_rough_ends",
                        lambda edges, vertices, manifest, exact: {i: exact(edges.FindKey(i))
                                                                  for i in range(1, edges.Extent() + 1)})
    assert through_chords == short_edges.sharp_corners(r.shape, r.manifest, limit, walked)
    if limit > 90:
        assert through_chords, "right angles are below the limit"
