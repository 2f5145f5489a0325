"""bench/legacy.py: a model of our schema written as legacy pyREMAKEmsh JSON reads back
(through our legacy reader) as the same plates, openings, rods and mesh sizes."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import pytest

from conftest import FIXTURES, ROOT
from fixtures.generators import grid_structure
from shipcad import api

sys.path.insert(0, str(ROOT / "bench"))
from legacy import LegacyError, to_legacy  # noqa: E402


def _plates(model, flange_as_regular: bool = False) -> list:
    """Every plate by its kind, its corners' coordinates and its openings (the legacy
    reader gives reassembled webs ids of their own)."""
    out = []
    for plate in model.plates.values():
        kind = "regular" if flange_as_regular and plate.kind == "flange" and not plate.openings else plate.kind
        corners = tuple(sorted(tuple(round(c, 6) for c in model.points[c].xyz) for c in plate.corners))
        out.append((kind, corners, tuple((o.x, o.y, o.phi, o.a, o.b, o.r) for o in plate.openings)))
    return sorted(out)


@pytest.mark.parametrize("source", ["grid", "double_bottom.json"])
def test_a_model_written_as_legacy_reads_back_as_the_same_plates(source, tmp_path):
    native = tmp_path / "native.json"
    if source == "grid":
        native.write_text(json.dumps(grid_structure(2, 2)))
    else:
        native.write_text((FIXTURES / source).read_text())
    model, _ = api.load(native)
    legacy = tmp_path / "legacy.json"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "legacy.py"), str(native), str(legacy)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    data = json.loads(legacy.read_text())
    webs = [p for p in model.plates.values() if p.kind == "web"]
    assert webs and len(data["WebSurfaces"]) == 4 * len(webs)
    back, _ = api.load(legacy)
    assert _plates(back) == _plates(model, flange_as_regular=True)
    assert sorted(r.points for r in back.rods.values()) == sorted(r.points for r in model.rods.values())
    assert (back.hints.min_size, back.hints.max_size) == (model.hints.min_size, model.hints.max_size)
    heights = {round(float(sum((a - b) ** 2 for a, b in zip(model.points[w.corners[3]].xyz,
                                                            model.points[w.corners[0]].xyz))) ** 0.5 / 4, 6)
               for w in webs}
    assert data["DistancesForMeshSize"] == sorted(heights)


def test_a_web_the_format_cannot_hold_is_refused_by_name():
    model, _ = api.load(FIXTURES / "deck_panel.json")
    web = next(p for p in model.plates.values() if p.kind == "web")
    model.plates[web.id] = replace(web, corners=web.corners[:3])
    with pytest.raises(LegacyError, match=rf"plate {web.id}: a web of 3 corners"):
        to_legacy(model)


def test_a_bad_dictionary_is_refused_in_one_line_without_output(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"Points": {"0": [0, 0, 0]}, "Surfaces": {"1": [0, 5, 6]}}))
    out = tmp_path / "out.json"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "legacy.py"), str(bad), str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.strip() == "bench/legacy.py: Surfaces 1: corner point 5 does not exist"
