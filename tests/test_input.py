"""Readers, validation and the CLI's answers to bad input."""
import json
import subprocess
import sys

import pytest

from conftest import FIXTURES, legacy_panel, reference_file, square_panel
from shipcad.cli import main
from shipcad.errors import InputError
from shipcad.readers import from_data, native, read
from shipcad.validate import validate


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], capture_output=True, text=True)


def test_native_round_trip_through_convert(tmp_path, write_doc):
    path = write_doc(square_panel())
    out = tmp_path / "converted.json"
    assert main(["convert", str(path), "-o", str(out)]) == 0
    again = read(out)
    original = read(path)
    assert again.plates == original.plates and again.points == original.points


def test_yaml_input_is_read(tmp_path):
    import yaml

    path = tmp_path / "panel.yaml"
    path.write_text(yaml.safe_dump(square_panel()))
    model = read(path)
    assert len(model.plates) == 2 and model.plates[2].kind == "web"


def test_legacy_reference_webs_are_reassembled():
    model = read(reference_file("G1"))
    webs = [p for p in model.plates.values() if p.kind == "web"]
    assert len(webs) == 15  # 60 strips in 4s
    with_holes = {p.id for p in webs if p.openings}
    assert with_holes == {5, 8}
    assert all(len(p.legacy_strips) == 4 for p in webs)


