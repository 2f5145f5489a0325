"""The build step's searches, made linear, give what the straightforward code gave
(issue 10 item 4): the webs' alignment looking at the webs near each one is the
alignment testing every web, and the cuts placed through sorted positions are the
cuts placed comparing each with all the others."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import FIXTURES, REFERENCE
from shipcad.repair.box_index import BoxIndex
from shipcad.repair.webs import CUT_MARGIN, WebLayout, junction_cuts


class _TestingEveryBox(BoxIndex):
    def near(self, lo, hi):
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        return np.flatnonzero(np.all(self.highs >= lo, axis=1) & np.all(self.lows <= hi, axis=1))


def _cuts_comparing_every_pair(lay: WebLayout, contacts, junctions, tolerance: float) -> tuple[float, ...]:
    """`junction_cuts` as it was written first: every candidate against every cut."""
    length = max(lay.length, 1e-9)
    strip = lay.strip_height
    margin = min_gap = CUT_MARGIN * strip / length
    eps_t = max(tolerance / max(lay.height, 1e-9), 1e-6)
    keep_out = [(lo - lay.gap * lay.height / length - min_gap, hi + lay.gap * lay.height / length + min_gap)
                for lo, hi, _, _ in lay.hole_spans]
    taken = [0.0, 1.0] + list(lay.stiffeners)
    out = []

    def accept(s, end_gap=min_gap):
        if not end_gap <= s <= 1 - end_gap or any(lo <= s <= hi for lo, hi in keep_out):
            return True
        if any(abs(s - x) <= 1e-9 for x in taken):
            return True
        if all(abs(s - x) >= min_gap - 1e-9 for x in taken[2:]) and min(s, 1 - s) >= end_gap - 1e-9:
            taken.append(s)
            out.append(round(float(s), 9))
            return True
        return False

    crowded = []
    for s, t in sorted(contacts):
        if (t <= eps_t or t >= 1 - eps_t) and not accept(s, 0.5 * strip / length):
            crowded.append(s)
    inner = sorted([s for s, t in contacts if eps_t < t < 1 - eps_t] + list(junctions) + crowded)
    clusters = []
    for s in inner:
        if clusters and s - clusters[-1][1] <= 2 * margin:
            clusters[-1][1] = s
        else:
            clusters.append([s, s])
    for lo, hi in clusters:
        if not any(lo - 2 * margin <= x <= lo - min_gap for x in taken):
            accept(lo - margin)
        if not any(hi + min_gap <= x <= hi + 2 * margin for x in taken):
            accept(hi + margin)
    return tuple(sorted(out))


def test_cuts_through_sorted_positions_are_the_cuts_comparing_every_pair():
    rng = np.random.default_rng(10)
    kept = 0
    for trial in range(400):
        length = float(rng.choice([2000.0, 20000.0, 70000.0]))  # a frame web .. a girder along the model
        lay = WebLayout((0.25, 0.5, 0.75), (), True, 400.0, length=length, gap=float(rng.choice([0.0, 0.03])))
        holes = int(rng.integers(0, 30))
        starts = np.sort(rng.random(holes))
        spans = tuple((float(a), float(min(a + rng.random() * 0.02, 1.0)), 0.3, 0.7) for a in starts)
        stiffeners = tuple(sorted({round(float(x), 9) for x in rng.random(int(rng.integers(0, 60)))}))
        lay = replace(lay, hole_spans=spans, stiffeners=stiffeners)
        # positions on a coarse lattice too, so that candidates land exactly on cuts and stiffeners
        lattice = np.round(rng.integers(0, 200, size=int(rng.integers(0, 80))) / 200, 9)
        ts = rng.choice([0.0, 1.0, 0.5, 1e-7, 0.2], size=len(lattice))
        contacts = tuple(sorted((float(s), float(t)) for s, t in zip(lattice, ts)))
        junctions = [float(x) for x in np.round(rng.random(int(rng.integers(0, 40))), 9)]
        if trial % 4 == 0:
            junctions += [float(s) for s in stiffeners[:5]]
        expected = _cuts_comparing_every_pair(lay, contacts, junctions, 2.0)
        assert junction_cuts(lay, contacts, junctions, 2.0) == expected
        kept += len(expected)
    assert kept > 1000, "the trials place cuts"


def _model(name, folder):
    import json

    from fixtures.generators import grid_structure
    from shipcad.api import load

    if name == "grid_6x6":
        path = folder / "grid_6x6.json"
        path.write_text(json.dumps(grid_structure(6, 6)))
    elif name == "W1":
        path = REFERENCE / "W1.json"
        if not path.exists():
            pytest.skip("../shared/reference is absent")
    else:
        path = FIXTURES / f"{name}.json"
    return load(path)[0]


def _layouts(model):
    from shipcad.repair import pipeline
    from shipcad.repair.duplicates import merge_duplicates
    from shipcad.repair.snap import edge_crossings, snap

    model, _ = merge_duplicates(model)
    model, _ = snap(model)
    vertices, _ = edge_crossings(model)
    pieces, layouts, _, _ = pipeline.build_pieces(model, vertices)
    return layouts, [(p.entity, p.kind) for p in pieces if p.kind == "web_cut"]


@pytest.mark.parametrize("name", ["grid_6x6", "deck_panel_dirty", "double_bottom", "grid_4x4", "W1"])
def test_the_alignment_looking_near_each_web_is_the_one_testing_every_web(name, tmp_path, monkeypatch):
    """Partners, crossings and junctions found through the webs' boxes, against the same
    steps with every web tested: the same layouts (strips, bends, knots, cuts) and cuts
    across the flanges."""
    from shipcad.repair import alignment, webs

    model = _model(name, tmp_path)
    near, near_cuts = _layouts(model)
    monkeypatch.setattr(alignment, "BoxIndex", _TestingEveryBox)
    monkeypatch.setattr(webs, "_Positions", _ScanningPositions)
    every, every_cuts = _layouts(model)
    assert near == every
    assert near_cuts == every_cuts
    assert any(lay.cuts or lay.aligned_with for lay in near.values()), "the model's webs meet"
    if name in ("deck_panel_dirty", "W1"):
        assert any(lay.cuts for lay in near.values()), "the model's webs have cuts"


class _ScanningPositions:
    """`webs._Positions` answered by a scan of every position."""

    def __init__(self, values):
        self.values = list(values)

    def add(self, s):
        self.values.append(s)

    def distance(self, s):
        return min((abs(s - x) for x in self.values), default=float("inf"))

    def any_within(self, lo, hi):
        return any(lo <= x <= hi for x in self.values)


def test_corners_found_all_at_once_are_those_found_one_by_one():
    """Vertices at points, a few millionths off them, within and beyond the reach, and
    far from any: the same point (or none) as `find` gives each."""
    from shipcad.api import load
    from shipcad.repair.describe import CornerLookup

    model, _ = load(FIXTURES / "deck_panel.json")
    lookup = CornerLookup(model)
    corners = np.array([model.points[c].xyz for p in model.plates.values() for c in p.corners], dtype=float)
    rng = np.random.default_rng(4)
    offsets = rng.normal(size=(len(corners), 3)) * rng.choice([0.0, 3e-6, 4e-4, 9e-4, 2e-3, 50.0], size=(len(corners), 1))
    reach = CornerLookup.CORNER_REACH
    at_reach = [corners + np.eye(3)[axis] * reach * f for axis in range(3) for f in (-1.0, 1 - 1e-12, 1.0, 1 + 1e-12)]
    points = np.vstack([corners, corners + offsets, rng.random((200, 3)) * 5000.0] + at_reach)
    one_by_one = [lookup.find(p) for p in points]
    assert lookup.find_all(points) == one_by_one
    assert lookup.find_all(points, chunk=7) == one_by_one
    assert sum(c is not None for c in one_by_one[len(corners):2 * len(corners)]) > len(corners) // 3
    assert any(c is None for c in one_by_one[len(corners):2 * len(corners)])


class _EveryBox(BoxIndex):
    """Every box, whatever the query: the scan over all plates the searches replace."""

    def near(self, lo, hi):
        return np.arange(len(self.lows))


def _loose_entities(seed: int) -> dict:
    """grid_4x4 with rods, lines and square plates set loose near its plates: gaps from
    under the tolerance to beyond the search's reach, so that every branch of the gap
    search is taken."""
    import json

    rng = np.random.default_rng(seed)
    doc = json.loads((FIXTURES / "grid_4x4.json").read_text())
    points = {p["id"]: np.array(p["xyz"], dtype=float) for p in doc["points"]}
    next_point = max(points) + 1
    next_plate = max(p["id"] for p in doc["plates"]) + 1
    next_rod = max([r["id"] for r in doc["rods"]] + [0]) + 1

    def point(xyz) -> int:
        nonlocal next_point
        doc["points"].append({"id": next_point, "xyz": [float(v) for v in xyz]})
        next_point += 1
        return next_point - 1

    originals = [p for p in doc["plates"] if len(p["corners"]) == 4]
    for k in range(40):
        plate = originals[rng.integers(len(originals))]
        corners = np.array([points[c] for c in plate["corners"]])
        a = corners[0] + rng.uniform(0.1, 0.9) * (corners[1] - corners[0])
        b = corners[3] + rng.uniform(0.1, 0.9) * (corners[2] - corners[3])
        normal = np.cross(corners[1] - corners[0], corners[3] - corners[0])
        offset = normal / np.linalg.norm(normal) * rng.choice([0.5, 3.0, 20.0, 80.0, 300.0])
        ends = [point(a + offset), point(b + offset)]
        if k % 3 == 2:
            side = (b - a) * 0.2
            doc["plates"].append({"id": next_plate, "corners": [ends[0], ends[1], point(b + offset + np.cross(normal, side) / np.linalg.norm(normal)),
                                                                  point(a + offset + np.cross(normal, side) / np.linalg.norm(normal))],
                                  "kind": "regular", "thickness": 8})
            next_plate += 1
        elif k % 3 == 1:
            doc["lines"].append({"id": 1000 + k, "points": ends})
        else:
            doc["rods"].append({"id": next_rod, "points": ends, "kind": "stiffener"})
            next_rod += 1
    return doc


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_gap_search_through_a_box_index_is_the_search_over_every_plate(seed, monkeypatch):
    from shipcad import validate
    from shipcad.readers import from_data

    model = from_data(_loose_entities(seed), f"loose-{seed}")
    found = validate._gap_warnings(model)
    assert len(found) >= 5 and any("not joined" in w for w in found) and any("beams on its own" in w for w in found)
    monkeypatch.setattr(validate, "BoxIndex", _EveryBox)
    assert validate._gap_warnings(model) == found


def _edge_key(edge) -> tuple:
    from OCP.BRep import BRep_Tool
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_VERTEX
    from OCP.TopoDS import TopoDS

    from shipcad.repair.fuse import sub_shapes

    props = GProp_GProps()
    BRepGProp.LinearProperties_s(edge, props)
    ends = sorted(tuple(round(x, 6) for x in BRep_Tool.Pnt_s(TopoDS.Vertex_s(v)).Coord())
                  for v in sub_shapes(edge, TopAbs_VERTEX))
    return round(props.Mass(), 6), tuple(ends)


def _face_key(face) -> tuple:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_EDGE

    from shipcad.repair.fuse import sub_shapes

    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    centre = props.CentreOfMass()
    return (round(props.Mass(), 4), round(centre.X(), 6), round(centre.Y(), 6), round(centre.Z(), 6),
            tuple(sorted(_edge_key(e) for e in sub_shapes(face, TopAbs_EDGE))))


def _split_seen(piece) -> dict:
    """A web's strips and what the local split made of each line and boundary edge."""
    from shipcad.repair.fuse import outer_and_inner_edges

    outer, inner = outer_and_inner_edges(piece.built_face)
    traced = {}
    for name, edges in (("outer", outer), ("inner", inner), ("split", piece.split_edges),
                        ("line", piece.stiffener_edges)):
        traced[name] = [sorted(_edge_key(image) for image in piece.local.images(e)) for e in edges]
    return {"strips": sorted(_face_key(f) for f in piece.faces), "traced": traced}


