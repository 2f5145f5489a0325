"""The meshing process's one-core steps on two cores (`mesher.beside`): the BREP check's
text walk runs while gmsh reads the same file for the engine, and the face groups' BREP
parse while gmsh meshes the curves. The check must refuse what it refused, with the
same words and in the same order, leave no gmsh model behind when it refuses, and the
mesh must be the one the steps one after the other give."""
from __future__ import annotations

import hashlib
import importlib
import json
import shutil
import threading
import time

import numpy as np
import pytest

from conftest import without_a_vertex_point
from mesher import geometry_check
from mesher import manifest as manifest_mod
from mesher.backends import BrepError, GeometryMismatchError
from mesher.beside import Beside
from mesher.engines.gmsh import session
from mesher.geometry_check import check_brep
from mesher.run import mesh_folder

RENDEZVOUS_S = 20.0


def _gmsh_models() -> list[str]:
    import gmsh

    return list(gmsh.model.list()) if gmsh.isInitialized() else []


def _nothing_left_behind() -> bool:
    return session._kept is None and not {"geometry-check", "mesher"} & set(_gmsh_models())


def _edited(folder, tmp_path, edit):
    copy = tmp_path / "edited"
    shutil.copytree(folder, copy)
    data = json.loads((copy / "manifest.json").read_text())
    edit(data)
    (copy / "manifest.json").write_text(json.dumps(data))
    return copy


def test_the_text_is_walked_while_gmsh_reads_the_file(repaired, monkeypatch):
    """A rendezvous only two threads can keep: the walk waits inside itself for gmsh's
    reading to begin, the reading waits inside itself for the walk to begin."""
    import gmsh

    folder = repaired("deck_panel")
    manifest = manifest_mod.read(folder / "manifest.json")
    walking, reading = threading.Event(), threading.Event()
    met = {}
    walk, read = geometry_check.measured_by_text, session.import_shapes
    readings = []

    def walk_waiting(*args, **kwargs):
        walking.set()
        met["walk saw the reading"] = reading.wait(RENDEZVOUS_S)
        return walk(*args, **kwargs)

    def read_waiting(*args, **kwargs):
        readings.append(args[0])
        reading.set()
        met["reading saw the walk"] = walking.wait(RENDEZVOUS_S)
        return read(*args, **kwargs)

    monkeypatch.setattr(geometry_check, "measured_by_text", walk_waiting)
    monkeypatch.setattr(session, "import_shapes", read_waiting)
    spans = []
    try:
        assert check_brep(folder / "geometry.brep", manifest, keep_gmsh_model=True, spans=spans) == "writer"
        assert met == {"walk saw the reading": True, "reading saw the walk": True}
        assert len(readings) == 1 and session._kept is not None  # the reading is the engine's
        steps = sorted(s[0] for s in spans)
        assert steps == ["mesh.check"] * 4 + ["mesh.import"]  # text, records, walk (thread), gmsh's part
        (imp,) = [s for s in spans if s[0] == "mesh.import"]
        text_read, records, walked, finished = sorted((s for s in spans if s[0] == "mesh.check"), key=lambda s: s[2])
        assert text_read[3] <= records[2] and records[3] <= imp[2]  # these two before gmsh opens the file
        assert walked[2] < imp[3] and walked[3] > imp[2]  # the walk's span and the reading's overlap
        assert imp[3] <= finished[2] and walked[3] <= finished[2]
        with session.Session():
            session.import_brep(folder / "geometry.brep")  # takes the check's model over
            assert len(readings) == 1 and len(gmsh.model.getEntities(2)) == len(manifest.faces)
    finally:
        session.discard_kept()
    assert _nothing_left_behind()


EDITS = {
    "area": lambda m: m["faces"][5].update(area=m["faces"][5]["area"] * 1.5),
    "vertex": lambda m: m["vertices"][7]["xyz"].__setitem__(0, m["vertices"][7]["xyz"][0] + 3.0),
    "edge-length": lambda m: m["edges"][30].update(length=m["edges"][30]["length"] + 10.0),
    "plates": lambda m: [f.update(sources=[{"kind": "plate", "id": 999}]) for f in m["faces"]],
}


@pytest.mark.parametrize("fixture", ["deck_panel", "warped_patch"])  # the text measures all; gmsh measures some
@pytest.mark.parametrize("edit", sorted(EDITS))
def test_a_refusal_beside_gmsh_is_the_sequential_checks_and_leaves_no_model(repaired, tmp_path, fixture, edit):
    folder = _edited(repaired(fixture), tmp_path, EDITS[edit])
    manifest = manifest_mod.read(folder / "manifest.json")
    messages = {}
    for beside in (False, True):
        with pytest.raises(GeometryMismatchError) as exc:
            check_brep(folder / "geometry.brep", manifest, keep_gmsh_model=beside)
        messages[beside] = str(exc.value)
        assert _nothing_left_behind()
    assert messages[True] == messages[False] and "\n" not in messages[True]


