"""The shape checks (short edges, sharp corners, extreme sizes) take the description's
walk of the result's faces instead of walking them again (issue 10): the same sections,
and the faces each edge bounds as OCCT's ancestor map lists them."""
from __future__ import annotations

import pytest
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
from OCP.TopExp import TopExp
from OCP.TopTools import TopTools_IndexedDataMapOfShapeListOfShape

from shipcad import api
from shipcad.repair import pipeline
from shipcad.repair.describe import Numbering
from shipcad.repair.fuse import to_list
from shipcad.repair.short_edges import FaceEdges

from conftest import FIXTURES, square_panel


@pytest.mark.parametrize("name", ["deck_panel_dirty", "double_bottom_dirty", "warped_patch_dirty"])
def test_the_deferred_checks_from_the_descriptions_walk_match_a_new_walk(name):
    model, _ = api.load(FIXTURES / f"{name}.json")
    repaired = pipeline.repair(model, defer_shape_checks=True)
    walked = repaired.face_edges
    assert walked is not None and walked.faces.Extent() == len(repaired.manifest.faces)
    fresh = FaceEdges(repaired.shape)
    assert walked.of_face == fresh.of_face and walked.off_boundary == fresh.off_boundary
    again = pipeline.shape_checks(repaired.shape, repaired.manifest, repaired.model.tolerance)
    pipeline.complete_shape_checks(repaired)
    assert repaired.face_edges is None  # let go once the checks are done
    report = repaired.report
    assert report["short_edges"]["edges"] == again.short
    assert report["sharp_corners"]["corners"] == again.sharp
    assert report["extremes"] == again.sizes
    undeferred = pipeline.repair(model)
    assert undeferred.face_edges is None
    for section in ("short_edges", "sharp_corners", "extremes"):
        assert undeferred.report[section] == report[section]


def test_faces_of_an_edge_as_occts_ancestors():
    model, _ = api.load(FIXTURES / "double_bottom_dirty.json")
    repaired = pipeline.repair(model)
    numbering = Numbering(repaired.shape)
    ancestors = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(repaired.shape, TopAbs_EDGE, TopAbs_FACE, ancestors)
    for i in range(1, numbering.edges.Extent() + 1):
        edge = numbering.edges.FindKey(i)
        faces = to_list(ancestors.FindFromKey(edge)) if ancestors.Contains(edge) else []
        assert numbering.faces_of_edge(i) == [numbering.faces.FindIndex(f) for f in faces]


def test_the_manifests_embedded_edges_are_the_internal_edges_of_each_face_in_the_written_brep(tmp_path, write_doc):
    """`face_entries` takes each face's embedded edges from the description's walk
    (`FaceEdges.internal`): they are what OCCT finds reading geometry.brep back, each
    face's INTERNAL edges numbered as `TopExp::MapShapes` numbers the file's edges
    (a panel with a stiffener and an imprint line that end inside the deck plate)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_INTERNAL
    from OCP.TopoDS import TopoDS_Shape

    from mesher import manifest as manifest_io
    from shipcad.repair.fuse import shape_map, sub_shapes

    doc = square_panel()
    doc["points"] += [{"id": 11, "xyz": [400, 750, 0]}, {"id": 12, "xyz": [1400, 750, 0]},
                      {"id": 13, "xyz": [1700, 100, 0]}, {"id": 14, "xyz": [1700, 400, 0]}]
    doc["rods"].append({"id": 2, "points": [11, 12]})
    doc["lines"] = [{"id": 1, "points": [13, 14]}]
    folder = tmp_path / "out"
    api.repair_file(write_doc(doc), folder, force=True)
    manifest = manifest_io.read(folder / "manifest.json")
    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(folder / "geometry.brep"), BRep_Builder())
    faces, edges = shape_map(shape, TopAbs_FACE), shape_map(shape, TopAbs_EDGE)
    assert faces.Extent() == len(manifest.faces)
    embedded = 0
    for face in manifest.faces:
        inside = [edges.FindIndex(e) for e in sub_shapes(faces.FindKey(face.index), TopAbs_EDGE)
                  if e.Orientation() == TopAbs_INTERNAL]
        assert face.embedded_edges == sorted(inside), face.index
        embedded += len(inside)
    assert embedded >= 2
