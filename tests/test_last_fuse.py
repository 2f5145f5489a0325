"""The last fuse of a fuse by regions given only what can meet there
(`shipcad.repair.last_fuse`): the same result, byte for byte, and the same answers as
the fuse of the whole cells; which shapes count as near; a cell nothing comes near, as
it was."""
from __future__ import annotations

import numpy as np
import pytest
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeFace
from OCP.gp import gp_Pln, gp_Pnt
from OCP.TopAbs import TopAbs_COMPOUND, TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
from OCP.TopTools import TopTools_MapOfShape

from shipcad import api
from shipcad.outputs import write_brep
from shipcad.repair import last_fuse, pipeline, regions
from shipcad.repair.fuse import all_sub_shapes, children, compound, general_fuse_shapes, shape_map

from conftest import FIXTURES

SHAPES_PER_REGION = 40
"""Cells of a few dozen shapes: the fixtures fuse by regions, and each cell has an inside
that no other cell comes near."""


def _leaves(shape) -> list:
    """The faces, edges and vertices under a shape's compounds, in order."""
    out = []

    def walk(s):
        if s.ShapeType() == TopAbs_COMPOUND:
            for child in children(s):
                walk(child)
        else:
            out.append(s)

    walk(shape)
    return out


def _spy(monkeypatch) -> list:
    calls = []
    real = regions.last_fuse

    def spy(cell_results, near_parts, longer, fuzzy, parallel=True):
        out = real(cell_results, near_parts, longer, fuzzy, parallel)
        calls.append((cell_results, near_parts, longer, fuzzy, out))
        return out

    monkeypatch.setattr(regions, "last_fuse", spy)
    return calls


def _places(result, images) -> list[tuple[int, int]]:
    found = all_sub_shapes([result])
    return [(found.FindIndex(image), int(image.Orientation())) for image in images]


@pytest.mark.parametrize("name", ["double_bottom_dirty", "grid_4x4", "warped_patch_dirty"])
def test_the_near_parts_give_the_whole_cells_result_and_answers(name, monkeypatch, tmp_path):
    calls = _spy(monkeypatch)
    model, _ = api.load(FIXTURES / f"{name}.json")
    pipeline.repair(model, shapes_per_region=SHAPES_PER_REGION)
    assert len(calls) == 1
    cell_results, near_parts, longer, fuzzy, ours = calls[0]
    given = sum(len(p.shapes) for p in near_parts)
    every = sum(len(_leaves(r)) for r in cell_results)
    assert len(cell_results) >= 4 and 0 < given < every, (len(cell_results), given, every)
    assert "last_fuse" not in ours.info  # not the fallback to the whole cells

    whole = general_fuse_shapes(cell_results + longer, fuzzy, store=False)
    write_brep(tmp_path / "ours.brep", ours.result)
    write_brep(tmp_path / "whole.brep", whole.result)
    assert (tmp_path / "ours.brep").read_bytes() == (tmp_path / "whole.brep").read_bytes()

    asked = all_sub_shapes(cell_results + longer)
    for i in range(1, asked.Extent() + 1):
        shape = asked.FindKey(i)
        if shape.ShapeType() in (TopAbs_VERTEX, TopAbs_EDGE, TopAbs_FACE):
            assert (_places(ours.result, ours.images(shape)) == _places(whole.result, whole.images(shape))), i


def test_a_large_model_gives_the_last_fuse_its_near_parts_only(tmp_path):
    model, _ = api.load(FIXTURES / "grid_4x4.json")
    repaired = pipeline.repair(model, shapes_per_region=SHAPES_PER_REGION)
    fuse = repaired.report["fuse"]
    assert 0 < fuse["last_fuse_shapes"] < shape_map(repaired.shape, TopAbs_FACE).Extent(), fuse


def _boxes(*rows) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(-1, 6)


def test_near_others_flags_the_boxes_another_cell_or_a_longer_piece_comes_near():
    cells = {
        (0, 0): _boxes([0, 0, 0, 10, 10, 0], [95, 0, 0, 99, 10, 0], [40, 40, 0, 50, 50, 0]),
        (1, 0): _boxes([103, 0, 0, 110, 10, 0], [150, 0, 0, 160, 10, 0]),
    }
    longer = _boxes([0, 45, 0, 200, 45, 0])  # a rod across both cells
    near = last_fuse.near_others(cells, longer, near=8.0)
    # 95-99 and 103-110 are 4 apart (within 8); the box at 40-50 is under the rod
    assert near[(0, 0)].tolist() == [False, True, True]
    assert near[(1, 0)].tolist() == [True, False]
    far = last_fuse.near_others(cells, longer, near=3.0)
    assert far[(0, 0)].tolist() == [False, False, True] and far[(1, 0)].tolist() == [False, False]
    alone = last_fuse.near_others({(0, 0): cells[(0, 0)]}, np.zeros((0, 6)), near=8.0)
    assert alone[(0, 0)].tolist() == [False, False, False]


def _square(x0, y0, side=10.0):
    return BRepBuilderAPI_MakeFace(gp_Pln(), x0, x0 + side, y0, y0 + side).Face()


def _edge(p, q):
    return BRepBuilderAPI_MakeEdge(gp_Pnt(*p), gp_Pnt(*q)).Edge()


def test_a_cell_nothing_comes_near_goes_into_the_result_as_it_was(tmp_path):
    near_cell = general_fuse_shapes([_square(0, 0), _square(10, 0)], 0.01, store=False).result
    far_cell = general_fuse_shapes([_square(100, 0), _square(110, 0)], 0.01, store=False).result
    rod = _edge((5, 5, 0), (5, 50, 0))  # crosses the first cell only
    near_map = TopTools_MapOfShape()
    for leaf in _leaves(near_cell):
        near_map.Add(leaf)
    parts = [last_fuse.near_part(near_cell, near_map), last_fuse.near_part(far_cell, TopTools_MapOfShape())]
    assert len(parts[0].shapes) == 2 and parts[1].shapes == []

    ours = last_fuse.last_fuse([near_cell, far_cell], parts, [rod], 0.01, parallel=False)
    whole = general_fuse_shapes([near_cell, far_cell, rod], 0.01, parallel=False, store=False)
    held = children(ours.result)
    assert held[-1].IsEqual(far_cell)  # the far cell itself, not a copy
    assert [c.ShapeType() for c in held] == [c.ShapeType() for c in children(whole.result)]
    assert shape_map(ours.result, TopAbs_EDGE).Extent() == shape_map(whole.result, TopAbs_EDGE).Extent() > 8
    write_brep(tmp_path / "ours.brep", ours.result)
    write_brep(tmp_path / "whole.brep", whole.result)
    assert (tmp_path / "ours.brep").read_bytes() == (tmp_path / "whole.brep").read_bytes()


def test_arguments_go_in_the_kinds_order_of_a_general_fuse():
    face, edge = _square(0, 0), _edge((0, 0, 1), (1, 0, 1))
    cell = compound([_square(50, 0)])
    ordered = last_fuse.in_kinds_order([cell, face, edge])
    assert [a.ShapeType() for a in ordered] == [TopAbs_EDGE, TopAbs_FACE, TopAbs_COMPOUND]
    fused = general_fuse_shapes([cell, face, edge], 0.01, store=False)
    assert [c.ShapeType() for c in children(fused.result)] == [a.ShapeType() for a in ordered]
