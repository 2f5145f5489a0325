"""geometry.brep read by the meshing process before its manifest comes (issue 10): `shipcad
run`'s repair writes the file as soon as the repaired shape is known, inside the
description, and the worker started before the repair reads it (its text, its numbering,
gmsh's reading) while the repair still makes the manifest. The check takes that reading
only where the job's manifest vouches for the very bytes read; the mesh is the same
either way, and a file written again, named otherwise or damaged is read and refused as
it was before."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import FIXTURES, without_a_vertex_point
from mesher import geometry_check
from mesher import manifest as manifest_mod
from mesher.backends import BrepError
from mesher.engines.gmsh import session
from mesher.isolated import start_worker
from mesher.run import mesh_folder

ROOT = Path(__file__).resolve().parents[1]


def _same_mesh(a, b) -> None:
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(a.mesh, name), getattr(b.mesh, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name


def _spans(result, step: str) -> list[tuple]:
    return [s for s in result.stats["timeline"] if s[0] == step]


def _nothing_left_behind() -> bool:
    import gmsh

    models = set(gmsh.model.list()) if gmsh.isInitialized() else set()
    return session._kept is None and not {"geometry-check", "mesher"} & models


def test_a_worker_that_read_the_brep_ahead_meshes_the_same(repaired):
    folder = repaired("double_bottom")
    plain = mesh_folder(folder)
    worker = start_worker("gmsh-pp")
    assert worker.read_ahead(folder / "geometry.brep")
    assert not worker.read_ahead(folder / "geometry.brep")  # once per worker
    ahead = mesh_folder(folder, worker=worker)
    _same_mesh(plain, ahead)
    assert plain.stats["worker"]["read_ahead"] is None
    assert ahead.stats["worker"]["read_ahead"] == "taken" and ahead.stats["worker"]["validity"] == "writer"
    # gmsh read the file before the job ran, and once only
    (reading,) = _spans(ahead, "mesh.import")[:1]
    (load,) = _spans(ahead, "mesh.load")
    assert reading[3] <= load[2]
    assert len([s for s in _spans(ahead, "mesh.import") if s[1] == "mesher.worker"]) == 2  # the reading, the engine's
    assert len(_spans(plain, "mesh.import")) == 2


def test_a_reading_of_another_file_is_let_go(repaired):
    deck, bottom = repaired("deck_panel"), repaired("double_bottom")
    worker = start_worker("gmsh-pp")
    worker.read_ahead(deck / "geometry.brep")
    result = mesh_folder(bottom, worker=worker)
    assert result.stats["worker"]["read_ahead"] == "let go"
    _same_mesh(mesh_folder(bottom), result)


def test_a_file_written_again_after_its_reading_is_read_again(repaired, tmp_path):
    """The fuse repeated: the repair writes geometry.brep again after the worker read it;
    the new manifest's digest is not the one of the bytes read."""
    folder = tmp_path / "again"
    shutil.copytree(repaired("deck_panel"), folder)
    ahead = geometry_check.read_ahead(folder / "geometry.brep", [])
    assert ahead.held and ahead.error is None
    for name in ("geometry.brep", "manifest.json"):
        shutil.copy(repaired("double_bottom") / name, folder / name)
    manifest = manifest_mod.read(folder / "manifest.json")
    assert not ahead.usable(folder / "geometry.brep", manifest)
    try:
        assert geometry_check.check_brep(folder / "geometry.brep", manifest, keep_gmsh_model=True,
                                         ahead=ahead) == "writer"
        assert not ahead.held and ahead.text is None
        assert session._kept is not None  # the new file's reading, left to the engine
        faces = manifest_mod.read(repaired("double_bottom") / "manifest.json").faces
        assert len(session._kept["face_edges"]) == len(faces)
    finally:
        session.discard_kept()
    assert _nothing_left_behind()


