"""A large model's whole model read as its curves alone (mesher.engines.gmsh.curves_model,
issue 10): what gmsh's faces told (each face's boundary curves in gmsh's order, the
planes' normals) is read from the BREP text, bit for bit gmsh's, and the mesh is the
same as with the whole file read, whichever way the BREP reaches the engine (the
check's reading, a reading ahead of the manifest); where gmsh's faces are needed after
all (faces the text cannot measure, options that mesh the faces in one model) the whole
file is read."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import REFERENCE
from mesher import geometry_check
from mesher import manifest as manifest_mod
from mesher.brep_text import read_text
from mesher.engines.gmsh import curves_model, group_model, groups, session
from mesher.engines.gmsh.match import downward, match_entities
from mesher.run import mesh_folder
from mesher.sub_brep import read_source

pytestmark = pytest.mark.skipif(not groups.can_fork(), reason="face groups need fork (Linux)")


def _same_mesh(a, b) -> None:
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(a.mesh, name), getattr(b.mesh, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.mesh.point_nodes == b.mesh.point_nodes


@pytest.fixture
def large(monkeypatch):
    """Any model counts as large: its groups make their own models, its whole model is read as curves."""
    monkeypatch.setattr(group_model, "OWN_MODEL_FACES", 10)


def _folders(repaired, tmp_path_factory):
    folders = [repaired("deck_panel"), repaired("double_bottom"), repaired("warped_patch")]
    for name in ("G1", "W1"):
        path = REFERENCE / f"{name}.json"
        if path.exists():  # else the fixtures alone
            from shipcad.api import repair_file

            folder = tmp_path_factory.mktemp(name)
            repair_file(path, folder, force=True)
            folders.append(folder)
    return folders


def test_the_texts_face_loops_and_plane_normals_are_gmshs(repaired, tmp_path_factory):
    """Every face's boundary curves in gmsh's order and every plane face's normal at
    (0, 0), from the text, against gmsh's reading of the whole file: the same lists and
    the same bits; a face on another surface has no normal from the text."""
    import gmsh

    for folder in _folders(repaired, tmp_path_factory):
        brep = folder / "geometry.brep"
        manifest = manifest_mod.read(folder / "manifest.json")
        source = read_source(brep)
        normals = curves_model.plane_normals(source)
        with session.Session():
            session.import_brep(brep)
            ents = match_entities(manifest)
            curves = [t for _, t in gmsh.model.getEntities(1)]
            loops = curves_model.face_loops(source, ents.edge_tag, dict(zip(curves, map(tuple, downward(1, curves)))))
            faces = [t for _, t in gmsh.model.getEntities(2)]
            assert loops == {ents.tag_face[t]: down for t, down in zip(faces, downward(2, faces))}, folder.name
            if source.plane_lines is None:  # sections not cut (B-spline surfaces): never read as curves alone
                assert normals == {} and curves_model.curves_only_source(read_text(brep)) is None
                continue
            planes = 0
            for t in faces:
                face = ents.tag_face[t]
                if gmsh.model.getType(2, t) == "Plane":
                    planes += 1
                    assert normals[face].tolist() == list(gmsh.model.getNormal(t, [0.0, 0.0])), (folder.name, face)
                else:
                    assert face not in normals
            assert len(normals) == planes > 0


def test_the_curves_alone_hold_the_whole_files_entities_and_curve_mesh(repaired):
    """The curves-only BREP read by gmsh: the same curve and vertex tags at the same
    places as the whole file's, and after the plan's 1D meshing the same nodes and
    elements, bit for bit."""
    import gmsh

    from mesher.engines.gmsh.match import curve_midpoints, point_positions

    brep = repaired("double_bottom") / "geometry.brep"

    def read(curves_only: bool) -> dict:
        with session.Session():
            if curves_only:
                curves_model.import_curves(read_source(brep))
            else:
                session.import_brep(brep)
            assert bool(gmsh.model.getEntities(2)) != curves_only
            gmsh.option.setNumber("Mesh.MeshSizeMax", 150.0)
            gmsh.model.mesh.generate(1)
            curves, points = [t for _, t in gmsh.model.getEntities(1)], [t for _, t in gmsh.model.getEntities(0)]
            out = {"curves": curves, "points": points, "mid": curve_midpoints(curves).tobytes(),
                   "at": point_positions(points).tobytes(), "ends": downward(1, curves)}
            for dim in (0, 1):
                tags, xyz, params = gmsh.model.mesh.getNodes(dim, -1, returnParametricCoord=True)
                types, etags, enodes = gmsh.model.mesh.getElements(dim, -1)
                out[dim] = (np.asarray(tags).tobytes(), np.asarray(xyz).tobytes(), np.asarray(params).tobytes(),
                            [int(t) for t in types], [np.asarray(e).tobytes() for e in etags],
                            [np.asarray(e).tobytes() for e in enodes])
            return out

    whole, alone = read(False), read(True)
    assert len(whole[1][0]) > 0
    assert whole == alone


def test_a_large_model_read_as_curves_gives_the_same_mesh(repaired, large, monkeypatch):
    """The check's reading (the curves alone) taken by the engine: the mesh of the whole
    file's reading, and less of gmsh's memory."""
    folder = repaired("double_bottom")
    curves = mesh_folder(folder, isolated=False, jobs=2)
    monkeypatch.setattr(curves_model, "CURVES_ONLY", False)
    whole = mesh_folder(folder, isolated=False, jobs=2)
    assert curves.stats["whole_model"] == "curves" and whole.stats["whole_model"] == "faces"
    assert curves.stats["group_model"] == whole.stats["group_model"] == "own"
    assert curves.stats["faces_transfinite_here"] == whole.stats["faces_transfinite_here"] > 0
    _same_mesh(curves, whole)


def test_a_model_read_ahead_as_curves_gives_the_same_mesh(repaired, large, monkeypatch):
    """`shipcad run`'s reading ahead of the manifest (as the meshing process does it):
    with the model's tolerance the text measures every face, so gmsh reads the curves
    alone; the check and then the engine take that reading."""
    from mesher.engines.base import MeshOptions
    from mesher.engines.gmsh import mesh_pp

    folder = repaired("deck_panel")
    brep = folder / "geometry.brep"
    manifest = manifest_mod.read(folder / "manifest.json")
    ahead = geometry_check.read_ahead(brep, [], manifest.tolerance)
    assert ahead.curves is not None and ahead.queries is not None and ahead.queries.surfaces == []
    try:
        assert geometry_check.check_brep(brep, manifest, keep_gmsh_model=True, ahead=ahead) == "writer"
        ahead.discard()
        read_ahead = mesh_pp(brep, manifest, MeshOptions(jobs=2))
    finally:
        session.discard_kept()
    monkeypatch.setattr(curves_model, "CURVES_ONLY", False)
    plain = mesh_folder(folder, isolated=False, jobs=2)
    assert read_ahead.stats["whole_model"] == "curves" and plain.stats["whole_model"] == "faces"
    _same_mesh(read_ahead, plain)


def test_faces_the_text_cannot_measure_have_gmsh_read_the_whole_file(repaired, large, monkeypatch):
    """Where the text leaves a face for gmsh to measure (here: said so of face 1), the
    check reads the whole file after its curves, gmsh measures the face, and the engine
    takes that reading; the mesh is the same."""
    folder = repaired("deck_panel")
    plain = mesh_folder(folder, isolated=False, jobs=2)
    text_measures = geometry_check.left_to_gmsh
    asked = []

    def face_1_left(faces, edges):
        left_faces, left_edges = text_measures(faces, edges)
        asked.append(1)
        return sorted(set(left_faces) | {1}), left_edges

    monkeypatch.setattr(geometry_check, "left_to_gmsh", face_1_left)
    measured_by_gmsh = mesh_folder(folder, isolated=False, jobs=2)
    assert asked and plain.stats["whole_model"] == "curves" and measured_by_gmsh.stats["whole_model"] == "faces"
    _same_mesh(plain, measured_by_gmsh)


def test_a_warped_model_is_read_whole(repaired, large):
    """B-spline faces (a warped plate): the geometry sections are not cut, so the whole
    file is read, and gmsh measures those faces in the check."""
    folder = repaired("warped_patch")
    assert curves_model.curves_only_source(read_text(folder / "geometry.brep")) is None
    result = mesh_folder(folder, isolated=False, jobs=2)
    assert result.stats["whole_model"] == "faces" and len(result.mesh.quads) > 0


def test_options_that_mesh_the_faces_in_one_model_have_the_whole_file_read(repaired, large, monkeypatch):
    """Quasi-structured quads mesh every face in the whole model: the engine reads the
    whole file in place of the check's curves (once), and meshes it. (Its meshes differ
    from run to run in one process, so only the reading is compared.)"""
    import importlib

    engine = importlib.import_module("mesher.engines.gmsh.run")
    readings = []
    whole_file = engine.whole_file
    monkeypatch.setattr(engine, "whole_file", lambda path: (readings.append(path), whole_file(path)))
    folder = repaired("deck_panel")
    curves = mesh_folder(folder, backend="gmsh-qqs", isolated=False, jobs=2)
    assert readings == [folder / "geometry.brep"]
    monkeypatch.setattr(curves_model, "CURVES_ONLY", False)
    whole = mesh_folder(folder, backend="gmsh-qqs", isolated=False, jobs=2)
    assert len(readings) == 1
    assert curves.stats["whole_model"] == whole.stats["whole_model"] == "faces"
    assert len(curves.mesh.quads) > 0 and curves.stats["n_quads"] == len(curves.mesh.quads)


def test_a_small_model_is_read_whole(repaired):
    text = read_text(repaired("deck_panel") / "geometry.brep")
    assert curves_model.curves_only_source(text) is None
    assert mesh_folder(repaired("deck_panel"), isolated=False).stats["whole_model"] == "faces"
