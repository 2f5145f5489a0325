"""The fuse's own history and its check by batches (shipcad/repair/fuse.py, issue 10 item 4).

`FuseHistory` reads what became of each shape from the builder's images instead of
OCCT's history (which also lists generated shapes, quadratic in the size of one fuse):
it must answer as OCCT's history does for every argument and sub-shape of a real
model's fuse. `is_valid` checks a batch of faces at a time: it must give the whole
analyzer's verdict, an invalid face among many valid ones included.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from OCP.BOPAlgo import BOPAlgo_Builder
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.gp import gp_Pnt
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
from OCP.TopExp import TopExp
from OCP.TopTools import TopTools_IndexedMapOfShape

from shipcad.api import load
from shipcad.repair.faces import edge, vertex
from shipcad.repair.fuse import compound, general_fuse_shapes, is_valid, shape_map, to_list

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"


def occt_images(history, shape):
    """What OCCT's own history (`BRepTools_History`) says `shape` became."""
    if history.IsRemoved(shape):
        return []
    modified = history.Modified(shape)
    return [shape] if modified.Size() == 0 else to_list(modified)


def _pieces(path: Path):
    """The repair's fuse arguments (its snap and build steps) and its fuzzy value."""
    from dataclasses import replace

    from shipcad.repair import pipeline
    from shipcad.repair.duplicates import merge_duplicates
    from shipcad.repair.snap import edge_crossings, overshoot_reach, snap, trim_overshoots

    model, _ = load(path)
    model, _ = merge_duplicates(model)
    model, _ = snap(model)
    model, _ = merge_duplicates(replace(model, duplicates=()))
    model, _ = trim_overshoots(model, overshoot_reach(model))
    vertices, _ = edge_crossings(model)
    pieces, _, _, _ = pipeline.build_pieces(model, vertices)
    return pieces, model.tolerance


def _occt_fuse(shapes, fuzzy):
    builder = BOPAlgo_Builder()
    for shape in shapes:
        builder.AddArgument(shape)
    builder.SetFuzzyValue(fuzzy)
    builder.SetNonDestructive(True)
    builder.SetRunParallel(False)
    builder.SetUseOBB(True)
    builder.SetToFillHistory(True)
    builder.Perform()
    assert not builder.HasErrors()
    return builder.Shape(), builder.History()


def _answers_as_occt(shapes, fuzzy) -> int:
    """Every argument's and sub-shape's images, both orientations asked: as result
    indices (each fuse numbers its own result; both fuses are the same), with the
    orientation for the arguments themselves. Returns the number of questions."""
    ours = general_fuse_shapes(shapes, fuzzy, parallel=False)
    result, history = _occt_fuse(shapes, fuzzy)
    our_result, occt_result = TopTools_IndexedMapOfShape(), TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(ours.result, our_result)
    TopExp.MapShapes_s(result, occt_result)
    assert our_result.Extent() == occt_result.Extent()
    arguments = TopTools_IndexedMapOfShape()
    for shape in shapes:
        arguments.Add(shape)
    everything = TopTools_IndexedMapOfShape()
    for shape in shapes:
        TopExp.MapShapes_s(shape, everything)
    asked = 0
    for i in range(1, everything.Extent() + 1):
        shape = everything.FindKey(i)
        if shape.ShapeType() not in (TopAbs_FACE, TopAbs_EDGE, TopAbs_VERTEX):
            continue
        for asked_as in (shape, shape.Reversed()):
            turned = arguments.Contains(asked_as)
            mine = [(our_result.FindIndex(s), s.Orientation() if turned else None) for s in ours.images(asked_as)]
            theirs = [(occt_result.FindIndex(s), s.Orientation() if turned else None)
                      for s in occt_images(history, asked_as)]
            assert mine == theirs, (shape.ShapeType(), i)
            assert all(index > 0 for index, _ in mine)
            asked += 1
    return asked


