"""Hostile input files (issue 7, item 5): deep nesting, absurd numbers, repeated keys,
YAML alias bombs and text no output can encode. Each must be refused with exit 2 and
one line naming the file and where in it, before anything is written."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from shipcad.cli import main
from shipcad.readers._checks import MAX_ID
from shipcad.readers._document import MAX_DEPTH
from test_bad_input import legacy_base, native_base


def _run_in_process(capsys, path, out, command="run"):
    code = main([command, str(path), "-o", str(out), "-q"])
    return code, capsys.readouterr().err


def _assert_one_line_refusal(code: int, err: str, out, expected: list[str]) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: "), lines
    assert "Traceback" not in err and "Warning" not in err, err
    for text in expected:
        assert text in err, (text, err)
    assert not out.exists(), sorted(p.name for p in out.iterdir())


def _write(tmp_path, text: str, name: str = "bad.json"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _native_text(**changes) -> str:
    doc = native_base()
    doc.update(changes)
    return json.dumps(doc)


# ------------------------------------------------------------------ deep nesting
@pytest.mark.parametrize("suffix,text", [
    (".json", '{"format": "shipcad", "version": 1,\n"name": ' + "[" * 1200 + "]" * 1200 + "}"),
    (".json", '{"format": "shipcad", "version": 1,\n"name": ' + '{"a": ' * 1200 + "1" + "}" * 1201),
    (".json", '{"format": "shipcad", "units": "\\"]]]",\n"name": ' + "[" * 1200 + "]" * 1200 + "}"),
    (".yaml", "format: shipcad\nversion: 1\nname: " + "[" * 1200 + "]" * 1200 + "\n"),
    (".yaml", "format: shipcad\nversion: 1\n" + "".join(" " * k + "a:\n" for k in range(1200)) + " " * 1200 + "b: 1\n"),
], ids=["json-lists", "json-objects", "json-escaped-quotes", "yaml-flow", "yaml-block"])
def test_nesting_beyond_the_limit_is_refused_naming_depth_and_line(tmp_path, capsys, suffix, text):
    path = _write(tmp_path, text, "deep" + suffix)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", [str(path), f"nested more than {MAX_DEPTH} deep", "line "])


@pytest.mark.parametrize("name", ["[" * 200 + "{" * 100, "[" * 200 + '\\"{' * 100, "1" * 150],
                         ids=["brackets", "brackets-and-escaped-quotes", "digits"])
def test_brackets_and_digits_inside_strings_are_just_text(tmp_path, capsys, name):
    path = _write(tmp_path, _native_text(name="@").replace('"@"', '"' + name + '"'))
    assert main(["validate", str(path), "-q"]) == 0, capsys.readouterr().err


def test_nesting_at_the_limit_is_parsed_one_more_is_not(tmp_path, capsys):
    # the document object is level 1: a name nested MAX_DEPTH - 1 deep reaches the limit
    def with_name_nested(levels):
        deep = "[" * levels + "]" * levels
        return _write(tmp_path, _native_text(name="@").replace('"@"', deep), f"deep{levels}.json")

    code, err = _run_in_process(capsys, with_name_nested(MAX_DEPTH - 1), tmp_path / "out", "repair")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["name"])  # by the schema: not a string
    assert "nested" not in err and "twice" not in err
    code, err = _run_in_process(capsys, with_name_nested(MAX_DEPTH), tmp_path / "out", "repair")
    _assert_one_line_refusal(code, err, tmp_path / "out", [f"nested more than {MAX_DEPTH} deep"])


# ------------------------------------------------------------------ absurd numbers and ids
def test_a_5000_digit_id_names_the_field(tmp_path, capsys):
    text = _native_text().replace('"id": 1,', '"id": ' + "7" * 5000 + ",", 1)
    path = _write(tmp_path, text)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", [str(path), "points[0].id", "5000 characters"])


def test_a_5000_digit_coordinate_names_the_field(tmp_path, capsys):
    text = _native_text().replace('"xyz": [0, 0, 0]', '"xyz": [0, 1.' + "0" * 5000 + ", 0]", 1)
    path = _write(tmp_path, text)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["points[0].xyz[1]", "5002 characters"])


def test_a_5000_digit_number_in_yaml_names_the_line(tmp_path, capsys):
    path = _write(tmp_path, "format: shipcad\nversion: 1\ntolerance: " + "9" * 5000 + "\n", "bad.yaml")
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["line 3", "5000 characters"])


BIG = int("7" * 40)


@pytest.mark.parametrize("where,entity", [
    (lambda d: d["plates"][0].update(id=BIG), "plate #1"),
    (lambda d: d["rods"][0].update(id=BIG), "rod #1"),
    (lambda d: d["response_points"][0].update(id=BIG), "response point #1"),
    (lambda d: d["lines"][0].update(id=BIG), "line #1"),
    (lambda d: d["points"][0].update(id=BIG), "point #1"),
    (lambda d: d["plates"][0].update(corners=[BIG, 2, 3, 4]), "plate 1"),
], ids=["plate", "rod", "response-point", "line", "point", "corner"])
def test_a_40_digit_id_is_refused_naming_entity_and_id(tmp_path, capsys, where, entity):
    doc = native_base()
    where(doc)
    path = _write(tmp_path, json.dumps(doc))
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", [entity, str(BIG), str(MAX_ID)])


def test_a_40_digit_legacy_point_id_is_refused(tmp_path, capsys):
    doc = legacy_base()
    doc["Points"][str(BIG)] = doc["Points"].pop("0")
    doc["Surfaces"]["0"] = [BIG, 1, 2, 3]
    path = _write(tmp_path, json.dumps(doc))
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["Points", str(BIG), str(MAX_ID)])


def test_the_largest_id_is_accepted(tmp_path, capsys):
    doc = native_base()
    doc["points"][0]["id"] = MAX_ID
    doc["plates"][0]["corners"][0] = MAX_ID
    doc["plates"][0]["id"] = MAX_ID
    path = _write(tmp_path, json.dumps(doc))
    assert main(["validate", str(path), "-q"]) == 0, capsys.readouterr().err


# ------------------------------------------------------------------ repeated keys
def test_a_repeated_top_level_key_is_refused_naming_it(tmp_path, capsys):
    path = _write(tmp_path, _native_text()[:-1] + ', "rods": []}')
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["top level", 'key "rods" is given twice'])


def test_a_repeated_key_inside_an_entity_names_where(tmp_path, capsys):
    text = _native_text().replace('"thickness": 10', '"thickness": 10, "thickness": 12', 1)
    path = _write(tmp_path, text)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["plates[0]", 'key "thickness" is given twice'])


def test_a_repeated_legacy_point_is_refused(tmp_path, capsys):
    text = json.dumps(legacy_base()).replace('"Points": {', '"Points": {"3": [5, 5, 5], ', 1)
    path = _write(tmp_path, text)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["Points", 'key "3" is given twice'])


def test_a_repeated_yaml_key_is_refused_naming_key_and_line(tmp_path, capsys):
    path = _write(tmp_path, "format: shipcad\nversion: 1\nrods: []\npoints: []\nrods: []\n", "bad.yaml")
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["line 5", 'key "rods" is given twice'])


# ------------------------------------------------------------------ YAML aliases
def test_a_yaml_alias_bomb_is_refused_at_once(tmp_path, capsys):
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 10)]
    path = _write(tmp_path, "format: shipcad\nversion: 1\n" + "\n".join(lines) + "\n", "bomb.yaml")
    start = time.perf_counter()
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    assert time.perf_counter() - start < 5
    _assert_one_line_refusal(code, err, tmp_path / "out", [str(path), "line 4", "aliases (*a0)"])


def test_yaml_without_aliases_still_reads(tmp_path, capsys):
    import yaml

    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump(native_base()))
    assert main(["validate", str(path), "-q"]) == 0, capsys.readouterr().err


# ------------------------------------------------------------------ text no output can write
@pytest.mark.parametrize("suffix,text,where", [
    (".json", _native_text(name="\ud800"), "name"),
    (".json", json.dumps({**native_base(), "plates": [{**native_base()["plates"][0], "kind": "web\udfff"}]}),
     "plates[0].kind"),
    (".json", _native_text()[:-1] + ', "\\udc80": 1}', "key [\"\\udc80\"]"),
    (".yaml", 'format: shipcad\nversion: 1\nname: "ship \\ud800"\n', "name"),
], ids=["json-name", "json-nested", "json-key", "yaml-name"])
def test_a_lone_surrogate_is_refused_naming_the_field(tmp_path, capsys, suffix, text, where):
    path = _write(tmp_path, text, "bad" + suffix)
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", [str(path), where, "surrogate"])


# ------------------------------------------------------------------ NaN in the input: no numpy warnings
@pytest.mark.parametrize("mutate,expected", [
    (lambda d: d["points"][0]["xyz"].__setitem__(0, float("nan")), "point 1"),
    (lambda d: d["response_points"][0]["xyz"].__setitem__(2, float("nan")), "response point 1"),
    (lambda d: d["plates"][1]["openings"][0].__setitem__("x", float("nan")), "plate 2 opening 1"),
], ids=["point", "response-point", "opening"])
def test_nan_in_the_input_gives_only_the_error(tmp_path, capsys, mutate, expected):
    doc = native_base()
    mutate(doc)
    path = _write(tmp_path, json.dumps(doc))
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", [expected, "NaN"])


# ------------------------------------------------------------------ as a user sees it
@pytest.mark.parametrize("name,text,expected", [
    ("deep.json", "[" * 100_000 + "]" * 100_000, "nested more than"),
    ("surrogate.json", _native_text(name="\ud800"), "surrogate"),
    ("id.json", _native_text().replace('"id": 1,', '"id": ' + "1" * 5000 + ",", 1), "5000 characters"),
], ids=["deep", "surrogate", "5000-digits"])
def test_hostile_files_through_a_subprocess(tmp_path, name, text, expected):
    path = _write(tmp_path, text, name)
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "shipcad", "run", str(path), "-o", str(out), "-q"],
                            capture_output=True, text=True, timeout=120)
    _assert_one_line_refusal(result.returncode, result.stderr, out, [expected])
    assert result.stdout == ""


@pytest.mark.parametrize("name", ["ship\nname", "ship\x1b[31m", "nul\x00", "del\x7f"], ids=["newline", "escape", "nul", "del"])
def test_control_characters_in_text_are_refused(tmp_path, capsys, name):
    path = _write(tmp_path, _native_text(name=name))
    code, err = _run_in_process(capsys, path, tmp_path / "out")
    _assert_one_line_refusal(code, err, tmp_path / "out", ["name", "control character"])
