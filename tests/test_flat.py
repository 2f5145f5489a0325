"""Snapping keeps flat plates flat: W1's half-flanges end 1 mm below the corner of the
wall they meet and 1.9 mm short of it; merged and landed straight, they came out
warped by up to 1 mm, the web's cuts skipped them and their faces kept a 1 mm edge
tolerance. Built here in small structures after W1's, snapped, repaired, checked."""
import numpy as np
import pytest
from OCP.BRep import BRep_Tool
from OCP.TopAbs import TopAbs_EDGE, TopAbs_VERTEX
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS

from conftest import reference_file
from shipcad.api import load
from shipcad.geom import is_warped
from shipcad.readers import from_data
from shipcad.repair import repair
from shipcad.repair.duplicates import merge_duplicates
from shipcad.repair.planes import nearest_on_planes
from shipcad.repair.snap import edge_crossings, snap
from shipcad.validate import validate


def _doc(points: dict, plates: list, name: str) -> dict:
    return {"format": "shipcad", "version": 1, "name": name,
            "points": [{"id": i, "xyz": list(xyz)} for i, xyz in points.items()],
            "plates": plates, "mesh": {"target_size": 100}, "tolerance": 2.0}


def flanges_under_a_wall(flange_corner: int = 64, wall_corner: int = 8) -> dict:
    """W1 at x = 5500: a vertical wall running slantwise in plan (y 4841 -> 4889 over
    1000 mm), its bottom corner at z 8140; a web under it whose sloping bottom carries
    two 40 mm half-flanges, their top corners at z 8139 (1 mm below the wall's corner)
    and the far one 1.9 mm short of the wall."""
    points = {
        1: (6500, 4889, 8400), 2: (5500, 4841, 8400), wall_corner: (5500, 4841, 8140), 5: (6500, 4889, 8139),
        20: (5500, 2160, 8400), flange_corner: (5500, 4841, 8139), 65: (5500, 2160, 8085),
        66: (5540, 4841, 8139), 67: (5540, 2160, 8085), 68: (5460, 2160, 8085), 69: (5460, 4841, 8139),
    }
    plates = [
        {"id": 3, "corners": [1, 2, wall_corner, 5], "thickness": 8},
        {"id": 39, "corners": [20, 2, flange_corner, 65], "kind": "web", "thickness": 8},
        {"id": 40, "corners": [65, flange_corner, 66, 67], "thickness": 10},
        {"id": 41, "corners": [68, 69, flange_corner, 65], "thickness": 10},
    ]
    return _doc(points, plates, "flanges_under_a_wall")


def wall_over_a_flange_end() -> dict:
    """W1 at x = 4500: a vertical wall running diagonally in plan over the end of a
    75 mm flange strip, its bottom edge 2.1 mm under the flange's far edge there."""
    points = {11: (4500, 4432, 8400), 13: (4000, 3926, 8400), 15: (4000, 3926, 8113), 12: (4500, 4432, 8139),
              74: (4425, 2160, 8085), 75: (4425, 4432, 8139), 71: (4500, 2160, 8085)}
    plates = [{"id": 6, "corners": [11, 13, 15, 12], "thickness": 8},
              {"id": 44, "corners": [74, 75, 12, 71], "thickness": 10}]
    return _doc(points, plates, "wall_over_a_flange_end")


def _snapped(doc):
    model = from_data(doc)
    validate(model)
    return snap(merge_duplicates(model)[0])


def _corners(model, plate):
    return np.array([model.points[c].xyz for c in model.plates[plate].corners], dtype=float)


def _largest_tolerance(shape) -> float:
    worst = 0.0
    for kind, tolerance, cast in ((TopAbs_EDGE, BRep_Tool.Tolerance_s, TopoDS.Edge_s),
                                  (TopAbs_VERTEX, BRep_Tool.Tolerance_s, TopoDS.Vertex_s)):
        explorer = TopExp_Explorer(shape, kind)
        while explorer.More():
            worst = max(worst, tolerance(cast(explorer.Current())))
            explorer.Next()
    return worst


def test_merging_the_flanges_corner_with_the_walls_keeps_every_plate_flat():
    model, fixes = _snapped(flanges_under_a_wall())
    for plate in (3, 39, 40, 41):
        assert not is_warped(_corners(model, plate)), plate
    # the wall is vertical, so at the flanges' corner it stays flat too; at the wall's
    # corner (the lowest id's place) the flanges would warp by 1 mm
    assert model.points[8].xyz == (5500, 4841, 8139)
    merged = [f for f in fixes if f.kind == "merged_point"]
    assert [f.entities for f in merged] == [("point 64", "point 8")]
    assert "point 8 moved 1.000 mm" in merged[0].detail and "plate 40" in merged[0].detail