def test_the_history_answers_as_occts_on_crossing_plates_rods_and_points():
    """Two crossing plates, a rod across both, a rod off them, a point on one: split,
    merged, kept and reversed shapes (the second plate is given reversed)."""
    def square(x0, y0, z0, size, normal_axis):
        corners = []
        for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
            p = [x0, y0, z0]
            axes = [k for k in range(3) if k != normal_axis]
            p[axes[0]] += a * size
            p[axes[1]] += b * size
            corners.append(gp_Pnt(*p))
        polygon = BRepBuilderAPI_MakePolygon(*corners, True)
        return BRepBuilderAPI_MakeFace(polygon.Wire(), True).Face()

    deck = square(0, 0, 0, 1000, 2)
    web = square(500, 0, -300, 600, 0).Reversed()
    shapes = [deck, web, edge((0, 250, 0), (1000, 250, 0)), edge((0, 0, 500), (100, 0, 500)),
              vertex((250, 750, 0.5))]
    assert _answers_as_occt(shapes, 2.0) >= 50


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom_dirty", "warped_patch"])
def test_the_history_answers_as_occts_on_fixtures(name):
    pieces, fuzzy = _pieces(ROOT / "fixtures" / f"{name}.json")
    assert _answers_as_occt([p.shape for p in pieces], fuzzy) > 500


@pytest.mark.parametrize("name", ["G1", "W1"])
def test_the_history_answers_as_occts_on_reference(name):
    path = REFERENCE / f"{name}.json"
    if not path.exists():
        pytest.skip("../shared/reference is absent")
    pieces, fuzzy = _pieces(path)
    assert _answers_as_occt([p.shape for p in pieces], fuzzy) > 2000


def _bow_tie(x: float):
    """A planar face whose outline crosses itself: BRepCheck finds it invalid."""
    polygon = BRepBuilderAPI_MakePolygon(gp_Pnt(x, 0, 0), gp_Pnt(x + 10, 10, 0), gp_Pnt(x + 10, 0, 0),
                                         gp_Pnt(x, 10, 0), True)
    return BRepBuilderAPI_MakeFace(polygon.Wire(), True).Face()


def _squares(count: int):
    faces = []
    for k in range(count):
        polygon = BRepBuilderAPI_MakePolygon(gp_Pnt(20 * k, 0, 0), gp_Pnt(20 * k + 10, 0, 0),
                                             gp_Pnt(20 * k + 10, 10, 0), gp_Pnt(20 * k, 10, 0), True)
        faces.append(BRepBuilderAPI_MakeFace(polygon.Wire(), True).Face())
    return faces


def test_the_check_by_batches_gives_the_whole_analyzers_verdict():
    pieces, fuzzy = _pieces(ROOT / "fixtures" / "deck_panel.json")
    fused = general_fuse_shapes([p.shape for p in pieces], fuzzy)
    assert shape_map(fused.result, TopAbs_FACE).Extent() > 30
    assert BRepCheck_Analyzer(fused.result).IsValid()
    assert is_valid(fused.result, faces_per_check=7) and is_valid(fused.result, parallel=False)

    free = [edge((0, 50, 0), (100, 50, 0)), vertex((5, 5, 5))]
    for place in (0, 11, 24):  # first batch, a middle one, the last
        faces = _squares(25)
        faces[place] = _bow_tie(20 * place)
        shape = compound(faces + free)
        assert not BRepCheck_Analyzer(shape).IsValid()
        assert not is_valid(shape, faces_per_check=4), place
    valid = compound(_squares(25) + free)
    assert BRepCheck_Analyzer(valid).IsValid() and is_valid(valid, faces_per_check=4)


@pytest.mark.parametrize("size", [0, 1, 2, 3, 5])
def test_to_list_keeps_every_shape_in_order(size):
    """Lists of one or two shapes are read from both ends, longer ones walked: the same
    shapes, in the list's order, as the walk gives."""
    from OCP.TopTools import TopTools_ListOfShape

    shapes = TopTools_ListOfShape()
    made = [vertex((float(k), 0.0, 0.0)) for k in range(size)]
    for v in made:
        shapes.Append(v)
    got = to_list(shapes)
    assert len(got) == size and all(a.IsEqual(b) for a, b in zip(got, made))
    assert shapes.Size() == size  # the list itself is left as it was
