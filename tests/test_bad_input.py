"""A catalogue of malformed inputs, in both schemas: every one must be refused cleanly.

Each case goes through the CLI (`shipcad repair BAD -o OUT -q`; in-process through
`shipcad.cli.main` for the bulk, as a subprocess for a handful) and must give exit 2,
a short message on stderr naming the entity and the field, no traceback and no
output files.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from conftest import legacy_panel, square_panel
from shipcad.cli import main


# --------------------------------------------------------------------------- bases
def native_base() -> dict:
    """conftest.square_panel plus an imprint line: deck 1 (2000 x 1000), web 2 with a slot."""
    doc = square_panel()
    doc["points"] += [{"id": 11, "xyz": [1500, 0, 0]}, {"id": 12, "xyz": [1500, 1000, 0]}]
    doc["lines"] = [{"id": 1, "points": [11, 12]}]
    return doc


def legacy_base() -> dict:
    """The same panel as a legacy pyREMAKEmsh dictionary (conftest.legacy_panel)."""
    return legacy_panel()


def _point(doc, ident):
    return next(p for p in doc["points"] if p["id"] == ident)


def _plate(doc, ident):
    return next(p for p in doc["plates"] if p["id"] == ident)


def _set(path, value):
    """A mutation setting doc[path...] = value (dicts and lists along the way)."""
    def mutate(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return mutate


def _delete(path):
    def mutate(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return mutate


def _do(*mutations):
    def mutate(doc):
        for m in mutations:
            m(doc)
    return mutate


class _Whole:
    def __init__(self, value):
        self.value = value


def _replace(value):
    """Replace the whole document."""
    return lambda doc: _Whole(value)


def _apply(mutate, doc):
    result = mutate(doc)
    return result.value if isinstance(result, _Whole) else doc


# --------------------------------------------------------------------------- native cases
# (label, mutation, substrings the one message must hold (entity, field...), extra CLI args)
# plate 1 is the deck (points 1-4), plate 2 the web (8, 7, 6, 5; 400 high) with a slot (r 60)
NATIVE = [
    # top-level shape
    ("top level is a list", _replace([1, 2, 3]), ["top level", "list"]),
    ("top level is a number", _replace(42), ["top level", "int"]),
    ("top level is a string", _replace("shipcad"), ["top level", "str"]),
    ("top level is null", _replace(None), ["top level", "NoneType"]),
    ("wrong format name", _set(["format"], "shipcat"), ["top level", "format"]),
    ("wrong version", _set(["version"], 2), ["top level", "version 2"]),
    ("version as a string", _set(["version"], "1"), ["top level", "version '1'"]),
    ("missing version", _delete(["version"]), ["top level", "version None"]),
    ("unsupported units", _set(["units"], "inch"), ["units", "inch"]),
    ("unknown top-level key", _set(["plate"], []), ["top level", "'plate'"]),
    ("name not a string", _set(["name"], 7), ["name", "string"]),
    # sections
    ("missing points section", _delete(["points"]), ["top level", "'points'"]),
    ("missing plates section", _delete(["plates"]), ["top level", "'plates'"]),
    ("points is an object", _set(["points"], {"1": [0, 0, 0]}), ["points", "array"]),
    ("plates is a string", _set(["plates"], "all of them"), ["plates", "array"]),
    ("rods is a number", _set(["rods"], 3), ["rods", "array"]),
    ("point not an object", _set(["points", 0], [0, 0, 0]), ["point #1", "object"]),
    ("point missing xyz", _delete(["points", 0, "xyz"]), ["point 1", "'xyz'"]),
    ("point missing id", _delete(["points", 0, "id"]), ["point #1", "'id'"]),
    ("plate missing corners", _delete(["plates", 0, "corners"]), ["plate 1", "'corners'"]),
    ("rod missing points", _delete(["rods", 0, "points"]), ["rod 1", "'points'"]),
    ("misspelt plate key", _set(["plates", 0, "thicknes"], 10), ["plate 1", "'thicknes'"]),
    ("misspelt mesh key", _set(["mesh"], {"target": 100}), ["mesh", "'target'"]),
    ("mesh not an object", _set(["mesh"], 100), ["mesh", "object"]),
    ("openings not a list", _set(["plates", 1, "openings"], {"x": 1}), ["plate 2", "openings"]),
    ("corners a string", _set(["plates", 0, "corners"], "1 2 3 4"), ["plate 1", "corners"]),
    # coordinates
    ("xyz a string", _set(["points", 0, "xyz"], "0,0,0"), ["point 1", "xyz"]),
    ("xyz non-numeric", _set(["points", 0, "xyz"], [0, "zero", 0]), ["point 1", "xyz/1"]),
    ("xyz null coordinate", _set(["points", 0, "xyz"], [0, None, 0]), ["point 1", "xyz/1"]),
    ("xyz boolean coordinate", _set(["points", 0, "xyz"], [True, 0, 0]), ["point 1", "xyz"]),
    ("xyz two numbers", _set(["points", 0, "xyz"], [0, 0]), ["point 1", "xyz"]),
    ("xyz four numbers", _set(["points", 0, "xyz"], [0, 0, 0, 0]), ["point 1", "xyz"]),
    ("NaN coordinate", _set(["points", 0, "xyz"], [float("nan"), 0, 0]), ["point 1", "xyz[0]", "NaN"]),
    ("infinite coordinate", _set(["points", 1, "xyz"], [float("inf"), 0, 0]), ["point 2", "xyz[0]", "Infinity"]),
    ("minus infinite coordinate", _set(["points", 1, "xyz"], [0, float("-inf"), 0]),
     ["point 2", "xyz[1]", "-Infinity"]),
    ("overflowing coordinate 1e400", lambda d: _point(d, 3).update(xyz="@1e400"), ["point 3", "xyz[2]", "finite"]),
    ("absurdly large coordinate", _set(["points", 2, "xyz"], [0, 0, 1e12]), ["point 3", "xyz[2]", "absurdly large"]),
    # ids
    ("non-integer point id", _set(["points", 0, "id"], 1.5), ["point #1", "id", "integer"]),
    ("string point id", _set(["points", 0, "id"], "one"), ["point #1", "id", "integer"]),
    ("negative plate id", _set(["plates", 0, "id"], -1), ["plate", "id", "minimum"]),
    ("boolean rod id", _set(["rods", 0, "id"], True), ["rod", "id", "integer"]),
    ("duplicate point id", lambda d: d["points"].append({"id": 3, "xyz": [5, 5, 5]}), ["point 3", "duplicate id 3"]),
    ("duplicate plate id", lambda d: d["plates"].append(dict(d["plates"][0])), ["plate 1", "duplicate id 1"]),
    ("duplicate rod id", lambda d: d["rods"].append({"id": 1, "points": [1, 2]}), ["rod 1", "duplicate id 1"]),
    ("duplicate line id", lambda d: d["lines"].append({"id": 1, "points": [1, 2]}), ["line 1", "duplicate id 1"]),
    ("duplicate response point id", lambda d: d["response_points"].append({"id": 1, "xyz": [100, 100, 0]}),
     ["response point 1", "duplicate id 1"]),
    # references
    ("plate corner missing", _set(["plates", 0, "corners"], [1, 2, 3, 204]),
     ["plate 1", "corner point 204 does not exist"]),
    ("rod end missing", _set(["rods", 0, "points"], [9, 99]), ["rod 1", "end point 99 does not exist"]),
    ("line end missing", _set(["lines", 0, "points"], [77, 12]), ["line 1", "end point 77 does not exist"]),
    ("corner id not an integer", _set(["plates", 0, "corners"], [1, 2, 3, 4.5]), ["plate 1", "corners/3"]),
    # plate outlines
    ("plate with 2 corners", _set(["plates", 0, "corners"], [1, 2]), ["plate 1", "corners", "too short"]),
    ("plate with 5 corners", _set(["plates", 0, "corners"], [1, 2, 3, 4, 9]), ["plate 1", "corners", "too long"]),
    ("plate with no corners", _set(["plates", 0, "corners"], []), ["plate 1", "corners"]),
    ("repeated corner", _set(["plates", 0, "corners"], [1, 2, 2, 4]), ["plate 1", "corner point 2 is repeated"]),
    ("coincident corners", lambda d: _point(d, 3).update(xyz=[2000, 0, 0]), ["plate 1", "edge 2-3", "long"]),
    ("collinear corners", _set(["plates", 0, "corners"], [1, 9, 5]), ["plate 1", "collinear"]),
    ("zero area quad", _do(lambda d: _point(d, 3).update(xyz=[1500, 0, 0]),
                           lambda d: _point(d, 4).update(xyz=[500, 0, 0])), ["plate 1", "collinear"]),
    ("self-intersecting outline", _set(["plates", 0, "corners"], [1, 3, 2, 4]), ["plate 1", "crosses itself"]),
    ("non-convex outline", lambda d: _point(d, 3).update(xyz=[1000, 200, 0]), ["plate 1", "not convex"]),
    ("unknown plate kind", _set(["plates", 0, "kind"], "deck"), ["plate 1", "kind", "deck"]),
    ("web with 3 corners", _set(["plates", 1, "corners"], [8, 7, 6]), ["plate 2", "corners"]),
    ("warped web", lambda d: _point(d, 8).update(xyz=[0, 560, -400]), ["plate 2", "web", "planar"]),
    ("openings in a warped plate", _do(lambda d: _point(d, 4).update(xyz=[0, 1000, 80]),
                                       lambda d: _plate(d, 1).update(openings=[{"x": 1000, "y": 500, "r": 100}])),
     ["plate 1", "openings", "warped"]),
    ("zero thickness", _set(["plates", 0, "thickness"], 0), ["plate 1", "thickness"]),
    ("negative thickness", _set(["plates", 0, "thickness"], -3), ["plate 1", "thickness"]),
    ("thickness a string", _set(["plates", 0, "thickness"], "10 mm"), ["plate 1", "thickness"]),
    # rods and lines
    ("zero-length rod (same point)", _set(["rods", 0, "points"], [9, 9]), ["rod 1", "long"]),
    ("zero-length rod (coincident points)", lambda d: _point(d, 10).update(xyz=[0, 250, 0]), ["rod 1", "0 mm long"]),
    ("rod with 3 points", _set(["rods", 0, "points"], [9, 10, 1]), ["rod 1", "points"]),
    ("unknown rod kind", _set(["rods", 0, "kind"], "beam"), ["rod 1", "kind", "beam"]),
    ("zero-length line", _set(["lines", 0, "points"], [11, 11]), ["line 1", "long"]),
    # openings
    ("opening outside its plate", _set(["plates", 1, "openings", 0, "x"], 5000), ["plate 2", "opening 1", "outside"]),
    ("opening with all sizes zero", _set(["plates", 1, "openings", 0], {"x": 1000, "y": 200, "a": 0, "b": 0, "r": 0}),
     ["plate 2 opening 1", "all sizes"]),
    ("opening with negative radius", _set(["plates", 1, "openings", 0, "r"], -60), ["plate 2", "openings/0/r"]),
    ("opening with negative a", _set(["plates", 1, "openings", 0, "a"], -200), ["plate 2", "openings/0/a"]),
    ("opening missing x", _delete(["plates", 1, "openings", 0, "x"]), ["plate 2", "openings/0", "'x'"]),
    ("opening missing y", _delete(["plates", 1, "openings", 0, "y"]), ["plate 2", "openings/0", "'y'"]),
    ("opening x not a number", _set(["plates", 1, "openings", 0, "x"], "middle"), ["plate 2", "openings/0/x"]),
    ("opening unknown key", _set(["plates", 1, "openings", 0, "radius"], 60), ["plate 2", "openings/0", "radius"]),
    ("opening shape disagrees", _set(["plates", 1, "openings", 0, "shape"], "circle"),
     ["plate 2 opening 1", "shape 'circle'", "slot"]),
    ("opening unknown shape", _set(["plates", 1, "openings", 0, "shape"], "oval"), ["plate 2", "shape", "oval"]),
    ("rectangle without b", _set(["plates", 1, "openings", 0], {"x": 1000, "y": 200, "a": 200, "b": 0, "r": 0}),
     ["plate 2 opening 1", "b > 0"]),
    ("overlapping openings", _set(["plates", 1, "openings"], [{"x": 1000, "y": 200, "r": 60},
                                                             {"x": 1050, "y": 200, "r": 60}]),
     ["plate 2", "openings 1 and 2 overlap"]),
    ("opening covering the whole plate", _set(["plates", 0, "openings"], [{"x": 1000, "y": 500, "a": 2400, "b": 1400}]),
     ["plate 1", "opening 1", "whole plate"]),
    ("circle cutting the plate away", _set(["plates", 0, "openings"], [{"x": 1000, "y": 500, "r": 1200}]),
     ["plate 1", "opening 1", "nothing is left"]),
    # mesh sizes and tolerances
    ("zero target size", _set(["mesh"], {"target_size": 0}), ["mesh", "target_size"]),
    ("negative min size", _set(["mesh"], {"min_size": -5}), ["mesh", "min_size"]),
    ("min size above max size", _set(["mesh"], {"min_size": 50, "max_size": 10}), ["mesh", "min_size 50", "max_size 10"]),
    ("elements across web 1", _set(["mesh"], {"elements_across_web": 1}), ["mesh", "elements_across_web"]),
    ("elements across web 0", _set(["mesh"], {"elements_across_web": 0}), ["mesh", "elements_across_web"]),
    ("elements across web 2.5", _set(["mesh"], {"elements_across_web": 2.5}), ["mesh", "elements_across_web"]),
    ("zero tolerance", _set(["tolerance"], 0), ["tolerance: 0", "minimum"]),
    ("negative tolerance", _set(["tolerance"], -1), ["tolerance: -1", "minimum"]),
    ("tolerance a string", _set(["tolerance"], "2 mm"), ["tolerance: '2 mm'", "number"]),
    ("NaN tolerance", _set(["tolerance"], float("nan")), ["top level", "tolerance: NaN"]),
    ("tolerance above an opening radius", _set(["tolerance"], 70), ["plate 2", "tolerance 70", "opening 1"]),
    ("tolerance above a web strip height", _do(_set(["tolerance"], 150), _delete(["plates", 1, "openings"])),
     ["plate 2", "tolerance 150", "strip height 100"]),
    ("tolerance above a rod length", _do(_set(["tolerance"], 30), lambda d: _point(d, 10).update(xyz=[20, 250, 0])),
     ["rod 1", "tolerance 30"]),
    # response points
    ("response point off the structure", _set(["response_points", 0, "xyz"], [500, 800, 300]),
     ["response point 1", "off the structure"]),
    ("response point far away", _set(["response_points", 0, "xyz"], [1e6, 0, 0]), ["response point 1", "far"]),
    ("response point xyz missing", _delete(["response_points", 0, "xyz"]), ["response point 1", "'xyz'"]),
]

# the same checks through command-line options (native base)
NATIVE_OPTIONS = [
    ("--tolerance 0", ["--tolerance", "0"], ["top level", "tolerance 0"]),
    ("--tolerance -2", ["--tolerance", "-2"], ["top level", "tolerance -2"]),
    ("--tolerance nan", ["--tolerance", "nan"], ["top level", "tolerance"]),
    ("--tolerance above an opening radius", ["--tolerance", "65"], ["plate 2", "opening 1", "tolerance 65"]),
]


# --------------------------------------------------------------------------- legacy cases
# deck 0 (points 0-3), web strips 1-4 (points 4-13), holed web frame 5, stiffener 0 (14, 15), edge 0 (16, 17)
LEGACY = [
    ("legacy Points a list", _set(["Points"], [[0, 0, 0]]), ["top level", "'Points'", "list"]),
    ("legacy Surfaces a string", _set(["Surfaces"], "none"), ["top level", "'Surfaces'"]),
    ("legacy missing Surfaces", _delete(["Surfaces"]), ["top level", "'Surfaces'"]),
    ("legacy unknown section", _set(["Plates"], {}), ["top level", "'Plates'"]),
    ("legacy point id not an integer", _set(["Points", "a"], [0, 0, 0]), ["Points", "id 'a'", "integer"]),
    ("legacy point id a fraction", _set(["Points", "1.5"], [0, 0, 0]), ["Points", "id '1.5'", "integer"]),
    ("legacy negative point id", _set(["Points", "-3"], [0, 0, 0]), ["Points", "id -3", "negative"]),
    ("legacy surface id not an integer", _set(["Surfaces", "deck"], [0, 1, 2, 3]), ["Surfaces", "id 'deck'"]),
    ("legacy stiffener id not an integer", _set(["Stiffeners", "s1"], [14, 15]), ["Stiffeners", "id 's1'"]),
    ("legacy corner id not an integer", _set(["Surfaces", "0"], [0, 1, 2, "three"]), ["Surfaces 0", "corners", "'three'"]),
    ("legacy xyz not a list", _set(["Points", "0"], "origin"), ["Points 0", "xyz"]),
    ("legacy xyz non-numeric", _set(["Points", "0"], [0, "y", 0]), ["Points 0", "xyz[1]"]),
    ("legacy xyz two numbers", _set(["Points", "0"], [0, 0]), ["Points 0", "xyz"]),
    ("legacy NaN coordinate", _set(["Points", "2"], [2000, float("nan"), 0]), ["Points 2", "xyz[1]", "NaN"]),
    ("legacy infinite coordinate", _set(["Points", "2"], [float("inf"), 1000, 0]), ["Points 2", "xyz[0]", "Infinity"]),
    ("legacy absurdly large coordinate", _set(["Points", "2"], [2000, 1000, -5e9]),
     ["Points 2", "xyz[2]", "absurdly large"]),
    ("legacy surface corner missing", _set(["Surfaces", "0"], [0, 1, 2, 204]), ["Surfaces 0", "corner point 204"]),
    ("legacy stiffener end missing", _set(["Stiffeners", "0"], [14, 99]), ["Stiffeners 0", "end point 99"]),
    ("legacy edge end missing", _set(["Edges", "0"], [16, 98]), ["Edges 0", "end point 98"]),
    ("legacy nodesId point missing", _set(["SurfacesWithHoles", "5", "nodesId"], [4, 9, 13, 80]),
     ["SurfacesWithHoles 5", "corner point 80"]),
    ("legacy web strip corner missing", _do(_set(["Surfaces", "1"], [4, 9, 10, 55]), _set(["WebSurfaces", "1"], [4, 9, 10, 55])),
     ["Surfaces 1", "corner point 55"]),
    ("legacy stiffener with 3 points", _set(["Stiffeners", "0"], [14, 15, 0]), ["Stiffeners 0", "points", "2"]),
    ("legacy surface with 2 corners", _set(["Surfaces", "0"], [0, 1]), ["Surfaces 0", "2 corners"]),
    ("legacy surface with 5 corners", _set(["Surfaces", "0"], [0, 1, 2, 3, 16]), ["Surfaces 0", "5 corners"]),
    ("legacy repeated corner", _set(["Surfaces", "0"], [0, 1, 1, 3]), ["Surfaces 0", "corner point 1 is repeated"]),
    ("legacy collinear corners", _set(["Surfaces", "0"], [0, 16, 1]), ["Surfaces 0", "collinear"]),
    ("legacy self-intersecting outline", _set(["Surfaces", "0"], [0, 2, 1, 3]), ["Surfaces 0", "crosses itself"]),
    ("legacy non-convex outline", _set(["Points", "2"], [1000, 300, 0]), ["Surfaces 0", "not convex"]),
    ("legacy zero-length stiffener", _set(["Stiffeners", "0"], [14, 14]), ["Stiffeners 0", "long"]),
    ("legacy web id not a plate", _set(["WebSurfaces", "7"], [4, 9, 10, 5]), ["WebSurfaces 7", "not a plate"]),
    ("legacy web strip with 3 corners", _do(_set(["Surfaces", "1"], [4, 9, 10]), _set(["WebSurfaces", "1"], [4, 9, 10])),
     ["WebSurfaces 1", "4 corners"]),
    ("legacy web frame with 3 corners", _set(["SurfacesWithHoles", "5", "nodesId"], [4, 9, 13]),
     ["5", "web", "4 corners"]),
    ("legacy unknown plate kind", _set(["SurfacesWithHoles", "5", "noneWebFlange"], "Girder"),
     ["SurfacesWithHoles 5", "noneWebFlange", "Girder"]),
    ("legacy warped web", _set(["Points", "8"], [0, 560, -400]), ["web", "planar"]),
    ("legacy holes in a warped plate", _do(
        _set(["Points", "3"], [0, 1000, 80]),
        _set(["SurfacesWithHoles", "0"], {"id": 0, "thickness": 10, "noneWebFlange": None, "nodesId": [0, 1, 2, 3],
                                          "holes": [{"x": 1000, "y": 500, "phi": 0, "a": 0, "b": 0, "r": 100}]})),
     ["Surfaces 0", "openings", "warped"]),
    ("legacy SurfacesWithHoles entry not an object", _set(["SurfacesWithHoles", "5"], [4, 9, 13, 8]),
     ["SurfacesWithHoles 5", "object"]),
    ("legacy missing nodesId", _delete(["SurfacesWithHoles", "5", "nodesId"]), ["SurfacesWithHoles 5", "'nodesId'"]),
    ("legacy holes not a list", _set(["SurfacesWithHoles", "5", "holes"], {"x": 1}), ["SurfacesWithHoles 5", "holes"]),
    ("legacy hole missing y", _delete(["SurfacesWithHoles", "5", "holes", 0, "y"]),
     ["SurfacesWithHoles 5 hole 1", "'y'"]),
    ("legacy hole negative radius", _set(["SurfacesWithHoles", "5", "holes", 0, "r"], -60),
     ["SurfacesWithHoles 5 hole 1", "r -60"]),
    ("legacy hole negative a", _set(["SurfacesWithHoles", "5", "holes", 0, "a"], -200),
     ["SurfacesWithHoles 5 hole 1", "a -200"]),
    ("legacy hole all sizes zero", _do(_set(["SurfacesWithHoles", "5", "holes", 0, "a"], 0),
                                       _set(["SurfacesWithHoles", "5", "holes", 0, "r"], 0)),
     ["SurfacesWithHoles 5 hole 1", "all sizes"]),
    ("legacy hole outside its plate", _set(["SurfacesWithHoles", "5", "holes", 0, "x"], -900),
     ["SurfacesWithHoles 5", "opening 1", "outside"]),
    ("legacy hole x not a number", _set(["SurfacesWithHoles", "5", "holes", 0, "x"], "mid"),
     ["SurfacesWithHoles 5 hole 1", "x 'mid'"]),
    ("legacy zero thickness", _set(["SurfacesWithHoles", "5", "thickness"], 0), ["SurfacesWithHoles 5", "thickness"]),
    ("legacy negative thickness", _set(["SurfacesWithHoles", "5", "thickness"], -8),
     ["SurfacesWithHoles 5", "thickness"]),
    ("legacy zero MeshMinSize", _set(["MeshMinSize"], 0), ["top level", "MeshMinSize"]),
    ("legacy negative MeshMaxSize", _set(["MeshMaxSize"], -200), ["top level", "MeshMaxSize"]),
    ("legacy MeshMaxSize a string", _set(["MeshMaxSize"], "big"), ["top level", "MeshMaxSize"]),
    ("legacy MeshMinSize above MeshMaxSize", _set(["MeshMinSize"], 500), ["top level", "MeshMinSize 500", "MeshMaxSize 200"]),
    ("legacy DistancesForMeshSize not a list", _set(["DistancesForMeshSize"], 100), ["DistancesForMeshSize"]),
    ("legacy DistancesForMeshSize negative", _set(["DistancesForMeshSize"], [100, -5]), ["DistancesForMeshSize"]),
    ("legacy response point off the structure", _set(["PointsForResponse", "0"], [500, 800, -250]),
     ["PointsForResponse 0", "off the structure"]),
    ("legacy response point id not an integer", _set(["PointsForResponse", "p"], [500, 800, 0]),
     ["PointsForResponse", "id 'p'"]),
]

LEGACY_OPTIONS = [
    ("legacy --tolerance above a hole radius", ["--tolerance", "61"], ["SurfacesWithHoles 5", "opening 1", "tolerance 61"]),
    ("legacy --tolerance above a web strip height", ["--tolerance", "100"], ["tolerance 100"]),
    ("legacy --tolerance 0", ["--tolerance", "0"], ["top level", "tolerance 0"]),
]


# --------------------------------------------------------------------------- helpers
def _dumps(doc) -> str:
    """JSON with NaN/Infinity written as the literals Python's json writes, and the
    marker string "@1e400" written as a bare number literal that overflows a float."""
    return json.dumps(doc).replace('"@1e400"', "[0, 0, 1e400]")


def _assert_refused(code: int, err: str, out_dir, expected: list[str]) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert "Traceback" not in err, err
    assert 1 <= len(lines) <= 3, lines
    assert lines[0].startswith("error: "), lines
    for text in expected:
        assert text in err, (text, err)
    assert not out_dir.exists() or not any(out_dir.iterdir()), sorted(p.name for p in out_dir.iterdir())


def _repair_in_process(capsys, path, out, *extra):
    code = main(["repair", str(path), "-o", str(out), "-q", *extra])
    captured = capsys.readouterr()
    return code, captured.err


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


# --------------------------------------------------------------------------- the tests
def test_the_catalogue_is_large_enough():
    assert len(NATIVE) + len(NATIVE_OPTIONS) + len(LEGACY) + len(LEGACY_OPTIONS) >= 80


def test_bases_are_valid(tmp_path):
    from shipcad.readers import from_data
    from shipcad.validate import validate

    for doc in (native_base(), legacy_base()):
        assert validate(from_data(doc)) == []


@pytest.mark.parametrize("label,mutate,expected", NATIVE, ids=[c[0] for c in NATIVE])
def test_native_bad_input(tmp_path, capsys, label, mutate, expected):
    path = tmp_path / "bad.json"
    path.write_text(_dumps(_apply(mutate, native_base())))
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out)
    _assert_refused(code, err, out, expected)


@pytest.mark.parametrize("label,mutate,expected", LEGACY, ids=[c[0] for c in LEGACY])
def test_legacy_bad_input(tmp_path, capsys, label, mutate, expected):
    path = tmp_path / "bad.json"
    path.write_text(_dumps(_apply(mutate, legacy_base())))
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out)
    _assert_refused(code, err, out, expected)


@pytest.mark.parametrize("label,args,expected", NATIVE_OPTIONS, ids=[c[0] for c in NATIVE_OPTIONS])
def test_native_bad_options(tmp_path, capsys, label, args, expected):
    path = tmp_path / "panel.json"
    path.write_text(_dumps(native_base()))
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out, *args)
    _assert_refused(code, err, out, expected)


@pytest.mark.parametrize("label,args,expected", LEGACY_OPTIONS, ids=[c[0] for c in LEGACY_OPTIONS])
def test_legacy_bad_options(tmp_path, capsys, label, args, expected):
    path = tmp_path / "legacy.json"
    path.write_text(_dumps(legacy_base()))
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out, *args)
    _assert_refused(code, err, out, expected)


# files that are not dictionaries at all
FILES = [
    ("truncated JSON", lambda p: p.write_text('{"format": "shipcad", "version": 1, "points": ['),
     ["bad.json", "not valid JSON", "line 1"]),
    ("truncated legacy JSON", lambda p: p.write_text(json.dumps(legacy_base())[:300]), ["bad.json", "not valid JSON"]),
    ("empty file", lambda p: p.write_text(""), ["bad.json", "not valid JSON"]),
    ("whitespace only", lambda p: p.write_text("  \n\n "), ["bad.json", "not valid JSON"]),
    ("binary garbage", lambda p: p.write_bytes(bytes(range(256)) * 8), ["bad.json", "cannot read"]),
    ("NUL bytes", lambda p: p.write_bytes(b"\0" * 100), ["bad.json", "not valid JSON"]),
    ("gzip file", lambda p: p.write_bytes(__import__("gzip").compress(json.dumps(native_base()).encode())),
     ["bad.json", "cannot read"]),
    ("trailing garbage", lambda p: p.write_text(json.dumps(native_base()) + " }"), ["bad.json", "Extra data"]),
    ("bare NaN in JSON", lambda p: p.write_text(json.dumps(native_base()).replace('[0, 0, 0]', '[NaN, 0, 0]', 1)),
     ["point 1", "xyz[0]", "NaN"]),
]


@pytest.mark.parametrize("label,write,expected", FILES, ids=[c[0] for c in FILES])
def test_unreadable_files(tmp_path, capsys, label, write, expected):
    path = tmp_path / "bad.json"
    write(path)
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out)
    _assert_refused(code, err, out, expected)


def test_bad_yaml(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("format: shipcad\npoints: [\n  {id: 1, xyz: [0, 0\n")
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out)
    _assert_refused(code, err, out, ["bad.yaml", "not valid YAML", "line"])


def test_yaml_with_wrong_top_level(tmp_path, capsys):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, path, out)
    _assert_refused(code, err, out, ["top level", "list"])


def test_missing_file_and_folder(tmp_path, capsys):
    out = tmp_path / "out"
    code, err = _repair_in_process(capsys, tmp_path / "nope.json", out)
    _assert_refused(code, err, out, ["nope.json", "no such file"])
    folder = tmp_path / "models"
    folder.mkdir()
    code, err = _repair_in_process(capsys, folder, out)
    _assert_refused(code, err, out, ["models", "is a folder"])


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads any file")
def test_file_without_read_permission(tmp_path, capsys):
    path = tmp_path / "locked.json"
    path.write_text(json.dumps(native_base()))
    path.chmod(0)
    out = tmp_path / "out"
    try:
        code, err = _repair_in_process(capsys, path, out)
    finally:
        path.chmod(0o644)
    _assert_refused(code, err, out, ["locked.json", "cannot read"])


def test_output_is_a_file(tmp_path, capsys):
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(native_base()))
    out = tmp_path / "out"
    out.write_text("not a folder")
    code, err = _repair_in_process(capsys, path, out)
    assert code == 2 and "exists and is not a folder" in err and "Traceback" not in err
    assert out.read_text() == "not a folder"


# a handful through a real subprocess: the exit code, stderr and no traceback as a user sees them
SUBPROCESS = [
    ("truncated", lambda p: p.write_text('{"Points": {"0": [0, 0'), ["not valid JSON"]),
    ("binary", lambda p: p.write_bytes(os.urandom(4096) + b"\xff\xfe"), ["cannot read"]),
    ("top-level list", lambda p: p.write_text("[]"), ["top level", "list"]),
    ("NaN coordinate", lambda p: p.write_text(_dumps(_apply(dict((c[0], c[1]) for c in NATIVE)["NaN coordinate"], native_base()))), ["point 1", "NaN"]),
    ("legacy web id not a plate", lambda p: p.write_text(_dumps(_apply(
        _set(["WebSurfaces", "7"], [4, 9, 10, 5]), legacy_base()))), ["WebSurfaces 7"]),
    ("opening outside", lambda p: p.write_text(_dumps(_apply(
        _set(["plates", 1, "openings", 0, "x"], 5000), native_base()))), ["plate 2", "opening 1"]),
]


@pytest.mark.parametrize("label,write,expected", SUBPROCESS, ids=[c[0] for c in SUBPROCESS])
def test_bad_input_through_a_subprocess(tmp_path, label, write, expected):
    path = tmp_path / "bad.json"
    write(path)
    out = tmp_path / "out"
    result = run_cli("repair", path, "-o", out, "-q")
    _assert_refused(result.returncode, result.stderr, out, expected)
    assert result.stdout == ""


def test_subprocess_missing_file_and_folder(tmp_path):
    out = tmp_path / "out"
    result = run_cli("repair", tmp_path / "missing.json", "-o", out, "-q")
    _assert_refused(result.returncode, result.stderr, out, ["missing.json", "no such file"])
    result = run_cli("repair", tmp_path, "-o", out, "-q")
    _assert_refused(result.returncode, result.stderr, out, ["is a folder"])


# --------------------------------------------------------------------------- faults in the geometry
def test_validate_command_reports_bad_input_too(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(_dumps(_apply(_set(["rods", 0, "points"], [9, 99]), native_base())))
    assert main(["validate", str(path)]) == 2
    assert "rod 1: end point 99 does not exist" in capsys.readouterr().err


def test_a_gap_larger_than_the_tolerance_is_a_warning_naming_both_entities(tmp_path, capsys):
    doc = native_base()
    doc["tolerance"] = 2
    for ident in (9, 10):  # the stiffener 5 mm above the deck
        _point(doc, ident)["xyz"][2] = 5
    path = tmp_path / "gap.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "out"
    assert main(["repair", str(path), "-o", str(out), "-q"]) == 0
    report = json.loads((out / "repair-report.json").read_text())
    gap = [w for w in report["warnings"] if w.startswith("rod 1: gap")]
    assert gap and "plate 1" in gap[0] and "5 mm" in gap[0] and "tolerance 2 mm" in gap[0], report["warnings"]
    assert "rod 1: gap" in capsys.readouterr().err


def test_a_gap_below_the_tolerance_is_no_warning():
    from shipcad.readers import from_data
    from shipcad.validate import validate

    doc = native_base()
    for ident in (9, 10):
        _point(doc, ident)["xyz"][2] = 1.5
    for ident in (5, 6, 7, 8):  # the web 1 mm below the deck
        _point(doc, ident)["xyz"][2] -= 1.0
    from shipcad.validate import is_predicted_fix  # what the repair will snap is said, not a gap

    assert [w for w in validate(from_data(doc)) if not is_predicted_fix(w)] == []


def test_a_plate_apart_from_the_others_is_a_warning_naming_both():
    from shipcad.readers import from_data
    from shipcad.validate import validate

    doc = native_base()
    for ident in (5, 6, 7, 8):  # the web hangs 6 mm below the deck
        _point(doc, ident)["xyz"][2] -= 6.0
    warnings = validate(from_data(doc))
    assert any(w.startswith("plate 2: gap of 6 mm to plate 1") for w in warnings), warnings