def test_a_girder_split_in_sections_is_the_girder_split_at_once(monkeypatch):
    """A web with many openings (a girder of the 9 x 9 grid: 10 openings) is split in
    sections of one opening each (`webs.split_in_sections`), which grows linearly with
    its length: its strips, and the images of its lines and boundary edges through
    the local split's history, are those of the split in one step."""
    from fixtures.generators import grid_structure
    from shipcad.readers import from_data
    from shipcad.repair import pipeline, webs
    from shipcad.repair.duplicates import merge_duplicates
    from shipcad.repair.snap import snap

    model = from_data(grid_structure(9, 9), "grid_9x9")
    model, _ = snap(merge_duplicates(model)[0])
    n, tol = model.hints.elements_across_web, model.tolerance
    girders = [i for i in sorted(model.plates) if model.plates[i].kind == "web"
               and len(model.plates[i].openings) >= webs.SECTIONED_FROM_OPENINGS]
    assert girders
    aligned = pipeline.web_layouts(model)
    for ident in girders[:2]:
        plate = model.plates[ident]
        corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
        lay = aligned[ident]
        between = webs.section_lines(lay.stiffeners + lay.cuts, lay.hole_spans)
        assert len(between) == len(plate.openings) - 1  # one opening per section
        (sectioned,), _ = webs.web_pieces(plate, corners, 10.0, n, tol, lay)
        assert sectioned.local.__class__.__name__ == "SplitInSteps"
        with monkeypatch.context() as patch:
            patch.setattr(webs, "SECTIONED_FROM_OPENINGS", 10 ** 6)
            (at_once,), _ = webs.web_pieces(plate, corners, 10.0, n, tol, lay)
        assert at_once.local.__class__.__name__ == "FuseOutput"
        assert len(sectioned.faces) == len(at_once.faces) == n * (len(lay.stiffeners) + len(lay.cuts) + 1)
        assert _split_seen(sectioned) == _split_seen(at_once)
