"""The repair's searches and the STEP's shell regrouping, made linear, give what the
straightforward code gave (issue 10 items 2 and 4): the grid of boxes answers as
testing every box does, the repair built with it is the one built testing every box,
and the STEP regrouped on its text is the file regrouped on the transferred model."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import FIXTURES
from shipcad.repair.box_index import BoxIndex


def _every_box(lows, highs, lo, hi) -> list[int]:
    return list(np.flatnonzero(np.all(highs >= lo, axis=1) & np.all(lows <= hi, axis=1)))


def test_the_grid_of_boxes_answers_as_testing_every_box():
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(0, 80)) if trial % 3 else 3000  # many boxes: small queries look at cells
        scale = float(rng.choice([1.0, 1000.0]))
        lows = rng.normal(size=(n, 3)) * scale
        highs = lows + np.abs(rng.normal(size=(n, 3))) * scale * float(rng.choice([0.0, 0.05, 3.0]))
        if rng.random() < 0.3:  # all in one plane, as a deck's plates are
            lows[:, 2] = highs[:, 2] = 0.0
        index = BoxIndex(lows, highs)
        for _ in range(25):
            lo = rng.normal(size=3) * scale * 1.5
            hi = lo + np.abs(rng.normal(size=3)) * scale * float(rng.choice([0.0, 0.5, 10.0]))
            assert list(index.near(lo, hi)) == _every_box(lows, highs, lo, hi)


def test_a_long_box_is_found_from_every_cell_it_crosses():
    """A girder web along the whole model among many small plates."""
    small = np.array([[x, y, 0.0] for x in range(0, 100, 5) for y in range(0, 100, 5)], dtype=float)
    lows = np.vstack([small, [[0.0, 50.0, -10.0]]])
    highs = np.vstack([small + [4.0, 4.0, 0.0], [[100.0, 50.0, 0.0]]])
    index = BoxIndex(lows, highs)
    for x in np.linspace(0.0, 100.0, 41):
        found = index.near(np.array([x, 49.5, -5.0]), np.array([x, 50.5, -5.0]))
        assert list(found) == [len(lows) - 1]


class _TestingEveryBox(BoxIndex):
    """The straightforward search the grid replaced."""

    def near(self, lo, hi):
        return np.array(_every_box(self.lows, self.highs, np.asarray(lo), np.asarray(hi)), dtype=np.int64)


@pytest.mark.parametrize("name", ["deck_panel_dirty", "double_bottom_dirty", "grid_4x4"])
def test_the_repair_with_the_grid_is_the_repair_testing_every_box(name, monkeypatch):
    """Snap, trims, crossings, web layouts and flange cuts through the grid, against the
    same steps with every search testing every box: the same fixes and the same layouts."""
    from dataclasses import replace

    from shipcad.api import load
    from shipcad.repair import box_index, pipeline, snap, webs
    from shipcad.repair.duplicates import merge_duplicates

    def steps():
        model, _ = load(FIXTURES / f"{name}.json")
        model, _ = merge_duplicates(model)
        model, fixes = snap.snap(model)
        model, _ = merge_duplicates(replace(model, duplicates=()))
        model, trims = snap.trim_overshoots(model, snap.overshoot_reach(model))
        vertices, crossings = snap.edge_crossings(model)
        pieces, layouts, _, _ = pipeline.build_pieces(model, vertices)
        cuts = [(p.entity, p.kind) for p in pieces if p.kind == "web_cut"]
        return [f.to_dict() for f in fixes + trims + crossings], layouts, cuts, model.points

    with_grid = steps()
    for module in (box_index, snap, webs):
        monkeypatch.setattr(module, "BoxIndex", _TestingEveryBox)
    every_box = steps()
    assert with_grid[0] == every_box[0]
    assert with_grid[1] == every_box[1]
    assert with_grid[2] == every_box[2]
    assert with_grid[3] == every_box[3]
    assert with_grid[1], "the fixture has webs"


@pytest.fixture(scope="module")
def repaired_shape(tmp_path_factory):
    from shipcad.api import load, repair

    cache = {}

    def get(name):
        if name not in cache:
            model, _ = load(FIXTURES / f"{name}.json")
            cache[name] = repair(model)
        return cache[name]

    return get


@pytest.mark.parametrize("name", ["deck_panel", "grid_4x4"])
def test_shells_regrouped_on_the_text_are_the_model_routes_bytes(name, repaired_shape, tmp_path, monkeypatch):
    from shipcad import exchange_step_text, outputs

    repaired = repaired_shape(name)
    taken = []
    real = exchange_step_text.regroup_shells

    def spy(*args):
        taken.append(real(*args))
        return taken[-1]

    monkeypatch.setattr(exchange_step_text, "regroup_shells", spy)
    on_text = tmp_path / "text.step"
    outputs.write_step(on_text, repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    assert taken == [True]

    monkeypatch.setattr(exchange_step_text, "regroup_shells", lambda *args: False)
    on_model = tmp_path / "model.step"
    outputs.write_step(on_model, repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    assert on_text.read_bytes() == on_model.read_bytes()
    assert len(re.findall(rb"= OPEN_SHELL\(", on_model.read_bytes())) > 1, "the model has junctions to split at"
    assert not list(tmp_path.glob(".*.tmp")), "no staging file is left behind"


def test_records_are_laid_out_as_the_step_writer_lays_them(repaired_shape, tmp_path, monkeypatch):
    """Every open shell and surface model the writer wrote (the model route), rewritten by
    `_record` from its references alone, is the same text: long lists wrapped at column
    72, a comma or the closing parentheses carried to the next line where they pass it."""
    from shipcad import exchange_step_text, outputs
    from shipcad.exchange_step_text import _record

    repaired = repaired_shape("grid_4x4")
    monkeypatch.setattr(exchange_step_text, "regroup_shells", lambda *args: False)
    path = tmp_path / "model.step"
    outputs.write_step(path, repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    text = path.read_bytes()
    records = list(re.finditer(rb"^#(\d+) = (OPEN_SHELL|SHELL_BASED_SURFACE_MODEL)\('',\(([^)]*)\)\s*\);\n", text, re.M))
    assert len(records) > 10
    wrapped = 0
    for found in records:
        refs = [int(r) for r in re.findall(rb"#(\d+)", found.group(3))]
        assert _record(int(found.group(1)), found.group(2).decode(), refs) == found.group(0)
        wrapped += found.group(0).count(b"\n") > 1
    assert wrapped, "some records run over several lines"


def test_a_file_laid_out_otherwise_is_left_to_the_model_route(tmp_path):
    from shipcad.exchange_step_text import regroup_shells

    source = tmp_path / "in.step"
    source.write_bytes(b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n"
                       b"#1 = SHELL_BASED_SURFACE_MODEL('',(#2,#3));\n"
                       b"#2 = OPEN_SHELL('',(#4));\n#3 = OPEN_SHELL('',(#5));\n"
                       b"#4 = ADVANCED_FACE('a',(#6),#7,.T.);\n#5 = ADVANCED_FACE('b',(#6),#7,.T.);\n"
                       b"ENDSEC;\nEND-ISO-10303-21;\n")
    out = tmp_path / "out.step"
    assert regroup_shells(source, out, [[[0]]], [["a"]]) is False  # two shells in one surface model
    assert not out.exists()


def test_opening_duplicates_by_cells_are_the_ones_found_comparing_every_pair():
    """A web's openings, some given twice within the tolerance (near cell borders too):
    the duplicates found comparing neighbouring cells only are those comparing all."""
    from dataclasses import replace

    from shipcad.api import load
    from shipcad.model import Opening
    from shipcad.repair.duplicates import _opening_duplicates, same_opening

    model, _ = load(FIXTURES / "deck_panel.json")
    web = next(p for p in model.plates.values() if p.kind == "web")
    rng = np.random.default_rng(11)
    tol = model.tolerance
    for _ in range(40):
        openings = []
        for _ in range(int(rng.integers(1, 30))):
            if openings and rng.random() < 0.4:
                o = openings[int(rng.integers(len(openings)))]
                shift = rng.uniform(-1.2, 1.2, size=2) * tol / np.sqrt(2)
                openings.append(replace(o, x=o.x + float(shift[0]), y=o.y + float(shift[1])))
            else:
                x, y = (float(v) * tol for v in rng.integers(0, 400, size=2))  # on cell borders
                openings.append(Opening(x=x, y=y, phi=0.0, a=float(rng.choice([0.0, 100.0])), b=0.0, r=30.0))
        plate = replace(web, openings=tuple(openings))
        kept, expected = [], []
        for k, o in enumerate(openings):
            first = next((j for j in kept if same_opening(openings[j], o, tol)), None)
            (kept.append(k) if first is None else expected.append((k, first)))
        got = _opening_duplicates(replace(model, plates={**model.plates, web.id: plate}), plate)
        assert [(f.dropped, int(f.duplicate.kept.rsplit(" ", 1)[1]) - 1) for f in got] == expected


def _side_crossings_one_by_one(c, segments, tolerance):
    """`webs.side_crossings` as it was, one segment at a time."""
    out = []
    length = min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3]))
    eps = tolerance / max(length, 1e-9)
    for t, (a, b) in ((0.0, (c[0], c[1])), (1.0, (c[3], c[2]))):
        lo, hi = np.minimum(a, b) - tolerance, np.maximum(a, b) + tolerance
        near = segments[np.all(segments.max(axis=1) >= lo, axis=1) & np.all(segments.min(axis=1) <= hi, axis=1)]
        d1 = b - a
        for p, q in near:
            d2 = q - p
            cross = np.cross(d1, d2)
            denominator = float(cross @ cross)
            if denominator <= 1e-12 * float(d1 @ d1) * float(d2 @ d2):
                continue
            r = p - a
            u = float(np.cross(r, d2) @ cross) / denominator
            v = float(np.cross(r, d1) @ cross) / denominator
            gap = np.linalg.norm((a + u * d1) - (p + v * d2))
            if gap <= tolerance and eps < u < 1 - eps and -eps <= v <= 1 + eps:
                out.append((round(u, 9), t))
    return out


def test_side_crossings_of_all_segments_at_once_are_those_one_by_one():
    """Bit for bit: the rounded positions decide where the fuse's vertices go."""
    from shipcad.repair.webs import segment_boxes, side_crossings

    rng = np.random.default_rng(5)
    found = 0
    for _ in range(1500):
        c = np.array([[0, 0, 0], [3000, 0, 0], [3000, 0, 400], [0, 0, 400]], float)
        c = c + rng.normal(size=(4, 3)) * float(rng.choice([0.0, 0.5]))
        k = int(rng.integers(0, 40))
        middle = rng.uniform([-100, -50, -20], [3100, 50, 420], size=(k, 3))
        middle[:, 2] = rng.choice([0.0, 400.0], size=k) + rng.normal(size=k) * float(rng.choice([0.0, 1.0]))
        half = rng.normal(size=(k, 3)) * 200
        half[rng.random(k) < 0.3, 1] = 0.0  # lying in the web's plane
        segments = np.stack([middle - half, middle + half], axis=1)
        if rng.random() < 0.2:  # one along the web's foot
            segments = np.vstack([segments, [[[0.0, 0.0, 0.0], [3000.0, 0.0, 0.0]]]])
        expected = _side_crossings_one_by_one(c, segments, 2.0)
        assert side_crossings(c, segments, 2.0) == expected
        assert side_crossings(c, segments, 2.0, segment_boxes(segments)) == expected
        found += len(expected)
    assert found > 1000


