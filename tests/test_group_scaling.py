"""What keeps the face groups' step and the extract linear in the model (issue 10, item 4):
distinct values and rows by one sort (`grouping.unique_values`, `unique_rows`, what
np.unique gives), and the meshing process reaping its children once they have exited
while the next ones already run."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from conftest import child_pids  # noqa: E402
from mesher.engines.gmsh import groups  # noqa: E402
from mesher.grouping import unique_rows, unique_values  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402


@pytest.mark.parametrize("dtype", [np.int64, np.int32, np.uint64, np.float64])
@pytest.mark.parametrize("size", [0, 1, 2, 7, 1000, 50_000])
def test_unique_values_and_rows_are_what_numpy_gives(dtype, size):
    rng = np.random.default_rng(size)
    low = 0 if dtype == np.uint64 else -40
    values = rng.integers(low, 40, size).astype(dtype)
    assert_same(unique_values(values), np.unique(values))
    assert_same(unique_values(values.reshape(-1, 1)), np.unique(values.reshape(-1, 1)))  # flattened, as numpy
    for width in (1, 2, 3):
        rows = rng.integers(low, 6, (size, width)).astype(dtype)
        assert_same(unique_rows(rows), np.unique(rows, axis=0))


def assert_same(mine: np.ndarray, numpys: np.ndarray) -> None:
    assert mine.dtype == numpys.dtype and mine.shape == numpys.shape and mine.tobytes() == numpys.tobytes()


def test_unique_rows_refuses_a_flat_array():
    with pytest.raises(ValueError, match="2-D"):
        unique_rows(np.arange(4))


@pytest.mark.skipif(not groups.can_fork(), reason="face groups need fork (Linux)")
@pytest.mark.parametrize("jobs", [1, 2])
def test_every_group_child_is_reaped_and_the_mesh_is_the_same(repaired, monkeypatch, jobs):
    """Children whose results are read are reaped once they have exited, not waited for
    before the next starts: none is left behind, living or not, and the mesh is the same
    bytes whatever `jobs` is (many groups of a few faces, each in a model of its own)."""
    from mesher.engines.gmsh import group_model

    monkeypatch.setattr(groups, "MIN_FACES_PER_GROUP", 6)
    monkeypatch.setattr(groups, "STRUCTURED_GROUP_FACTOR", 1)  # the structured faces in groups as small
    monkeypatch.setattr(group_model, "OWN_MODEL_FACES", 0)
    in_groups = {"transfinite_here": 0}  # the structured faces on planes in groups too, not meshed in this process
    folder = repaired("deck_panel")
    before = set(child_pids(os.getpid()))
    result = mesh_folder(folder, isolated=False, jobs=jobs, extra=in_groups)
    assert result.stats["face_groups"] >= 6 and result.stats["jobs"] == jobs
    assert set(child_pids(os.getpid())) <= before
    reference = mesh_folder(folder, isolated=False, jobs=1, extra=in_groups) if jobs > 1 else result
    for name in ("nodes", "quads", "trias", "beams", "quad_face"):
        assert getattr(result.mesh, name).tobytes() == getattr(reference.mesh, name).tobytes(), name
