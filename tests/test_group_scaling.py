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


def test_fresh_heap_runs_the_work_on_a_thread_of_its_own_and_gives_back_its_answer():
    import threading

    from mesher.resources import in_fresh_heap

    here = threading.get_ident()
    assert in_fresh_heap(lambda: (threading.get_ident() != here, [1, 2])) == (True, [1, 2])


@pytest.mark.parametrize("error", [ValueError("plate 17: no corner"), KeyboardInterrupt(), SystemExit(3)])
def test_fresh_heap_raises_what_the_work_raised_in_the_calling_thread(error):
    from mesher.resources import in_fresh_heap

    def work():
        raise error

    with pytest.raises(type(error)) as raised:
        in_fresh_heap(work)
    assert raised.value is error


def test_a_group_child_failing_in_its_fresh_heap_says_why_to_the_meshing_process():
    def work():
        raise RuntimeError("face 12: no boundary")

    reader, pid = groups._start_child(work)
    with pytest.raises(groups.MeshingError, match="the meshing of group 3 failed: RuntimeError: face 12: no boundary"):
        groups._receive(reader, pid, "group 3")
    reader.close()


def test_a_forked_childs_fresh_heap_is_an_arena_made_for_it_not_one_its_parent_used():
    """The parent's threads' arenas are free in a forked child; the work must not take one."""
    import ctypes
    import threading

    from mesher.resources import in_fresh_heap, malloc_arenas

    libc = ctypes.CDLL(None)
    libc.malloc.restype, libc.malloc.argtypes, libc.free.argtypes = ctypes.c_void_p, [ctypes.c_size_t], [ctypes.c_void_p]
    release, ready = threading.Event(), threading.Barrier(4)
    busy = [threading.Thread(target=lambda: (libc.free(libc.malloc(64)), ready.wait(), release.wait())) for _ in range(3)]
    for thread in busy:
        thread.start()
    ready.wait()
    try:
        if malloc_arenas() < 3:
            pytest.skip("not glibc's malloc (no arena per thread)")
    finally:
        release.set()
        for thread in busy:
            thread.join()
    reader, writer = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            before = malloc_arenas()
            during = in_fresh_heap(malloc_arenas)
            os.write(writer, b"%d %d" % (before, during))
        finally:
            os._exit(0)
    os.close(writer)
    with os.fdopen(reader, "rb") as answer:
        before, during = map(int, answer.read().split())
    os.waitpid(pid, 0)
    assert during == before + 1