def test_a_truncated_brep_is_refused_before_gmsh_opens_it(repaired, tmp_path, monkeypatch):
    folder = tmp_path / "cut"
    shutil.copytree(repaired("deck_panel"), folder)
    brep = folder / "geometry.brep"
    brep.write_bytes(brep.read_bytes()[: brep.stat().st_size // 2])
    manifest = manifest_mod.read(folder / "manifest.json")
    manifest.valid_brep_sha256 = hashlib.sha256(brep.read_bytes()).hexdigest()  # a digest that lies
    readings = []
    monkeypatch.setattr(session, "import_shapes", lambda *a, **k: readings.append(a))
    with pytest.raises(BrepError, match="truncated"):
        check_brep(brep, manifest, keep_gmsh_model=True)
    assert readings == [] and _nothing_left_behind()


def test_a_damaged_record_is_refused_before_gmsh_reads_the_file(repaired, tmp_path):
    """Complete (`read_text` passes), but a vertex record without its point, under a
    digest that lies: gmsh's reader crashes on it (SIGSEGV), so the records are read
    before gmsh opens the file, and the meshing process refuses it in one line."""
    folder = tmp_path / "damaged"
    without_a_vertex_point(repaired("deck_panel"), folder)
    with pytest.raises(BrepError, match="a vertex record has no point"):
        mesh_folder(folder)  # the meshing process, with a gmsh engine: the check beside gmsh's reading


def _same_mesh(a, b) -> None:
    for name in ("nodes", "quads", "trias", "beams"):
        assert np.array_equal(getattr(a.mesh, name), getattr(b.mesh, name)), name


def test_the_engine_meshes_the_checks_reading_as_its_own(repaired, monkeypatch):
    """deck_panel: the text measures every face, so before the check never read it with
    gmsh; now gmsh reads it beside the walk, and the engine meshes that model."""
    folder = repaired("deck_panel")
    beside = mesh_folder(folder, isolated=False)
    assert _nothing_left_behind()
    monkeypatch.setattr("mesher.isolated.meshes_with_gmsh", lambda name: False)
    alone = mesh_folder(folder, isolated=False)
    _same_mesh(beside, alone)


class InLine:
    """`Beside`'s stand-in that does the work at once, in the calling thread."""

    def __init__(self, work, step, spans, process):
        self.value = work()

    def result(self):
        return self.value

    def take(self):
        value, self.value = self.value, None
        return value

    def cpu(self):
        return 0.0


def test_the_groups_brep_parsed_beside_the_curves_mesh_gives_the_same_mesh(repaired, monkeypatch):
    """The face groups' own models (the BREP parsed, `group_model.group_models`) on a
    small model, the parse beside gmsh's 1D mesh or before it."""
    monkeypatch.setattr("mesher.engines.gmsh.group_model.OWN_MODEL_FACES", 10)
    folder = repaired("deck_panel")
    beside = mesh_folder(folder, isolated=False, jobs=2)
    assert beside.stats["group_model"]
    threads = [s for s in beside.stats["timeline"] if s[0] == "mesh.curve_table"]
    assert len(threads) == 2  # the parse's, in its thread, and the rest of the step's
    monkeypatch.setattr(importlib.import_module("mesher.engines.gmsh.run"), "Beside", InLine)
    _same_mesh(beside, mesh_folder(folder, isolated=False, jobs=2))


def _busy(seconds: float) -> int:
    n, until = 0, time.thread_time() + seconds
    while time.thread_time() < until:
        n += 1
    return n


def test_work_beside_gives_its_value_or_its_exception_and_its_own_cpu():
    spans = []
    done = Beside(lambda: _busy(0.2), "busy", spans, "test")
    assert done.result() > 0 and done.cpu() >= 0.2
    (span,) = spans
    assert span[:2] == ("busy", "test") and span[4] >= 0.2 and span[3] >= span[2]

    def fails():
        raise GeometryMismatchError("face 3: area 1 mm2 in x, the manifest says 2")

    with pytest.raises(GeometryMismatchError, match="face 3: area"):
        Beside(fails, "fails", spans, "test").result()
    assert [s[0] for s in spans] == ["busy", "fails"]


def test_the_main_threads_spans_leave_out_the_cpu_of_the_work_beside():
    from mesher.engines.gmsh.run import Marks

    spans = []
    mark = Marks(spans)
    other = Beside(lambda: _busy(0.3), "beside", spans, "test")
    mark.beside(other)
    other.wait()
    mark("main")
    main = next(s for s in spans if s[0] == "main")
    work = next(s for s in spans if s[0] == "beside")
    assert work[4] >= 0.3 and main[4] < 0.1  # the main thread only waited
