"""Entities given twice (issue 7, item 1): merged into the smaller id, reported, meshed.

Each test builds the structure with and without the duplicate, runs the stage and
compares what came out.
"""
import copy
import json

import pytest

from conftest import legacy_panel as conftest_legacy_panel
from conftest import reference_file, square_panel
from shipcad.cli import main
from shipcad.readers import from_data, read
from shipcad.repair import repair
from shipcad.repair.duplicates import find_duplicates
from shipcad.validate import validate


def repaired(doc):
    model = from_data(doc)
    validate(model)
    return repair(model)


def merged(report) -> list[list[str]]:
    return [f["entities"] for f in report["fixes"] if f["kind"] == "merged_duplicate"]


def counts(report) -> tuple:
    out = report["counts"]["output"]
    return out["faces"], out["edges"], out["vertices"], out["shared_edges"], out["free_edges"]


def renumbered_copy(doc, point_ids, first_new_id=100) -> dict[int, int]:
    """New points at the coordinates of `point_ids` (old id -> new id), added to `doc`."""
    xyz = {p["id"]: p["xyz"] for p in doc["points"]}
    new = {}
    for k, pid in enumerate(point_ids):
        new[pid] = first_new_id + k
        doc["points"].append({"id": first_new_id + k, "xyz": list(xyz[pid])})
    return new


def legacy_panel() -> dict:
    """A 2000 x 1000 legacy deck with a 400 mm web in 4 strips, no frame (conftest)."""
    return conftest_legacy_panel(frame=False, distances=[100])


def with_web_twice(doc: dict, reverse: bool = False) -> dict:
    """The legacy panel's web listed again (strips 11-14, in Surfaces and WebSurfaces) on
    points 104-113 at the same coordinates, as a real file did."""
    doc = copy.deepcopy(doc)
    for pid in range(4, 14):
        doc["Points"][str(100 + pid)] = list(doc["Points"][str(pid)])
    for k in range(1, 5):
        corners = [100 + c for c in doc["WebSurfaces"][str(k)]]
        corners = corners[::-1] if reverse else corners
        doc["Surfaces"][str(10 + k)] = corners
        doc["WebSurfaces"][str(10 + k)] = list(corners)
    return doc


def run_cli(tmp_path, doc, name):
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / name
    code = main(["run", str(path), "-o", str(out), "-q"])
    return code, out


# --- legacy: a whole web given twice ---------------------------------------------------------

def test_a_legacy_web_given_twice_is_merged_reported_and_meshed_like_the_original(tmp_path, capsys):
    code_clean, clean = run_cli(tmp_path, legacy_panel(), "clean")
    code, twice = run_cli(tmp_path, with_web_twice(legacy_panel()), "twice")
    assert (code_clean, code) == (0, 0), capsys.readouterr().err
    report = json.loads((twice / "repair-report.json").read_text())
    assert merged(report) == [[f"WebSurfaces {10 + k}", f"WebSurfaces {k}"] for k in range(1, 5)]
    text = next(f["detail"] for f in report["fixes"] if f["kind"] == "merged_duplicate")
    assert text == "WebSurfaces 11 duplicates WebSurfaces 1 (same corners at the same coordinates): merged into WebSurfaces 1"
    clean_report = json.loads((clean / "repair-report.json").read_text())
    assert counts(report) == counts(clean_report)
    mesh, clean_mesh = (json.loads((f / "report.json").read_text())["counts"] for f in (twice, clean))
    assert mesh == clean_mesh
    assert (twice / "mesh.msh").read_bytes() == (clean / "mesh.msh").read_bytes()


def test_a_legacy_web_given_twice_in_reverse_corner_order_is_merged():
    model = from_data(with_web_twice(legacy_panel(), reverse=True))
    assert [d.text() for d in model.duplicates][0] == (
        "WebSurfaces 11 duplicates WebSurfaces 1 (same corners at the same coordinates, in reverse order): "
        "merged into WebSurfaces 1")
    assert model.plates == from_data(legacy_panel()).plates