def test_a_corner_landing_on_the_wall_moves_along_its_flange():
    model, fixes = _snapped(flanges_under_a_wall())
    assert any(f.kind == "snapped_to_plate" and f.entities == ("point 66", "plate 3") for f in fixes)
    wall = _corners(model, 3)
    normal = np.cross(wall[1] - wall[0], wall[3] - wall[0])
    normal /= np.linalg.norm(normal)
    corner = np.array(model.points[66].xyz)
    assert abs((corner - wall[0]) @ normal) < 1e-6  # on the wall
    assert np.linalg.norm(corner - (5540, 4841, 8139)) < 2.0  # within the tolerance of where it was
    assert not is_warped(_corners(model, 40))  # and on its flange's plane


def test_the_merged_place_does_not_depend_on_which_point_has_the_lower_id():
    swapped, _ = _snapped(flanges_under_a_wall(flange_corner=8, wall_corner=64))
    model, _ = _snapped(flanges_under_a_wall())
    assert swapped.points[8].xyz == model.points[8].xyz == (5500, 4841, 8139)
    assert sorted(tuple(np.round(p.xyz, 9)) for p in swapped.points.values()) == \
        sorted(tuple(np.round(p.xyz, 9)) for p in model.points.values())


def test_points_merged_in_a_plane_keep_the_lowest_ids_place():
    """Where the lowest id's place already keeps the plates flat, nothing else moves."""
    points = {1: (0, 0, 0), 2: (1000, 0, 0), 3: (1000, 1000, 0), 4: (0, 1000, 0), 5: (1000.6, 1000.8, 0),
              6: (2000, 1000, 0), 7: (2000, 0, 0)}
    doc = _doc(points, [{"id": 1, "corners": [1, 2, 3, 4], "thickness": 8},
                        {"id": 2, "corners": [2, 7, 6, 5], "thickness": 8}], "two_panels")
    model, fixes = _snapped(doc)
    assert model.points[3].xyz == (1000, 1000, 0) and 5 not in model.points
    assert [(f.kind, f.entities, f.detail) for f in fixes] == [("merged_point", ("point 5", "point 3"), "")]


def test_planes_that_do_not_meet_give_no_point():
    x = np.zeros(3)
    planes = [(np.array([0.0, 0.0, 1.0]), 1.0), (np.array([0.0, 0.0, 1.0]), 2.0)]
    assert nearest_on_planes(x, planes) is None
    on_both = nearest_on_planes(x, [(np.array([0.0, 0.0, 1.0]), 1.0), (np.array([1.0, 0.0, 0.0]), 0.5)])
    assert np.allclose(on_both, (0.5, 0, 1))


def test_the_repaired_flanges_are_planar_faces_with_no_tolerance_left_by_the_snap():
    r = repair(from_data(flanges_under_a_wall()))
    assert r.report["valid"]
    roles = {s.id: f.role for f in r.manifest.faces for s in f.sources if s.kind == "plate"}
    assert roles[40] != "warped" and roles[41] != "warped"
    # the wall's bottom edge is level and the flanges slope: their corner on the wall
    # is 0.04 mm above that edge (it was the 1 mm the snap moved their corner)
    assert _largest_tolerance(r.shape) < 0.1


def test_a_wall_edge_just_beyond_the_tolerance_under_a_flange_gets_the_crossing_as_a_vertex():
    model = from_data(wall_over_a_flange_end())
    vertices, fixes = edge_crossings(model)
    assert [(v.plate, v.crossing) for v in vertices[6]] == [(6, 44)]
    assert 2.0 < vertices[6][0].distance < 2.2
    assert np.allclose(vertices[6][0].xyz, (4425, 4356.1, 8137.196), atol=0.01)
    r = repair(model)
    assert r.report["valid"] and r.report["fuse"]["raised_edges"] == []
    assert _largest_tolerance(r.shape) < 0.01


def test_w1s_flanges_stay_flat_and_the_web_cuts_cross_them():
    path = reference_file("W1")
    model, _ = load(path)
    snapped, _ = snap(merge_duplicates(model)[0])
    warped_before = {i for i in model.plates if len(model.plates[i].corners) == 4 and is_warped(_corners(model, i))}
    warped_after = {i for i in snapped.plates if len(snapped.plates[i].corners) == 4 and is_warped(_corners(snapped, i))}
    assert warped_after == warped_before and len(warped_before) == 9
    r = repair(model)
    faces = {}
    for f in r.manifest.faces:
        for s in f.sources:
            if s.kind == "plate":
                faces.setdefault(s.id, []).append(f)
    for flange in (38, 40, 41, 43, 44):
        assert all(f.role != "warped" for f in faces[flange]), flange
    # the web's cuts run across flange 40 now: it is in pieces, not one face
    assert len(faces[40]) > 1
    assert any(f["kind"] == "vertex_on_crossing" and f["entities"] == ["Surfaces 6", "Surfaces 44"]
               for f in r.report["fixes"])