def test_one_query_in_python_floats_answers_as_the_arrays_do():
    """`near` works out a single query's cells in Python floats: the same cells, and so
    the same answer, as the arrays' way (`_near_arrays`), on the cells' borders, on
    boxes that only touch, past the model's ends, and for a box that is not finite."""
    rng = np.random.default_rng(11)
    lows = np.round(rng.uniform(0, 100, size=(400, 3)), 1)
    highs = lows + np.round(rng.uniform(0, 8, size=(400, 3)), 1)
    lows[::7, 2] = highs[::7, 2] = 5.0  # flat boxes, and points where a query meets them exactly
    index = BoxIndex(lows, highs)
    queries = [(lows[i], highs[i]) for i in range(0, 400, 3)]  # each box: touches itself exactly
    queries += [(highs[i], highs[i]) for i in range(0, 400, 5)]  # a corner: boxes that only touch
    edges = index.origin + index.side * np.arange(4)[:, None]  # on the cells' borders
    queries += [(e, e + index.side) for e in edges]
    queries += [(np.full(3, -50.0), np.full(3, -1.0)), (np.full(3, 200.0), np.full(3, 300.0)),
                (np.full(3, -1e300), np.full(3, 1e300)), (np.array([np.nan, 1.0, 1.0]), np.full(3, 50.0)),
                (np.array([-np.inf, 0.0, 0.0]), np.array([np.inf, 100.0, 100.0]))]
    queries += [(lo, lo + rng.uniform(0, 20, 3)) for lo in rng.uniform(-10, 110, size=(300, 3))]
    for lo, hi in queries:
        by_python = index.near(lo, hi)
        assert by_python.dtype == np.int64
        assert list(by_python) == list(index._near_arrays(np.asarray(lo), np.asarray(hi))), (lo, hi)
        assert list(by_python) == _every_box(lows, highs, lo, hi), (lo, hi)
    assert list(index.near(list(lows[0]), tuple(highs[0]))) == _every_box(lows, highs, lows[0], highs[0])