def test_legacy_convert_writes_valid_native(tmp_path):
    out = tmp_path / "g2.json"
    assert main(["convert", str(reference_file("G2")), "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "shipcad"
    validate(native.from_dict(doc))


def test_fixture_files_validate():
    for path in sorted(FIXTURES.glob("*.json")):
        validate(read(path))


BAD = [
    ("missing corner point", lambda d: d["plates"][0].update(corners=[1, 2, 3, 204]),
     "plate 1: corner point 204 does not exist"),
    ("two corners", lambda d: d["plates"][0].update(corners=[1, 2]), "plate"),
    ("repeated corner", lambda d: d["plates"][0].update(corners=[1, 2, 2, 4]), "plate 1: corner point 2 is repeated"),
    ("collinear", lambda d: d["plates"][0].update(corners=[1, 9, 5]), "plate 1: corners are collinear"),
    ("bow tie", lambda d: d["plates"][0].update(corners=[1, 3, 2, 4]), "plate 1: outline crosses itself"),
    ("negative thickness", lambda d: d["plates"][0].update(thickness=-3), "thickness"),
    ("duplicate plate id", lambda d: d["plates"].append(dict(d["plates"][0])), "plate 1: duplicate id 1"),
    ("nan coordinate", lambda d: d["points"][0].update(xyz=[float("nan"), 0, 0]), "NaN is not a number"),
    ("zero-length rod", lambda d: d["rods"][0].update(points=[9, 9]), "rod 1"),
    ("rod end missing", lambda d: d["rods"][0].update(points=[9, 99]), "rod 1: end point 99 does not exist"),
    ("opening outside", lambda d: d["plates"][1]["openings"][0].update(x=5000), "plate 2: opening 1"),
    ("opening without sizes", lambda d: d["plates"][1]["openings"][0].update(a=0, b=0, r=0), "all sizes"),
    ("response point off", lambda d: d["response_points"][0].update(xyz=[500, 800, 300]),
     "response point 1: lies"),
    ("min above max", lambda d: d.update(mesh={"min_size": 50, "max_size": 10}), "min_size"),
    ("tolerance too big", lambda d: d.update(tolerance=70), "tolerance"),
    ("bad kind", lambda d: d["plates"][0].update(kind="deck"), "plate"),
]


@pytest.mark.parametrize("label,mutate,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_input_exits_2_with_a_one_line_message_and_no_output(tmp_path, label, mutate, expected):
    doc = square_panel()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "out"
    result = run_cli("repair", path, "-o", out, "-q")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and expected in lines[0], lines
    assert not out.exists() or not any(out.iterdir())


def test_unreadable_and_missing_files(tmp_path):
    truncated = tmp_path / "t.json"
    truncated.write_text('{"format": "shipcad", "points": [')
    for path, expected in ((truncated, "not valid JSON"), (tmp_path / "nope.json", "no such file"),
                           (tmp_path, "is a folder")):
        result = run_cli("repair", path, "-o", tmp_path / "o", "-q")
        assert result.returncode == 2 and expected in result.stderr and "Traceback" not in result.stderr


def test_legacy_errors_name_the_entity():
    doc = {"Points": {"1": [0, 0, 0], "2": [1000, 0, 0], "3": [0, 1000, 0]}, "Surfaces": {"17": [1, 2, 204]}}
    with pytest.raises(InputError, match="^Surfaces 17: corner point 204 does not exist$"):
        from_data(doc)
    doc = {"Points": {"1": [0, 0, 0]}, "Surfaces": {}, "WebSurfaces": {"5": [1, 1, 1, 1]}}
    with pytest.raises(InputError, match="web strip 5 is not a plate"):
        from_data(doc)


def _legacy_panel() -> dict:
    return legacy_panel()


def _legacy_message(mutate) -> str:
    from shipcad.validate import validate

    doc = _legacy_panel()
    mutate(doc)
    with pytest.raises(InputError) as caught:
        validate(from_data(doc))
    return str(caught.value)


LEGACY_NAMES = [
    ("MeshMinSize above MeshMaxSize", lambda d: d.update(MeshMinSize=500),
     "top level: MeshMinSize 500 is larger than MeshMaxSize 200"),
    ("a collinear surface", lambda d: d["Surfaces"].update({"0": [0, 16, 1]}), "Surfaces 0: corners are collinear"),
    ("a zero-length stiffener", lambda d: d["Stiffeners"].update({"0": [14, 14]}), "Stiffeners 0: is 0 mm long"),
    ("a zero-length edge", lambda d: d["Edges"].update({"0": [16, 16]}), "Edges 0: is 0 mm long"),
    ("a response point off the structure", lambda d: d["PointsForResponse"].update({"0": [500, 800, -250]}),
     "PointsForResponse 0: lies far off the structure"),
    ("a hole outside its web", lambda d: d["SurfacesWithHoles"]["5"]["holes"][0].update(x=-900),
     "SurfacesWithHoles 5: opening 1 (centre -900, 200) lies outside the plate"),
    ("a warped web of strips", lambda d: (d.pop("SurfacesWithHoles"), d["Points"].update({"8": [0, 560, -400]})),
     "WebSurfaces 4: a web must be planar"),
]


@pytest.mark.parametrize("label,mutate,expected", LEGACY_NAMES, ids=[c[0] for c in LEGACY_NAMES])
def test_legacy_validation_messages_use_the_legacy_names(label, mutate, expected):
    assert _legacy_message(mutate).startswith(expected)


def test_a_legacy_web_of_strips_is_named_by_its_strips():
    from shipcad.validate import validate

    doc = _legacy_panel()
    del doc["SurfacesWithHoles"]
    with pytest.raises(InputError, match=r"^WebSurfaces \d, \d, \d, \d: the tolerance 100 mm is not smaller than"):
        validate(from_data(doc).with_tolerance(100))


def test_legacy_reader_messages_use_the_legacy_names():
    for mutate, expected in (
        (lambda d: d["Points"].update({"2": [0, "y", 0]}), "Points 2: xyz[1]"),
        (lambda d: d["Stiffeners"].update({"0": [14, 99]}), "Stiffeners 0: end point 99 does not exist"),
        (lambda d: d["Edges"].update({"0": [16, 17, 1]}), "Edges 0: points must name exactly 2 point ids"),
        (lambda d: d["PointsForResponse"].update({"0": [1, 2]}), "PointsForResponse 0: xyz must be"),
        (lambda d: d.update(MeshMaxSize=-1), "top level: MeshMaxSize -1 must be positive"),
    ):
        doc = _legacy_panel()
        mutate(doc)
        with pytest.raises(InputError) as caught:
            from_data(doc)
        assert str(caught.value).startswith(expected), (str(caught.value), expected)


def test_native_messages_keep_the_native_names():
    from shipcad.validate import validate

    doc = square_panel(mesh={"min_size": 500, "max_size": 200})
    with pytest.raises(InputError, match="^mesh: min_size 500 is larger than max_size 200$"):
        validate(from_data(doc))


def test_repair_cli_writes_all_outputs_and_refuses_to_mix(tmp_path, write_doc):
    path = write_doc(square_panel())
    out = tmp_path / "out"
    result = run_cli("repair", path, "-o", out, "-q")
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["geometry.brep", "geometry.step", "manifest.json", "repair-report.json"])
    again = run_cli("repair", path, "-o", out, "-q")
    assert again.returncode == 2 and "--force" in again.stderr
    assert run_cli("repair", path, "-o", out, "-q", "--force").returncode == 0
