import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"
FIXTURES = ROOT / "fixtures"

REFERENCE_AREA_M2 = {"G1": 190.805, "G2": 39.471, "W1": 23.231}


def reference_file(name: str) -> Path:
    path = REFERENCE / f"{name}.json"
    if not path.exists():
        pytest.skip(f"../shared/reference/{name}.json is not here")
    return path


def square_panel(**overrides) -> dict:
    """A 2000 x 1000 deck plate with a 400 mm web standing on it: the smallest structure."""
    doc = {
        "format": "shipcad", "version": 1, "name": "panel",
        "points": [
            {"id": 1, "xyz": [0, 0, 0]}, {"id": 2, "xyz": [2000, 0, 0]},
            {"id": 3, "xyz": [2000, 1000, 0]}, {"id": 4, "xyz": [0, 1000, 0]},
            {"id": 5, "xyz": [0, 500, 0]}, {"id": 6, "xyz": [2000, 500, 0]},
            {"id": 7, "xyz": [2000, 500, -400]}, {"id": 8, "xyz": [0, 500, -400]},
            {"id": 9, "xyz": [0, 250, 0]}, {"id": 10, "xyz": [2000, 250, 0]},
        ],
        "plates": [
            {"id": 1, "corners": [1, 2, 3, 4], "thickness": 10},
            {"id": 2, "corners": [8, 7, 6, 5], "kind": "web", "thickness": 8,
             "openings": [{"x": 1000, "y": 200, "a": 200, "b": 0, "r": 60}]},
        ],
        "rods": [{"id": 1, "points": [9, 10]}],
        "response_points": [{"id": 1, "xyz": [500, 800, 0]}],
        "mesh": {"target_size": 100},
    }
    doc.update(overrides)
    return doc


@pytest.fixture
def write_doc(tmp_path):
    def write(doc, name="input.json"):
        path = tmp_path / name
        path.write_text(json.dumps(doc))
        return path

    return write
