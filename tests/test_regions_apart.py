"""The cells of a fuse by regions shared with a forked child
(`shipcad.repair.regions_apart`): the same BREP and manifest, byte for byte, whichever
process fused a cell; a packed cell answers as its fuse's history; a child that dies
leaves its cells to the repair; a cell whose fuse fails fails the repair as it did, the
first in the cells' order."""
from __future__ import annotations

import os

import pytest

from shipcad import api
from shipcad.errors import GeometryError
from shipcad.outputs import write_brep
from shipcad.repair import pipeline, regions_apart

from conftest import FIXTURES

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="the cells go to a forked child")

SHAPES_PER_REGION = 12
"""Small enough for the fixtures to fuse by regions of many cells."""


def _repair(path, tmp_path):
    model, _ = api.load(path)
    repaired = pipeline.repair(model, shapes_per_region=SHAPES_PER_REGION)
    assert repaired.report["fuse"]["cells_fused"] >= 4, repaired.report["fuse"]
    brep = tmp_path / f"{path.stem}-{len(list(tmp_path.iterdir()))}.brep"
    write_brep(brep, repaired.shape)
    return brep.read_bytes(), repaired.manifest.dumps()


def _here_only(monkeypatch):
    monkeypatch.setattr(regions_apart, "can_fork", lambda: False)


def _bytes_with_every_cell_here(path, monkeypatch, tmp_path):
    with monkeypatch.context() as here:
        _here_only(here)
        return _repair(path, tmp_path)


def _spy_on_the_child(monkeypatch, takes_all: bool) -> list:
    """The answers the parent heard from the child (which takes every cell if `takes_all`)."""
    heard = []
    results = regions_apart.CellsApart.results

    def spy(self):
        heard.append(results(self))
        return heard[-1]

    monkeypatch.setattr(regions_apart, "can_fork", lambda: True)  # whatever this machine's cores and memory
    if takes_all:
        monkeypatch.setattr(regions_apart.CellQueue, "take_front", lambda self: None)
    monkeypatch.setattr(regions_apart.CellsApart, "results", spy)
    return heard


@pytest.mark.parametrize("name", ["double_bottom_dirty", "grid_4x4", "warped_patch_dirty"])
@pytest.mark.parametrize("takes_all", [True, False])
def test_cells_fused_by_the_child_give_the_same_bytes(name, takes_all, monkeypatch, tmp_path):
    expected = _bytes_with_every_cell_here(FIXTURES / f"{name}.json", monkeypatch, tmp_path)
    heard = _spy_on_the_child(monkeypatch, takes_all)
    assert _repair(FIXTURES / f"{name}.json", tmp_path) == expected
    assert len(heard) == 1 and heard[0], heard
    assert all(isinstance(c, regions_apart.PackedCell) and c.failure is None for c in heard[0].values())


def test_a_packed_cell_answers_as_its_fuse():
    """Every vertex, edge and face of the arguments: the same images (by their points and
    orientations) from the unpacked cell as from the fuse's own history."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_VERTEX
    from OCP.TopoDS import TopoDS

    from shipcad.repair.fuse import WITH_HISTORY, all_sub_shapes, general_fuse_shapes, sub_shapes
    from shipcad.repair.regions import argument

    model, _ = api.load(FIXTURES / "double_bottom_dirty.json")
    pieces, *_ = pipeline.build_pieces(model)
    arguments = [argument(p, p.faces or [p.shape]) for p in pieces]
    fused = general_fuse_shapes(arguments, model.tolerance, parallel=False, store=False)
    result, history = regions_apart.unpack(regions_apart.pack(arguments, model.tolerance), arguments)

    def points(shape):
        return sorted(tuple(round(c, 9) for c in BRep_Tool.Pnt_s(TopoDS.Vertex_s(v)).Coord())
                      for v in sub_shapes(shape, TopAbs_VERTEX))

    def answer(images):
        return sorted((points(i), i.Orientation()) for i in images)

    met = all_sub_shapes(arguments)
    kinds = {"kept": 0, "modified": 0, "removed": 0}
    for place in range(1, met.Extent() + 1):
        for shape in (met.FindKey(place), met.FindKey(place).Reversed()):
            if shape.ShapeType() not in WITH_HISTORY:
                continue
            theirs, ours = fused.history.images(shape), history.images(shape)
            assert answer(ours) == answer(theirs)
            # made from places each time they are asked for: the same shapes, turned the same way
            again = history.images(shape)
            assert len(again) == len(ours)
            assert all(i.IsSame(j) and i.Orientation() == j.Orientation() for i, j in zip(ours, again))
            in_result = all_sub_shapes([result])
            assert all(in_result.Contains(i) for i in ours)
            kinds["removed" if not theirs else "kept" if theirs == [shape] else "modified"] += 1
    assert kinds["kept"] and kinds["modified"], kinds  # none of the fixtures' fuses removes a shape
    loose = sub_shapes(result, TopAbs_VERTEX)[0].Reversed()  # never met by this fuse: itself
    assert history.images(loose) == [loose]


def test_a_cell_let_go_of_its_maps_answers_the_same_shapes_again():
    """The repair frees a cell's maps of sub-shapes through the last fuse
    (`CellHistory.let_go_of_maps`); the next question maps them again and gets the very
    shapes it got before (the same places), turned the same way."""
    from shipcad.repair.fuse import WITH_HISTORY, all_sub_shapes
    from shipcad.repair.regions import argument

    model, _ = api.load(FIXTURES / "double_bottom_dirty.json")
    pieces, *_ = pipeline.build_pieces(model)
    arguments = [argument(p, p.faces or [p.shape]) for p in pieces]
    _, history = regions_apart.unpack(regions_apart.pack(arguments, model.tolerance), arguments)
    met = all_sub_shapes(arguments)
    asked = [s for s in (met.FindKey(k) for k in range(1, met.Extent() + 1)) if s.ShapeType() in WITH_HISTORY]
    before = [history.images(s) for s in asked]
    history.let_go_of_maps()
    assert history._met is None and history._places is None
    after = [history.images(s) for s in asked]
    assert sum(len(i) for i in before) > len(asked) // 2
    for first, again in zip(before, after):
        assert len(first) == len(again)
        assert all(i.IsSame(j) and i.Orientation() == j.Orientation() for i, j in zip(first, again))


def test_a_shape_removed_by_a_cell_has_no_image():
    """The table's third answer, on a packed cell told that one of its kept shapes was removed."""
    from dataclasses import replace

    from OCP.TopAbs import TopAbs_EDGE

    from shipcad.repair.fuse import all_sub_shapes, compound, sub_shapes

    model, _ = api.load(FIXTURES / "deck_panel.json")
    pieces, *_ = pipeline.build_pieces(model)
    arguments = [p.shape for p in pieces]
    packed = regions_apart.pack(arguments, model.tolerance)
    met = all_sub_shapes(arguments)
    (places, images) = packed.kept
    edge = next(k for k, place in enumerate(places) if met.FindKey(place).ShapeType() == TopAbs_EDGE)
    gone = met.FindKey(places[edge])
    told = replace(packed, kept=(places[:edge] + places[edge + 1:], images[:edge] + images[edge + 1:]),
                   removed=packed.removed + [places[edge]])
    _, history = regions_apart.unpack(told, arguments)
    _, as_packed = regions_apart.unpack(packed, arguments)
    assert history.images(gone) == [] and len(as_packed.images(gone)) == 1
    others = [e for e in sub_shapes(compound(arguments), TopAbs_EDGE) if not e.IsSame(gone)]
    assert all(len(history.images(e)) == len(as_packed.images(e)) >= 1 for e in others)


