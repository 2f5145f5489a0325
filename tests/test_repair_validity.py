"""The fuse's result is checked valid in a child while the repair describes it
(`shipcad.repair.validity`): the same files as checking it at once, and a verdict of no,
or a child that dies, still gives the repair it would have given."""
from __future__ import annotations

import os

import pytest

from shipcad import api
from shipcad.outputs import write_brep
from shipcad.repair import pipeline, validity

from conftest import FIXTURES, REFERENCE

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="the check goes to a forked child")


def _repair(name: str, tmp_path):
    model, _ = api.load(FIXTURES / f"{name}.json")
    repaired = pipeline.repair(model)
    brep = tmp_path / f"{name}-{len(list(tmp_path.iterdir()))}.brep"
    write_brep(brep, repaired.shape)
    return brep.read_bytes(), repaired.manifest.dumps(), repaired.report


@pytest.fixture(scope="module")
def at_once(tmp_path_factory):
    """The repair with its check made at once, here (the shape taken as under `APART_FROM_FACES`)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(validity, "APART_FROM_FACES", 10**9)
        return _repair("double_bottom", tmp_path_factory.mktemp("at_once"))


def _verdicts(monkeypatch) -> list:
    """The verdicts the repair makes (`check_meanwhile`'s), for the test to look at."""
    made = []
    original = validity.check_meanwhile

    def spy(shape, parallel=True, **more):
        made.append(original(shape, parallel, **more))
        return made[-1]

    monkeypatch.setattr(pipeline, "check_meanwhile", spy)
    return made


def _checked_apart(monkeypatch) -> list:
    """Every shape checked in a child; the verdicts made, for the test to look at."""
    monkeypatch.setattr(validity, "APART_FROM_FACES", 1)
    return _verdicts(monkeypatch)


def test_small_models_are_checked_at_once(monkeypatch, tmp_path, at_once):
    assert at_once[2]["valid"] is True and at_once[2]["fuse"]["runs"] == 1
    made = _verdicts(monkeypatch)
    brep, manifest, report = _repair("deck_panel", tmp_path)
    faces = report["counts"]["output"]["faces"]
    assert 0 < faces < validity.APART_FROM_FACES and report["valid"] is True
    assert len(made) == 1 and not made[0].apart and made[0].known is True


def test_checked_in_a_child_the_files_are_the_same(monkeypatch, tmp_path, at_once):
    made = _checked_apart(monkeypatch)
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert len(made) == 1 and made[0].apart and made[0].known is True
    assert made[0].pid == 0 and made[0].reader == -1  # heard and reaped
    assert (brep, manifest) == at_once[:2]
    assert report["valid"] is True and report["fuse"] == at_once[2]["fuse"]


def test_a_verdict_of_no_goes_on_as_the_check_at_once_would(monkeypatch, tmp_path, at_once):
    """The child says no: the repair goes on from that fuse as `fuse_until_valid` does
    after a failed check (the edges' tolerances looked at, the shape checked again here)
    and describes it again."""
    made = _checked_apart(monkeypatch)
    parent = os.getpid()
    real = validity.is_valid
    monkeypatch.setattr(validity, "is_valid", lambda shape, parallel=True, **more:
                        os.getpid() == parent and real(shape, parallel, **more))
    checked_here = []
    monkeypatch.setattr(pipeline, "is_valid", lambda shape, parallel=True: checked_here.append(1) or real(shape, parallel))
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert made[0].apart and made[0].known is False
    assert checked_here == [1]  # once more, here, after the tolerances were looked at
    assert (brep, manifest) == at_once[:2]
    assert report["valid"] is True and report["fuse"] == at_once[2]["fuse"]
    assert report["resources"]["repair.describe"]["history_freed"] is False  # described twice from them


def test_the_histories_are_freed_before_the_entries_once_the_result_is_valid(monkeypatch, tmp_path, at_once):
    """A valid result known by the time the description has traced the pieces through the
    fuse: the histories and the pieces' shapes are freed, and the files are those of a
    description that kept them to its end."""
    assert at_once[2]["resources"]["repair.describe"]["history_freed"] is True
    # the verdict known by then: reached at once (a child's may still be coming, and then they stay)
    monkeypatch.setattr(validity, "APART_FROM_FACES", 10**9)
    freed = []
    real = pipeline.let_go_once_valid

    def spy(fused, pieces):
        freed.append(real(fused, pieces))
        return freed[-1]

    monkeypatch.setattr(pipeline, "let_go_once_valid", spy)
    model, _ = api.load(FIXTURES / "double_bottom.json")
    repaired = pipeline.repair(model)
    assert freed == [True]
    brep = tmp_path / "kept.brep"
    monkeypatch.setattr(pipeline, "let_go_once_valid", lambda fused, pieces: False)
    _, manifest, report = _repair("double_bottom", tmp_path)
    assert report["resources"]["repair.describe"]["history_freed"] is False
    write_brep(brep, repaired.shape)
    assert (brep.read_bytes(), repaired.manifest.dumps()) == at_once[:2]
    assert manifest == at_once[1]


@pytest.mark.parametrize("regions", [None, 12], ids=["one_fuse", "by_regions"])
def test_a_history_freed_is_not_asked_again(monkeypatch, regions):
    # freed only once the verdict is known: reached at once here (double_bottom's 200 faces
    # and more are checked in a child, whose verdict may still be coming; they then stay)
    monkeypatch.setattr(validity, "APART_FROM_FACES", 10**9)
    model, _ = api.load(FIXTURES / "double_bottom.json")
    kept = {}
    real = pipeline.let_go_once_valid

    def spy(fused, pieces):
        kept["fused"], kept["pieces"] = fused, pieces
        return real(fused, pieces)

    monkeypatch.setattr(pipeline, "let_go_once_valid", spy)
    pipeline.repair(model, shapes_per_region=regions)
    fused, pieces = kept["fused"], kept["pieces"]
    assert type(fused).__name__ == ("RegionFuse" if regions else "FuseOutput")
    assert fused.let_go and all(p.shape is None and p.local is None for p in pieces)
    with pytest.raises(RuntimeError, match="let go"):
        fused.images(None, pieces[0])


def test_a_child_that_dies_unheard_leaves_the_check_to_this_process(monkeypatch, tmp_path, at_once):
    made = _checked_apart(monkeypatch)
    parent = os.getpid()
    real = validity.is_valid

    def dies_in_the_child(shape, parallel=True, **more):
        if os.getpid() != parent:
            os._exit(9)
        return real(shape, parallel, **more)

    monkeypatch.setattr(validity, "is_valid", dies_in_the_child)
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert made[0].apart and made[0].known is True and made[0].pid == 0
    assert (brep, manifest) == at_once[:2] and report["valid"] is True


def test_a_failing_description_ends_the_child(monkeypatch, tmp_path):
    made = _checked_apart(monkeypatch)

    def fails(*args, **kwargs):
        raise RuntimeError("describe failed")

    monkeypatch.setattr(pipeline, "describe", fails)
    with pytest.raises(RuntimeError, match="describe failed"):
        _repair("deck_panel", tmp_path)
    assert made[0].apart and made[0].pid == 0 and made[0].reader == -1
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)  # no child left behind


