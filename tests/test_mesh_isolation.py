"""Isolated meshing: the BREP checked against its manifest, then meshed in a child process
under a watchdog. Untrusted files are refused as bad input (exit 2); a crash, a hang or a
memory blow-up in the mesher is stopped and named (exit 1); the caller's stdout stays clean;
the child never outlives the call."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import child_pids

from mesher import export
from mesher import manifest as manifest_mod
from mesher.backends import (
    BadInputError,
    BrepError,
    GeometryMismatchError,
    MesherCrashError,
    MeshMemoryError,
    MeshTimeoutError,
)
from mesher.run import mesh_folder

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX processes")


@pytest.fixture(scope="module")
def deck(tmp_path_factory) -> Path:
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp("deck")
    repair_file(FIXTURES / "deck_panel.json", folder, force=True)
    return folder


@pytest.fixture
def copy_of(tmp_path, deck):
    """A copy of the repaired deck folder whose manifest (a dict) `edit` may change."""

    def make(edit=None, name="copy") -> Path:
        folder = tmp_path / name
        shutil.copytree(deck, folder)
        if edit is not None:
            data = json.loads((folder / "manifest.json").read_text())
            edit(data)
            (folder / "manifest.json").write_text(json.dumps(data))
        return folder

    return make


def _children() -> set[int]:
    return set(child_pids(os.getpid(), living_only=True))


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


# --- the result ----------------------------------------------------------------------------

def test_isolated_meshing_gives_the_same_bytes_and_progress(deck, tmp_path):
    seen = {True: [], False: []}
    for isolated in (False, True):
        result = mesh_folder(deck, isolated=isolated, progress=lambda stage, f, k=isolated: seen[k].append(stage))
        for ext in ("msh", "vtu", "bdf", "inp"):
            export.write(result.mesh, tmp_path / f"{isolated}.{ext}")
    for ext in ("msh", "vtu", "bdf", "inp"):
        assert (tmp_path / f"True.{ext}").read_bytes() == (tmp_path / f"False.{ext}").read_bytes(), ext
    assert seen[True] == seen[False] and seen[True][-1] == "done"
    assert not _children()


# --- the BREP ------------------------------------------------------------------------------

def test_a_truncated_brep_is_refused_at_once(copy_of):
    folder = copy_of()
    brep = folder / "geometry.brep"
    brep.write_bytes(brep.read_bytes()[: brep.stat().st_size // 2])  # OCCT's reader loops forever on this
    t = time.monotonic()
    with pytest.raises(BrepError, match="truncated"):
        mesh_folder(folder)
    assert time.monotonic() - t < 30
    result = _cli("mesh", folder, "-o", folder / "out")
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert result.stderr.strip().splitlines()[-1].startswith("error: ") and "geometry.brep" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("text", [
    b"",
    b"hello\n",
    b"DBRep_DrawableShape\n\nCASCADE Topology V3, (c) Open Cascade\nLocations 0\nNot a surface table\n",
], ids=["empty", "not-brep", "sections-missing"])
def test_garbage_brep_is_refused_without_printing_it(copy_of, text):
    folder = copy_of()
    (folder / "geometry.brep").write_bytes(text)
    with pytest.raises(BrepError) as exc:
        mesh_folder(folder, isolated=False)
    assert "geometry.brep" in str(exc.value) and "\n" not in str(exc.value)


def test_a_damaged_shape_record_is_refused_and_nothing_reaches_stdout(copy_of, capfd):
    """Complete sections but a broken shape table: OCCT itself refuses it (and prints to fd 1)."""
    folder = copy_of()
    brep = folder / "geometry.brep"
    text = brep.read_text()
    head, tshapes = text.split("TShapes ", 1)
    brep.write_text(head + "TShapes " + tshapes.replace("Fa\n", "Xx\n", 1))
    with pytest.raises(BrepError):
        mesh_folder(folder)
    assert capfd.readouterr().out == ""


# --- the manifest --------------------------------------------------------------------------

@pytest.mark.parametrize("geometry", ["/etc/passwd", "../geometry.brep", "sub/geometry.brep", "..", ""])
def test_the_geometry_must_be_the_folders_own_file(copy_of, geometry):
    folder = copy_of(lambda m: m.update(geometry=geometry))
    with pytest.raises(manifest_mod.ManifestError, match="geometry"):
        mesh_folder(folder)


def test_a_geometry_symlink_out_of_the_folder_is_refused(copy_of, tmp_path):
    folder = copy_of()
    outside = tmp_path / "elsewhere.brep"
    shutil.move(folder / "geometry.brep", outside)
    (folder / "geometry.brep").symlink_to(outside)
    with pytest.raises(manifest_mod.ManifestError, match="outside the folder"):
        mesh_folder(folder)


def _all_plates_999(m):
    for f in m["faces"]:
        f["sources"] = [{"kind": "plate", "id": 999}]


def _move_centroid(m):
    m["faces"][10]["centroid"][2] += 50.0


def _scale_area(m):
    m["faces"][20]["area"] *= 1.5


def _drop_last_face(m):
    gone = m["faces"].pop()["index"]
    if m.get("step"):  # the STEP faces that were it go too
        m["step"]["faces"] = [f for f in m["step"]["faces"] if f["face"] != gone]


def _move_vertex(m):
    m["vertices"][7]["xyz"][0] += 3.0


def _stretch_edge(m):
    m["edges"][30]["length"] += 10.0


@pytest.mark.parametrize("edit, words", [
    (_all_plates_999, "plate 999"),
    (_move_centroid, "face 11: centroid"),
    (_scale_area, "face 21: area"),
    (_drop_last_face, lambda n_faces: f"{n_faces} faces, the manifest lists {n_faces - 1}"),
    (_move_vertex, "vertex 8"),
    (_stretch_edge, "edge 31: length"),
], ids=["plate-999", "centroid", "area", "face-count", "vertex", "edge-length"])
def test_a_manifest_that_does_not_describe_its_brep_is_refused(copy_of, deck, edit, words):
    if callable(words):  # the BREP's face count, whatever the repair makes of the deck
        words = words(len(json.loads((deck / "manifest.json").read_text())["faces"]))
    folder = copy_of(edit)
    with pytest.raises(GeometryMismatchError) as exc:
        mesh_folder(folder, isolated=False)
    assert words in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("field, value, words", [
    ("thickness", -5, "face 4: thickness -5"),
    ("thickness", 0, "face 4: thickness 0"),
    ("thickness", math.nan, "face 4: thickness nan"),
    ("thickness", "10", "face 4: thickness '10'"),
    ("target_size", math.inf, "face 4: target_size inf"),
    ("centroid", [1.0, 2.0], "face 4: centroid"),
    ("embedded_edges", [100000], "face 4: embedded_edges"),
    ("order", "first", "face 4: order"),
], ids=["negative", "zero", "nan", "text", "inf-size", "centroid", "embedded-edge", "order"])
def test_nonsense_manifest_values_are_refused_when_read(copy_of, field, value, words):
    folder = copy_of(lambda m: m["faces"][3].update({field: value}))
    with pytest.raises(manifest_mod.ManifestError) as exc:
        manifest_mod.read(folder / "manifest.json")
    assert words in str(exc.value)


def test_a_deeply_nested_manifest_is_refused(tmp_path):
    path = tmp_path / "manifest.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(manifest_mod.ManifestError, match="manifest"):
        manifest_mod.read(path)


def test_the_cli_refuses_untrusted_files_with_exit_2(copy_of):
    for name, edit in (("plates", _all_plates_999), ("negative", lambda m: m["faces"][3].update(thickness=-5)),
                       ("passwd", lambda m: m.update(geometry="/etc/passwd"))):
        folder = copy_of(edit, name)
        result = _cli("mesh", folder, "-o", folder / "out")
        assert result.returncode == 2, (name, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, result.stderr)
        assert not (folder / "out" / "mesh.msh").exists()


# --- the watchdog --------------------------------------------------------------------------

def test_a_crash_in_the_mesher_is_named_and_is_an_internal_failure(deck, tmp_path):
    from shipcad.errors import GeometryError
    from shipcad.meshing import MeshSettings, mesh_stage

    stages = []
    with pytest.raises(MesherCrashError, match=r"crashed \(SIGSEGV\) on geometry.brep"):
        mesh_folder(deck, backend="isolation_backends:segfault", progress=lambda s, f: stages.append(s))
    assert stages == ["about to crash"]
    with pytest.raises(GeometryError) as exc:
        mesh_stage(deck, tmp_path / "out", MeshSettings(backend="isolation_backends:segfault"))
    assert exc.value.exit_code == 1 and "SIGSEGV" in str(exc.value)
    assert not _children()


def test_a_hang_is_stopped_by_the_timeout(deck):
    t = time.monotonic()
    with pytest.raises(MeshTimeoutError, match="exceeded 3 s and was stopped"):
        mesh_folder(deck, backend="isolation_backends:hang", timeout=3)
    assert time.monotonic() - t < 20
    assert not _children()


def test_runaway_memory_is_stopped_by_the_cap(deck):
    with pytest.raises(MeshMemoryError, match=r"ran out of memory \(limit 4000 MB\)"):
        mesh_folder(deck, backend="isolation_backends:hog_memory", memory_limit_mb=4000)
    assert not _children()


@pytest.mark.parametrize("backend", ["hog_then_fail", "hog_then_crash"])
def test_a_failure_at_the_memory_cap_is_reported_as_memory(deck, backend):
    with pytest.raises(MeshMemoryError, match=r"ran out of memory \(limit 4000 MB\)"):
        mesh_folder(deck, backend=f"isolation_backends:{backend}", memory_limit_mb=4000)


def test_the_childs_stdout_never_reaches_ours(deck, capfd):
    with pytest.raises(Exception, match="noisy backend"):
        mesh_folder(deck, backend="isolation_backends:noisy")
    captured = capfd.readouterr()
    assert captured.out == ""


def test_an_exception_in_the_caller_kills_the_child(deck):
    seen = []

    def interrupt(stage, fraction):
        seen.extend(_children())
        if stage == "constraints":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        mesh_folder(deck, progress=interrupt)
    assert seen, "no child process was seen"
    assert not any(Path(f"/proc/{pid}").exists() for pid in seen)


def test_bad_input_errors_are_meshing_errors():
    """Callers catching MeshingError (the old contract) still catch the new refusals."""
    from mesher.backends import MeshingError

    for cls in (BrepError, GeometryMismatchError, MeshTimeoutError, MeshMemoryError, MesherCrashError):
        assert issubclass(cls, MeshingError)
    assert issubclass(BrepError, BadInputError) and issubclass(GeometryMismatchError, BadInputError)
    assert not issubclass(MesherCrashError, BadInputError)


@pytest.mark.parametrize("keyword, value", [("timeout", 0), ("timeout", -1), ("memory_limit_mb", -5),
                                            ("timeout", math.nan)])
def test_watchdog_settings_are_checked(deck, keyword, value):
    with pytest.raises(ValueError, match=keyword):
        mesh_folder(deck, **{keyword: value})
    assert not _children()
