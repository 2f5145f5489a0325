"""The edges' curves on their planes (p-curves) are stored for the fuse and kept on the
repaired shape, but left out of geometry.brep (issue 10, `shipcad.repair.pcurves`):
the repair writes the same files as without them, and its BREP holds none on a plane."""
from __future__ import annotations

import numpy as np
import pytest
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakePolygon
from OCP.BRepTools import BRepTools
from OCP.Geom import Geom_Plane
from OCP.TopAbs import TopAbs_EDGE
from OCP.TopoDS import TopoDS
from OCP.gp import gp_Pnt

from shipcad import api
from shipcad.repair import fuse, pipeline
from shipcad.repair.faces import bilinear_face, polygon_face
from shipcad.repair.fuse import shape_map
from shipcad.repair.pcurves import drop_on_planes, store_on_planes

from conftest import FIXTURES


def _text(shape, tmp_path, name: str) -> str:
    path = tmp_path / f"{name}.brep"
    assert BRepTools.Write_s(shape, str(path))
    return path.read_text()


def _curves_on_surfaces(shape) -> list:
    """The surface of every p-curve every edge of `shape` holds."""
    edges = shape_map(shape, TopAbs_EDGE)
    found = []
    for i in range(1, edges.Extent() + 1):
        curves = TopoDS.Edge_s(edges.FindKey(i)).TShape().Curves()
        found += [c.Surface() for c in curves if c.IsCurveOnSurface()]
    return found


def _circle(centre, radius: float, n: int = 12) -> np.ndarray:
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.array([[centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), 0.0] for a in angles])


def test_a_face_stored_then_dropped_is_written_as_before(tmp_path):
    hole = BRepBuilderAPI_MakePolygon()
    for x, y, z in _circle((500.0, 300.0), 100.0):
        hole.Add(gp_Pnt(x, y, z))
    hole.Close()
    outer = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0], [1000.0, 600.0, 0.0], [0.0, 600.0, 0.0]])
    face = polygon_face(outer, holes=[hole.Wire()])
    before = _text(face, tmp_path, "before")
    assert not _curves_on_surfaces(face)  # OCCT stores none on a plane
    store_on_planes([face])
    on = _curves_on_surfaces(face)
    assert len(on) == 4 + 12 and all(isinstance(s, Geom_Plane) for s in on)
    assert _text(face, tmp_path, "stored") != before
    drop_on_planes(face)
    assert not _curves_on_surfaces(face)
    assert _text(face, tmp_path, "after") == before


def test_the_curves_on_a_warped_face_are_kept(tmp_path):
    face = bilinear_face(np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 50.0], [1000.0, 800.0, 0.0], [0.0, 800.0, 30.0]]))
    before = _text(face, tmp_path, "before")
    kept = _curves_on_surfaces(face)
    assert len(kept) == 4 and not any(isinstance(s, Geom_Plane) for s in kept)
    store_on_planes([face])  # not a plane: nothing stored
    drop_on_planes(face)
    assert _text(face, tmp_path, "after") == before


def _read(path):
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(path), BRep_Builder())
    return shape


@pytest.mark.parametrize("name, per_region", [("deck_panel_dirty", None), ("double_bottom_dirty", None),
                                              ("warped_patch_dirty", None), ("double_bottom_dirty", 40)])
def test_the_repair_is_the_same_with_the_curves_stored(name, per_region, tmp_path, monkeypatch):
    """Also fused by regions (`per_region`: cells of about 40 shapes), checked in cells.
    The repaired shape keeps the curves for the steps after the fuse; geometry.brep,
    written by a forked child, holds none on a plane."""
    model, _ = api.load(FIXTURES / f"{name}.json")
    stored = pipeline.repair(model, shapes_per_region=per_region)
    assert any(isinstance(s, Geom_Plane) for s in _curves_on_surfaces(stored.shape))
    api.write_repair(stored, tmp_path / "stored")
    monkeypatch.setattr(fuse, "store_on_planes", lambda shapes: None)
    projected = pipeline.repair(model, shapes_per_region=per_region)
    assert not any(isinstance(s, Geom_Plane) for s in _curves_on_surfaces(projected.shape))
    api.write_repair(projected, tmp_path / "projected")
    for name_ in ("geometry.brep", "manifest.json", "geometry.step"):
        assert (tmp_path / "stored" / name_).read_bytes() == (tmp_path / "projected" / name_).read_bytes(), name_
    written = _read(tmp_path / "stored" / "geometry.brep")
    assert not any(isinstance(s, Geom_Plane) for s in _curves_on_surfaces(written))
    if name.startswith("warped"):  # the warped plates' faces keep theirs
        assert _curves_on_surfaces(written)
    if per_region:
        assert stored.report["fuse"]["cells_fused"] > 1


def test_the_brep_is_the_same_where_the_process_cannot_fork(tmp_path, monkeypatch):
    from shipcad.outputs import write_repaired_brep

    model, _ = api.load(FIXTURES / "double_bottom_dirty.json")
    repaired = pipeline.repair(model)
    write_repaired_brep(tmp_path / "forked.brep", repaired.shape)
    assert any(isinstance(s, Geom_Plane) for s in _curves_on_surfaces(repaired.shape))  # the child's copy lost them
    monkeypatch.delattr("os.fork")
    write_repaired_brep(tmp_path / "here.brep", repaired.shape)
    assert not any(isinstance(s, Geom_Plane) for s in _curves_on_surfaces(repaired.shape))
    assert (tmp_path / "forked.brep").read_bytes() == (tmp_path / "here.brep").read_bytes()