# A fuse by regions: its cells' results checked in children while it goes on
# (`validity.CellChecks`), the check after the fuse only of the faces they did not hold.

REGIONS = 12
"""Regions of a dozen shapes, so that the small fixture fuses by regions (several cells)."""


def _repair_by_regions(name: str, tmp_path):
    model, _ = api.load(FIXTURES / f"{name}.json")
    repaired = pipeline.repair(model, shapes_per_region=REGIONS)
    brep = tmp_path / f"{name}-{len(list(tmp_path.iterdir()))}.brep"
    write_brep(brep, repaired.shape)
    return brep.read_bytes(), repaired.manifest.dumps(), repaired.report, repaired.shape


@pytest.fixture(scope="module")
def by_regions_at_once(tmp_path_factory):
    """The regions' repair with every check made at once, here (no cell checked apart)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(validity, "room_to_fork", lambda: False)
        return _repair_by_regions("double_bottom", tmp_path_factory.mktemp("by_regions"))


def _cells_apart(monkeypatch) -> list:
    """`_checked_apart`, a child for each cell's result (batches of one face)."""
    monkeypatch.setattr(validity, "CELL_BATCH_FACES", 1)
    return _checked_apart(monkeypatch)


def _no_child_left() -> None:
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)


def _faces(shape) -> list:
    from OCP.TopAbs import TopAbs_FACE

    from shipcad.repair.fuse import shape_map

    faces = shape_map(shape, TopAbs_FACE)
    return [faces.FindKey(i) for i in range(1, faces.Extent() + 1)]