def test_a_child_that_dies_leaves_its_cells_here(monkeypatch, tmp_path):
    path = FIXTURES / "grid_4x4.json"
    expected = _bytes_with_every_cell_here(path, monkeypatch, tmp_path)
    parent = os.getpid()
    pack = regions_apart.pack

    def die(*args):
        if os.getpid() != parent:
            os._exit(9)
        import time

        time.sleep(0.3)  # so that the child surely takes a cell before the queue is empty
        return pack(*args)

    heard = _spy_on_the_child(monkeypatch, takes_all=False)
    monkeypatch.setattr(regions_apart, "pack", die)
    assert _repair(path, tmp_path) == expected
    assert heard == [None]


@pytest.mark.parametrize("takes_all", [False, True])
def test_a_cell_that_cannot_be_fused_fails_the_repair_first_in_order(takes_all, monkeypatch):
    import re

    from shipcad.repair.regions import box

    model, _ = api.load(FIXTURES / "grid_4x4.json")
    fuse = regions_apart.general_fuse_shapes
    seen = []

    def failing(arguments, *args, **kwargs):
        lo, _ = box(arguments[0])
        name = f"the cell at {lo[0]:.1f} {lo[1]:.1f} {lo[2]:.1f}"
        seen.append((name, len(arguments) % 2 == 1))
        if len(arguments) % 2:  # some of the cells, wherever they are in the order
            raise GeometryError(f"{name}: no fuse")
        return fuse(arguments, *args, **kwargs)

    with monkeypatch.context() as here:  # all here, in the cells' order
        _here_only(here)
        here.setattr(regions_apart, "general_fuse_shapes", failing)
        with pytest.raises(GeometryError):
            pipeline.repair(model, shapes_per_region=SHAPES_PER_REGION)
    failed = [name for name, fails in seen if fails]
    assert len(failed) >= 2 and len(failed) < len(seen), seen
    _spy_on_the_child(monkeypatch, takes_all)
    monkeypatch.setattr(regions_apart, "general_fuse_shapes", failing)
    with pytest.raises(GeometryError, match=rf"general fuse: {re.escape(failed[0])}: no fuse$"):
        pipeline.repair(model, shapes_per_region=SHAPES_PER_REGION)


def test_one_core_fuses_every_cell_here_with_the_same_bytes(monkeypatch, tmp_path):
    path = FIXTURES / "deck_panel_dirty.json"
    heard = _spy_on_the_child(monkeypatch, takes_all=True)
    with_child = _repair(path, tmp_path)
    assert len(heard) == 1 and heard[0]
    monkeypatch.undo()
    forked = []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    monkeypatch.setattr(regions_apart.CellsApart, "__init__", lambda self, *a: forked.append(a))
    assert not regions_apart.can_fork()
    assert _repair(path, tmp_path) == with_child and not forked


def test_the_queue_gives_each_cell_once_from_both_ends():
    queue = regions_apart.CellQueue([0, 1, 2, 3], shared=True)
    assert [queue.take_back(), queue.take_front(), queue.take_back(), queue.take_back()] == [3, 0, 2, 1]
    assert queue.take_front() is None and queue.taken() == 4 and queue.taken_from_back() == [1, 2, 3]
