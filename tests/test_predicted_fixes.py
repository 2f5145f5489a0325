"""`validate` says what the repair will fix (issue 7, item 3), and the repair report's
area section explains what merged duplicates took away."""
import json

import pytest

from conftest import FIXTURES, reference_file, square_panel
from shipcad.api import load
from shipcad.cli import main
from shipcad.readers import from_data
from shipcad.repair import repair
from shipcad.validate import is_predicted_fix, validate


def first_entities(report) -> list[str]:
    return sorted(f["entities"][0] for f in report["fixes"])


def predicted_entities(warnings) -> list[str]:
    return sorted(w.split(":")[0] for w in warnings if is_predicted_fix(w))


@pytest.mark.parametrize("name", ["deck_panel_dirty", "double_bottom_dirty", "warped_patch_dirty"])
def test_validate_predicts_every_fix_the_repair_makes_on_the_dirty_fixtures(name):
    model, warnings = load(FIXTURES / f"{name}.json")
    report = repair(model).report
    assert report["fixes"]
    assert predicted_entities(warnings) == first_entities(report)


def test_validate_predicts_the_fixes_of_the_repair_on_G1_overlaps_included():
    model, warnings = load(reference_file("G1"))
    report = repair(model).report
    assert {f["kind"] for f in report["fixes"]} >= {"merged_overlap", "snapped_to_plate"}
    assert predicted_entities(warnings) == first_entities(report)


def test_the_predictions_name_both_entities_and_what_the_repair_does(tmp_path, capsys):
    doc = square_panel()
    doc["points"].append({"id": 40, "xyz": [2000, 0.8, 0]})  # 0.8 mm from point 2
    doc["plates"].append({"id": 9, "corners": [1, 40, 3, 4], "thickness": 10})  # plate 1 again
    doc["points"] += [{"id": 41, "xyz": [0, 600, 1.5]}, {"id": 42, "xyz": [2000, 600, 1.5]}]
    doc["rods"].append({"id": 2, "points": [41, 42]})  # 1.5 mm above the deck
    path = tmp_path / "slips.json"
    path.write_text(json.dumps(doc))
    assert main(["validate", str(path), "--json"]) == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert ("plate 9: duplicates plate 1 (corners within 0.8 mm); the repair will merge it into plate 1"
            in warnings), warnings
    assert "point 40: 0.8 mm from point 2; the repair will merge it into point 2" in warnings
    assert "point 41: 1.5 mm off the plane of plate 1; the repair will snap it onto that plate" in warnings
    assert "point 42: 1.5 mm off the plane of plate 1; the repair will snap it onto that plate" in warnings
    assert all(is_predicted_fix(w) for w in warnings), warnings


def test_a_clean_structure_gets_no_prediction():
    assert validate(from_data(square_panel())) == []


def test_the_area_error_is_measured_without_the_duplicates_which_are_listed_apart():
    doc = square_panel()
    doc["plates"].append({"id": 9, "corners": [3, 4, 1, 2], "thickness": 10})
    model = from_data(doc)
    validate(model)
    area = repair(model).report["area"]
    clean = repair(from_data(square_panel())).report["area"]
    assert area["input_mm2"] == pytest.approx(clean["input_mm2"])
    assert area["relative_error"] == pytest.approx(clean["relative_error"], abs=1e-9)
    assert area["input_with_duplicates_mm2"] == pytest.approx(clean["input_mm2"] + 2000 * 1000)
    assert area["duplicates_mm2"] == pytest.approx(2000 * 1000)
    assert area["duplicates"] == [{"entity": "plate 9", "merged_into": "plate 1", "area_mm2": pytest.approx(2e6)}]
    with_duplicates = (area["output_mm2"] - area["input_mm2"] - 2e6) / (area["input_mm2"] + 2e6)
    assert area["relative_error_with_duplicates"] == pytest.approx(with_duplicates)  # the old report's figure
    assert "duplicates" not in clean and "input_with_duplicates_mm2" not in clean