def test_a_legacy_web_with_holes_and_a_plate_given_twice_are_merged():
    doc = with_web_twice(legacy_panel())
    doc["SurfacesWithHoles"] = {"5": {"id": 5, "thickness": 8.0, "noneWebFlange": "Web", "nodesId": [4, 9, 13, 8],
                                      "holes": [{"x": 1000.0, "y": 200.0, "phi": 0.0, "a": 200.0, "b": 0.0, "r": 60.0}]}}
    clean_doc = copy.deepcopy(legacy_panel())
    clean_doc["SurfacesWithHoles"] = copy.deepcopy(doc["SurfacesWithHoles"])
    doc["SurfacesWithHoles"]["15"] = dict(copy.deepcopy(doc["SurfacesWithHoles"]["5"]), id=15, nodesId=[104, 109, 113, 108])
    doc["Surfaces"]["20"] = [2, 3, 0, 1]
    model = from_data(doc)
    assert not any("no strips cover" in note for note in model.notes), model.notes
    r = repair(model)
    assert merged(r.report) == [[f"WebSurfaces {10 + k}", f"WebSurfaces {k}"] for k in range(1, 5)] + [
        ["Surfaces 20", "Surfaces 0"], ["SurfacesWithHoles 15", "SurfacesWithHoles 5"]]
    clean = repair(from_data(clean_doc))
    assert counts(r.report) == counts(clean.report)
    assert r.report["area"]["output_mm2"] == pytest.approx(clean.report["area"]["output_mm2"], rel=1e-9)


def test_reference_G1_with_one_web_given_twice_repairs_like_G1(tmp_path):
    data = json.loads(reference_file("G1").read_text())
    strips = sorted(map(int, data["WebSurfaces"]))[:4]
    new_point = max(map(int, data["Points"])) + 1
    new_strip = max(map(int, data["Surfaces"])) + 1
    renumbered = {}
    for k, sid in enumerate(strips):
        corners = []
        for c in data["WebSurfaces"][str(sid)]:
            if c not in renumbered:
                renumbered[c] = new_point + len(renumbered)
                data["Points"][str(renumbered[c])] = list(data["Points"][str(c)])
            corners.append(renumbered[c])
        data["Surfaces"][str(new_strip + k)] = corners
        data["WebSurfaces"][str(new_strip + k)] = list(corners)
    path = tmp_path / "G1-twice.json"
    path.write_text(json.dumps(data))
    original = repair(read(reference_file("G1")))
    twice = repair(read(path))
    assert merged(twice.report) == [[f"WebSurfaces {new_strip + k}", f"WebSurfaces {s}"] for k, s in enumerate(strips)]
    assert counts(twice.report) == counts(original.report)
    assert twice.report["area"]["relative_error"] == pytest.approx(original.report["area"]["relative_error"])


# --- native: every kind of entity --------------------------------------------------------------

def test_a_plate_given_twice_on_renumbered_points_is_merged_and_meshed_like_the_original(tmp_path, capsys):
    doc = square_panel()
    new = renumbered_copy(doc, [1, 2, 3, 4])
    doc["plates"].append({"id": 40, "corners": [new[c] for c in (1, 2, 3, 4)], "thickness": 10})
    code_clean, clean = run_cli(tmp_path, square_panel(), "clean")
    code, twice = run_cli(tmp_path, doc, "twice")
    # the panel's web has an opening, whose neighbourhood can flag the web rule (exit 3);
    # the point here is that both runs end alike
    assert code_clean == code and code in (0, 3), capsys.readouterr().err
    report = json.loads((twice / "repair-report.json").read_text())
    assert merged(report) == [["plate 40", "plate 1"]]
    assert ("plate 40 duplicates plate 1 (same corners at the same coordinates): merged into plate 1"
            in [f["detail"] for f in report["fixes"]])
    assert counts(report) == counts(json.loads((clean / "repair-report.json").read_text()))
    mesh, clean_mesh = (json.loads((f / "report.json").read_text())["counts"] for f in (twice, clean))
    assert mesh == clean_mesh


def test_a_reversed_corner_loop_is_the_same_plate():
    doc = square_panel()
    doc["plates"].append({"id": 7, "corners": [4, 3, 2, 1], "thickness": 12})
    r = repaired(doc)
    assert merged(r.report) == [["plate 7", "plate 1"]]
    detail = next(f["detail"] for f in r.report["fixes"] if f["kind"] == "merged_duplicate")
    assert "in reverse order" in detail and "thickness 10 mm kept, 12 mm dropped" in detail
    assert counts(r.report) == counts(repaired(square_panel()).report)