def test_cells_checked_during_the_fuse_give_the_same_files(monkeypatch, tmp_path, by_regions_at_once):
    made = _cells_apart(monkeypatch)
    cells = []
    monkeypatch.setattr(pipeline, "CellChecks", lambda: cells.append(validity.CellChecks()) or cells[-1])
    brep, manifest, report, shape = _repair_by_regions("double_bottom", tmp_path)
    assert report["fuse"]["cells_fused"] >= 2 and report["fuse"]["runs"] == 1
    assert (brep, manifest) == by_regions_at_once[:2]
    assert report["valid"] is True and made[0].known is True
    # the cells' checks held some of the result's faces, which the check after the fuse left out
    checked = cells[0].checked
    held = sum(checked.Contains(face) for face in _faces(shape))
    assert 0 < held < len(_faces(shape))
    assert report["fuse"]["faces_found_valid_in_cells"] == held
    assert by_regions_at_once[2]["fuse"]["faces_found_valid_in_cells"] == 0
    assert made[0].skip is checked and made[0].pid == 0
    _no_child_left()


def test_a_small_shape_is_checked_at_once_without_the_faces_its_cells_found_valid(monkeypatch, tmp_path,
                                                                                   by_regions_at_once):
    monkeypatch.setattr(validity, "CELL_BATCH_FACES", 1)
    monkeypatch.setattr(validity, "APART_FROM_FACES", 10**9)
    left_out = []
    real = validity.is_valid

    def here(shape, parallel=True, **more):
        if more.get("skip") is not None:
            left_out.append(more["skip"].Extent())
        return real(shape, parallel, **more)

    monkeypatch.setattr(validity, "is_valid", here)
    brep, manifest, report, shape = _repair_by_regions("double_bottom", tmp_path)
    assert len(left_out) == 1 and 0 < left_out[0]  # at once, here (the shape taken as under APART_FROM_FACES)
    assert (brep, manifest) == by_regions_at_once[:2] and report["valid"] is True
    _no_child_left()


def _repair_cells_faked(monkeypatch, tmp_path, in_a_cell) -> tuple:
    """The regions' repair, each cell's check in its child made by `in_a_cell(shape)`
    instead; the verdicts made, and what the repair gave."""
    made = _cells_apart(monkeypatch)
    parent = os.getpid()
    real_valid, real_settle = validity.is_valid, validity.CellChecks.settle
    fused = []  # set in this process once the fuse is done: a child forked before it checks a cell

    def faked(shape, parallel=True, **more):
        if os.getpid() != parent and not fused:
            return in_a_cell(shape)
        return real_valid(shape, parallel, **more)

    def settle(cells):
        fused.append(1)
        return real_settle(cells)

    monkeypatch.setattr(validity, "is_valid", faked)
    monkeypatch.setattr(validity.CellChecks, "settle", settle)
    return made, _repair_by_regions("double_bottom", tmp_path)


@pytest.mark.parametrize("in_a_cell", ["says no", "dies unheard", "does not end with the fuse"])
def test_the_faces_of_a_cell_not_found_valid_are_checked_after_the_fuse(monkeypatch, tmp_path, by_regions_at_once,
                                                                       in_a_cell):
    import time

    def check(shape):
        if in_a_cell == "says no":
            return False
        if in_a_cell == "dies unheard":
            os._exit(9)
        time.sleep(60)
        return True

    started = time.perf_counter()
    made, (brep, manifest, report, _) = _repair_cells_faked(monkeypatch, tmp_path, check)
    assert time.perf_counter() - started < 50  # a child still at work is stopped, not waited for
    assert [verdict.skip for verdict in made] == [None]  # no face left out: all checked after the fuse, and valid
    assert made[0].known is True and report["valid"] is True and report["fuse"]["runs"] == 1
    assert report["fuse"]["faces_found_valid_in_cells"] == 0
    assert (brep, manifest) == by_regions_at_once[:2]
    _no_child_left()


