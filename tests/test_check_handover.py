"""The geometry check leaves the gmsh model it read to the gmsh engine, which then does
not read the BREP again (`mesher.engines.gmsh.session.take_kept`): the mesh must be the
one a fresh reading gives, and a model left for another file, or after a failed check,
must not stay behind."""
from __future__ import annotations

import os

import numpy as np
import pytest

from mesher import manifest as manifest_mod
from mesher.engines.base import GeometryMismatchError
from mesher.engines.gmsh import session
from mesher.geometry_check import check_brep
from mesher.run import mesh_folder


@pytest.fixture(scope="module")
def warped(repaired):
    """A repaired warped_patch: its warped faces need gmsh in the check."""
    return repaired("warped_patch")


def _gmsh_models() -> list[str]:
    import gmsh

    return list(gmsh.model.list()) if gmsh.isInitialized() else []


def test_the_engine_takes_over_the_checks_model_and_meshes_as_from_a_fresh_reading(warped, monkeypatch):
    readings = []
    real = session.import_shapes

    def counted(*args, **kwargs):
        readings.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(session, "import_shapes", counted)
    kept = mesh_folder(warped, isolated=False)  # check (reads), then the engine (takes it over)
    assert len(readings) == 1
    assert session._kept is None and not {"geometry-check", "mesher"} & set(_gmsh_models())

    monkeypatch.setattr("mesher.isolated.meshes_with_gmsh", lambda name: False)
    readings.clear()
    fresh = mesh_folder(warped, isolated=False)  # the check's model removed, the engine reads again
    assert len(readings) == 2
    assert np.array_equal(kept.mesh.nodes, fresh.mesh.nodes)
    assert np.array_equal(kept.mesh.quads, fresh.mesh.quads)
    assert np.array_equal(kept.mesh.trias, fresh.mesh.trias)


def test_a_model_left_for_a_file_since_changed_is_dropped_and_the_file_read_again(warped, tmp_path):
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(warped, folder)
    brep = folder / "geometry.brep"
    manifest = manifest_mod.read(folder / "manifest.json")
    assert check_brep(brep, manifest, keep_gmsh_model=True) == "writer"
    assert session._kept is not None and "geometry-check" in _gmsh_models()
    status = brep.stat()
    os.utime(brep, ns=(status.st_atime_ns, status.st_mtime_ns + 1_000_000_000))
    with session.Session():
        session.import_brep(brep)
        import gmsh

        assert "geometry-check" not in gmsh.model.list() and gmsh.model.getCurrent() == "mesher"
        assert len(gmsh.model.getEntities(2)) == len(manifest.faces)
    assert session._kept is None and not {"geometry-check", "mesher"} & set(_gmsh_models())


def test_a_failed_check_leaves_no_model_behind(warped, tmp_path):
    import json
    import shutil

    folder = tmp_path / "bad"
    shutil.copytree(warped, folder)
    data = json.loads((folder / "manifest.json").read_text())
    data["faces"][0]["area"] = data["faces"][0]["area"] * 2 + 1000.0
    (folder / "manifest.json").write_text(json.dumps(data))
    manifest = manifest_mod.read(folder / "manifest.json")
    with pytest.raises(GeometryMismatchError):
        check_brep(folder / "geometry.brep", manifest, keep_gmsh_model=True)
    assert session._kept is None and not {"geometry-check", "mesher"} & set(_gmsh_models())