def test_a_truncated_file_is_not_read_ahead_and_refused_as_before(repaired, tmp_path, monkeypatch):
    folder = tmp_path / "cut"
    shutil.copytree(repaired("deck_panel"), folder)
    brep = folder / "geometry.brep"
    brep.write_bytes(brep.read_bytes()[: brep.stat().st_size // 2])
    readings = []
    monkeypatch.setattr(session, "import_shapes", lambda *a, **k: readings.append(a))
    ahead = geometry_check.read_ahead(brep, [])
    assert not ahead.held and readings == []
    manifest = manifest_mod.read(folder / "manifest.json")
    manifest.valid_brep_sha256 = hashlib.sha256(brep.read_bytes()).hexdigest()  # a digest that lies
    with pytest.raises(BrepError, match="truncated"):
        geometry_check.check_brep(brep, manifest, keep_gmsh_model=True, ahead=ahead)
    assert readings == [] and _nothing_left_behind()


def test_a_damaged_file_read_ahead_is_refused_by_the_worker_in_one_line(repaired, tmp_path):
    """Complete, but a vertex record without its point (gmsh's reader would crash on it):
    the reading ahead stops at the records, and the check refuses it as without it."""
    folder = tmp_path / "damaged"
    brep = without_a_vertex_point(repaired("deck_panel"), folder)
    worker = start_worker("gmsh-pp")
    worker.read_ahead(brep)
    with pytest.raises(BrepError, match="a vertex record has no point"):
        mesh_folder(folder, worker=worker)


def test_brep_written_holds_the_last_shape_and_says_so_once(tmp_path):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    from mesher.timeline import Timeline
    from shipcad.api import BrepWritten
    from shipcad.outputs import write_repaired_brep

    told = []
    written = BrepWritten(tmp_path, Timeline(), then=lambda: told.append(1))
    first, second = BRepPrimAPI_MakeBox(1.0, 2.0, 3.0).Shape(), BRepPrimAPI_MakeBox(4.0, 5.0, 6.0).Shape()
    written(first)
    written(second)
    written.wait()
    write_repaired_brep(tmp_path / "second.brep", second)  # as geometry.brep is written: no p-curves on planes
    assert (tmp_path / "geometry.brep").read_bytes() == (tmp_path / "second.brep").read_bytes()
    assert told == [1]
    assert written.holds(second, tmp_path / "geometry.brep") and not written.holds(first, tmp_path / "geometry.brep")
    assert written.cost["seconds"] >= 0


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the file is written by a forked child")
def test_brep_written_goes_on_while_its_child_writes_and_ends_it_when_abandoned(tmp_path, monkeypatch):
    """The description is not held while geometry.brep is written: the call returns with
    the child still writing (here held for a minute), nothing is said of the file yet,
    and `abandon` ends the child without the file put in place."""
    import time

    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    from mesher.timeline import Timeline
    from shipcad.api import BrepWritten
    from shipcad.repair import pcurves

    monkeypatch.setattr(pcurves, "drop_on_planes", lambda shape: time.sleep(60))  # in the child, forked after
    told = []
    written = BrepWritten(tmp_path, Timeline(), then=lambda: told.append(1))
    started = time.perf_counter()
    written(BRepPrimAPI_MakeBox(1.0, 2.0, 3.0).Shape())
    assert time.perf_counter() - started < 10 and told == []
    written.abandon()
    assert time.perf_counter() - started < 20
    assert told == [] and not (tmp_path / "geometry.brep").exists()
    written.wait()  # nothing raised once abandoned


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the file is written by a forked child")
def test_brep_written_raises_in_the_caller_what_its_child_could_not_write(tmp_path):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    from mesher.timeline import Timeline
    from shipcad.api import BrepWritten
    from shipcad.errors import GeometryError

    told = []
    timeline = Timeline()
    written = BrepWritten(tmp_path / "no such folder", timeline, then=lambda: told.append(1))
    shape = BRepPrimAPI_MakeBox(1.0, 2.0, 3.0).Shape()
    written(shape)
    with pytest.raises(GeometryError, match="cannot write .*geometry.brep"):
        written.wait()
    assert told == [] and not written.holds(shape, tmp_path / "no such folder" / "geometry.brep")
    assert not [s for s in timeline.spans if s[0] == "write.geometry.brep"]
    ok = BrepWritten(tmp_path, timeline, then=lambda: told.append(2))
    ok(shape)
    assert ok.holds(shape, tmp_path / "geometry.brep") and told == [2]
    (span,) = [s for s in timeline.spans if s[0] == "write.geometry.brep"]
    assert span[3] >= span[2] and span[4] >= 0  # the writing child's CPU (wait4), not this process's


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the file is written by a forked child")
def test_the_writing_childs_cpu_is_counted_both_ways_the_file_is_written(tmp_path):
    """The timeline's write.geometry.brep counts the CPU of the child that wrote the file,
    written during the repair (`BrepWritten`) or after it (`write_brep_file`), so that a
    model read ahead and one not are compared alike (bench/speed.py's growth by CPU)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    from mesher.timeline import Timeline
    from shipcad.api import BrepWritten, write_brep_file
    from shipcad.outputs import write_repaired_brep
    from shipcad.repair.fuse import compound

    shape = compound([BRepPrimAPI_MakeBox(gp_Pnt(3.0 * k, 0.0, 0.0), 1.0, 2.0, 3.0).Shape() for k in range(3000)])
    assert write_repaired_brep(tmp_path / "alone.brep", shape) > 0.05
    during, after = Timeline(), Timeline()
    written = BrepWritten(tmp_path, during)
    written(shape)
    written.wait()

    class Repaired:  # what write_brep_file reads of a repair
        report = {"valid": False}
        manifest = None

    Repaired.shape = shape
    (tmp_path / "after").mkdir()
    write_brep_file(Repaired(), tmp_path / "after", after)
    for timeline in (during, after):
        (span,) = [s for s in timeline.spans if s[0] == "write.geometry.brep"]
        assert span[4] > 0.05, span
    assert (tmp_path / "geometry.brep").read_bytes() == (tmp_path / "after" / "geometry.brep").read_bytes()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the check goes to a forked child")
def test_a_shape_described_again_is_given_again(monkeypatch):
    """The fuse's check says no: the repair fuses again and describes the new result,
    whose shape `on_shape` gets too; the repaired shape is the last one given."""
    from shipcad import api
    from shipcad.repair import pipeline, validity

    monkeypatch.setattr(validity, "APART_FROM_FACES", 1)
    parent = os.getpid()
    real = validity.is_valid
    monkeypatch.setattr(validity, "is_valid", lambda shape, parallel=True, **more:
                        os.getpid() == parent and real(shape, parallel, **more))
    given = []
    model, _ = api.load(FIXTURES / "double_bottom.json")
    repaired = pipeline.repair(model, on_shape=given.append)
    assert len(given) == 2 and repaired.shape is given[-1] and repaired.report["valid"] is True


RUN_READING_AHEAD = ("import sys; from shipcad import repair_process; repair_process.READ_AHEAD_FROM_PLATES = {};"
                     " from shipcad.cli import main; sys.exit(main(sys.argv[1:]))")


def _run(source: Path, out: Path, read_ahead_from: int | None) -> dict:
    """`shipcad run --jobs 2`; `read_ahead_from`: the plates from which the BREP is read
    ahead (`repair_process.READ_AHEAD_FROM_PLATES`; None: as it is)."""
    command = ["-m", "shipcad"] if read_ahead_from is None else ["-c", RUN_READING_AHEAD.format(read_ahead_from)]
    done = subprocess.run([sys.executable, *command, "run", str(source), "-o", str(out), "-q", "--jobs", "2"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 3), done.stderr
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def run_reading_ahead(tmp_path_factory):
    """double_bottom run with the BREP read ahead (the gate at 0 plates): its folder and report."""
    out = tmp_path_factory.mktemp("read_ahead") / "ahead"
    return out, _run(FIXTURES / "double_bottom.json", out, 0)


def test_a_brep_read_ahead_gives_the_same_files_and_a_small_model_is_not_read_ahead(run_reading_ahead, tmp_path):
    from shipcad.repair_process import READ_AHEAD_FROM_PLATES

    assert len(json.loads((FIXTURES / "double_bottom.json").read_text())["plates"]) < READ_AHEAD_FROM_PLATES
    folder, ahead = run_reading_ahead
    plain = _run(FIXTURES / "double_bottom.json", tmp_path / "plain", None)
    assert ahead["resources"]["mesh.check"]["read_ahead"] == "taken"
    assert plain["resources"]["mesh.check"]["read_ahead"] is None
    for name in ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.bdf", "mesh.inp", "mesh.vtu"):
        assert (folder / name).read_bytes() == (tmp_path / "plain" / name).read_bytes(), name


def test_shipcad_run_reads_the_brep_while_the_repair_describes_it(run_reading_ahead):
    _, report = run_reading_ahead
    assert report["resources"]["mesh.check"]["read_ahead"] == "taken"
    timeline = report["timeline"]
    (describe,) = [s for s in timeline if s["step"] == "repair.describe"]
    (written,) = [s for s in timeline if s["step"] == "write.geometry.brep"]
    readings = [s for s in timeline if s["step"] == "mesh.import" and s["process"] == "mesher.worker"]
    (load,) = [s for s in timeline if s["step"] == "mesh.load"]
    # the file written within the description, and read by the worker before its job came
    assert describe["start_s"] <= written["start_s"] and written["end_s"] <= describe["end_s"] + 0.005
    assert written["end_s"] <= readings[0]["start_s"] + 0.005 and readings[0]["end_s"] <= load["start_s"] + 0.005
    assert report["repair"]["resources"]["write.geometry.brep"]["process"] == "shipcad.repair"


def test_the_texts_measures_and_gmshs_answers_asked_ahead_are_those_asked_after(repaired):
    """With the model's tolerance the reading ahead measures the text as the check would
    at the manifest's tolerance, and asks gmsh what the engine asks of the model: the
    check and the engine take both, and match the same entities with the same topology."""
    from mesher.engines.gmsh import match

    folder = repaired("double_bottom")
    brep = folder / "geometry.brep"
    manifest = manifest_mod.read(folder / "manifest.json")
    ahead = geometry_check.read_ahead(brep, [], manifest.tolerance)
    assert ahead.position_tol == geometry_check.position_tolerance(manifest)
    faces, edges = ahead.measures_for(manifest)
    want_faces, want_edges, _ = geometry_check.measured_by_text(
        ahead.text, brep, geometry_check.position_tolerance(manifest), ahead.numbering)
    assert faces.tobytes() == want_faces.tobytes() and edges.tobytes() == want_edges.tobytes()
    queries = ahead.queries
    try:
        assert geometry_check.check_brep(brep, manifest, keep_gmsh_model=True, ahead=ahead) == "writer"
        with session.Session():
            face_edges = session.import_brep(brep)  # takes the check's model, and the answers asked with it
            assert session.taken_queries() is queries and session.taken_queries() is None  # given once
            with_queries = match.match_entities(manifest, face_edges, queries)
            asked_now = match.match_entities(manifest, face_edges)
            for name in ("tag_face", "tag_edge", "tag_vertex", "face_boundaries"):
                assert getattr(with_queries, name) == getattr(asked_now, name), name
            a, b = match.read_topology(with_queries, manifest, queries), match.read_topology(asked_now, manifest)
            assert a.face_edges == b.face_edges and a.edge_vertices == b.edge_vertices
            assert all((x is None) == (y is None) and (x is None or all(np.array_equal(p, q) for p, q in zip(x, y)))
                       for x, y in ((a.edge_tangents[e], b.edge_tangents[e]) for e in a.edge_tangents))
        with session.Session():
            session.import_brep(brep)  # nothing left by a check: read here, and no answers with it
            assert session.taken_queries() is None
    finally:
        session.discard_kept()
    assert _nothing_left_behind()


def test_measures_at_another_tolerance_are_measured_again(repaired):
    folder = repaired("deck_panel")
    brep = folder / "geometry.brep"
    manifest = manifest_mod.read(folder / "manifest.json")
    ahead = geometry_check.read_ahead(brep, [], 10 * (manifest.tolerance or 1.0) + 1.0)
    assert ahead.measured is not None and ahead.measures_for(manifest) is None
    try:
        assert geometry_check.check_brep(brep, manifest, keep_gmsh_model=True, ahead=ahead) == "writer"
    finally:
        session.discard_kept()
    assert _nothing_left_behind()