def test_the_check_after_the_fuse_saying_no_goes_on_as_before(monkeypatch, tmp_path, by_regions_at_once):
    """The check of the faces the cells did not find valid says no: the repair goes on from
    that fuse as after any failed check (`test_a_verdict_of_no_goes_on_as_the_check_at_once_would`)."""
    made = _cells_apart(monkeypatch)
    parent = os.getpid()
    real = validity.is_valid
    monkeypatch.setattr(validity, "is_valid", lambda shape, parallel=True, **more:
                        not (more.get("skip") is not None and os.getpid() != parent) and real(shape, parallel, **more))
    brep, manifest, report, _ = _repair_by_regions("double_bottom", tmp_path)
    assert made[0].known is False and made[0].skip is not None  # the check with the cells' faces left out said no
    assert (brep, manifest) == by_regions_at_once[:2] and report["valid"] is True
    _no_child_left()


def test_an_invalid_face_is_found_with_the_cells_faces_left_out(monkeypatch, tmp_path):
    """W1 fused by regions of 40 shapes holds an invalid face at first (an edge's tolerance
    a little short of what the fuse took as coincident), one the last fuse made. With the
    faces its cells found valid left out, the check still finds it, and the repair raises
    that edge's tolerance and gives the files it gives when every check is made at once.
    (A face a cell's check found invalid is never left out:
    `test_the_faces_of_a_cell_not_found_valid_are_checked_after_the_fuse`.)"""
    path = REFERENCE / "W1.json"
    if not path.exists():
        pytest.skip("../shared/reference is absent")

    def repaired():
        model, _ = api.load(path)
        result = pipeline.repair(model, shapes_per_region=40)
        brep = tmp_path / f"W1-{len(list(tmp_path.iterdir()))}.brep"
        write_brep(brep, result.shape)
        return brep.read_bytes(), result.manifest.dumps(), result.report

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(validity, "room_to_fork", lambda: False)
        at_once = repaired()
    made = _cells_apart(monkeypatch)
    apart = repaired()
    assert made[0].known is False and made[0].skip is not None and made[0].skip.Extent() > 0
    assert apart[2]["fuse"]["raised_edges"] and apart[2]["fuse"] == at_once[2]["fuse"]
    assert apart[2]["valid"] is True and apart[:2] == at_once[:2]
    _no_child_left()


def test_a_failing_last_fuse_leaves_no_cell_child(monkeypatch):
    from shipcad.errors import GeometryError
    from shipcad.repair import last_fuse

    _cells_apart(monkeypatch)
    flushed = []
    real_flush, real_fuse = validity.CellChecks.flush, last_fuse.general_fuse_shapes
    monkeypatch.setattr(validity.CellChecks, "flush", lambda self: (flushed.append(1), real_flush(self)))

    def last_fails(shapes, fuzzy, parallel=True, **more):
        if flushed:
            raise GeometryError("the last fuse failed")
        return real_fuse(shapes, fuzzy, parallel, **more)

    monkeypatch.setattr(last_fuse, "general_fuse_shapes", last_fails)
    model, _ = api.load(FIXTURES / "double_bottom.json")
    with pytest.raises(GeometryError, match="the last fuse failed"):
        pipeline.repair(model, shapes_per_region=REGIONS)
    assert flushed
    _no_child_left()


def test_faces_left_out_of_a_check_are_only_those_given():
    """`is_valid(skip=)`: a face found valid already is left out; any other is checked."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon
    from OCP.gp import gp_Pnt

    from shipcad.repair.fuse import compound, is_valid

    def face(corners):
        polygon = BRepBuilderAPI_MakePolygon()
        for x, y in corners:
            polygon.Add(gp_Pnt(x, y, 0))
        polygon.Close()
        return BRepBuilderAPI_MakeFace(polygon.Wire(), True).Face()

    crossed = face([(0, 0), (10, 10), (10, 0), (0, 10)])  # its outline crosses itself: invalid
    square = face([(20, 0), (30, 0), (30, 10), (20, 10)])
    both = compound([crossed, square])
    assert is_valid(square) and not is_valid(crossed) and not is_valid(both)
    assert not is_valid(both, skip=validity.shape_map(compound([square]), validity.TopAbs_FACE))
    assert is_valid(both, skip=validity.shape_map(compound([crossed]), validity.TopAbs_FACE))