def test_a_web_with_its_opening_given_twice_on_renumbered_points_is_merged():
    doc = square_panel()
    new = renumbered_copy(doc, [5, 6, 7, 8])
    web = next(p for p in doc["plates"] if p["id"] == 2)
    doc["plates"].append(dict(copy.deepcopy(web), id=30, corners=[new[c] for c in web["corners"]]))
    r = repaired(doc)
    assert merged(r.report) == [["plate 30", "plate 2"]]
    assert counts(r.report) == counts(repaired(square_panel()).report)


def test_the_same_outline_with_other_openings_is_not_a_duplicate():
    doc = square_panel()
    web = next(p for p in doc["plates"] if p["id"] == 2)
    doc["plates"].append({"id": 30, "corners": list(web["corners"]), "kind": "web", "thickness": 8})
    assert find_duplicates(from_data(doc)) == []


def test_a_rod_given_twice_on_renumbered_points_the_other_way_round_is_merged():
    doc = square_panel()
    new = renumbered_copy(doc, [9, 10])
    doc["rods"].append({"id": 5, "points": [new[10], new[9]]})
    r = repaired(doc)
    assert merged(r.report) == [["rod 5", "rod 1"]]
    assert "the other way round" in next(f["detail"] for f in r.report["fixes"] if f["kind"] == "merged_duplicate")
    assert counts(r.report) == counts(repaired(square_panel()).report)
    assert {e.rod for e in r.manifest.edges if e.rod is not None} == {1}


def test_an_imprint_line_given_twice_is_merged():
    def with_line(doc):
        doc["points"] += [{"id": 11, "xyz": [1500, 0, 0]}, {"id": 12, "xyz": [1500, 1000, 0]}]
        doc["lines"] = [{"id": 3, "points": [11, 12]}]
        return doc

    doc = with_line(square_panel())
    doc["lines"].append({"id": 1, "points": [12, 11]})
    r = repaired(doc)
    assert merged(r.report) == [["line 3", "line 1"]]  # the smaller id survives, whichever came first
    assert counts(r.report) == counts(repaired(with_line(square_panel())).report)


def test_a_response_point_given_twice_is_merged():
    doc = square_panel()
    doc["response_points"].append({"id": 2, "xyz": [500, 800.5, 0]})
    r = repaired(doc)
    assert merged(r.report) == [["response point 2", "response point 1"]]
    assert "within 0.5 mm" in next(f["detail"] for f in r.report["fixes"] if f["kind"] == "merged_duplicate")
    assert counts(r.report) == counts(repaired(square_panel()).report)
    assert len(r.manifest.vertices) == len(repaired(square_panel()).manifest.vertices)


def test_an_opening_given_twice_is_merged_not_refused_as_an_overlap():
    doc = square_panel()
    web = next(p for p in doc["plates"] if p["id"] == 2)
    web["openings"].append(dict(web["openings"][0], phi=180))
    model = from_data(doc)
    validate(model)  # does not raise "openings 1 and 2 overlap"
    r = repair(model)
    assert merged(r.report) == [["plate 2 opening 2", "plate 2 opening 1"]]
    clean = repaired(square_panel())
    assert counts(r.report) == counts(clean.report)
    assert r.report["area"]["output_mm2"] == pytest.approx(clean.report["area"]["output_mm2"], rel=1e-9)


def test_input_order_does_not_change_which_duplicate_survives(tmp_path):
    from shipcad.api import repair_file

    doc = square_panel()
    new = renumbered_copy(doc, [1, 2, 3, 4], first_new_id=50)
    doc["plates"].insert(0, {"id": 9, "corners": [new[c] for c in (3, 4, 1, 2)], "thickness": 10})
    reordered = dict(doc, points=doc["points"][::-1], plates=doc["plates"][::-1])
    for name, d in (("a", doc), ("b", reordered)):
        (tmp_path / f"{name}.json").write_text(json.dumps(d))
        r = repair_file(tmp_path / f"{name}.json", tmp_path / name)
        assert merged(r.report) == [["plate 9", "plate 1"]]
    assert (tmp_path / "a" / "geometry.brep").read_bytes() == (tmp_path / "b" / "geometry.brep").read_bytes()
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()
