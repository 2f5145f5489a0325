"""The cells of a fuse by regions fused in child processes (shipcad/repair/cells.py):
the same files whatever the number of processes, and the history a child sends back
answers as the cell's own fuse does."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from fixtures.generators import grid_structure
from shipcad.api import load, write_repair
from shipcad.repair import regions, repair

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"


def _files(path: Path, jobs: int, monkeypatch, out: Path, shapes_per_region: int | None) -> dict[str, str]:
    monkeypatch.setattr(regions, "default_jobs", lambda: jobs)
    model, _ = load(path)
    repaired = repair(model, shapes_per_region=shapes_per_region)
    assert repaired.report["valid"]
    assert repaired.report["fuse"]["cells_fused"] >= 2, repaired.report["fuse"]
    write_repair(repaired, out / f"jobs{jobs}")
    return {name: hashlib.sha256((out / f"jobs{jobs}" / name).read_bytes()).hexdigest()
            for name in ("geometry.brep", "manifest.json")}


@pytest.mark.parametrize("name,per_region", [("grid_4x4", 12), ("double_bottom_dirty", 12)])
def test_the_same_files_whatever_the_number_of_processes(name, per_region, monkeypatch, tmp_path):
    path = ROOT / "fixtures" / f"{name}.json"
    one = _files(path, 1, monkeypatch, tmp_path, per_region)
    assert _files(path, 2, monkeypatch, tmp_path, per_region) == one
    assert _files(path, 3, monkeypatch, tmp_path, per_region) == one


def test_a_grid_fused_by_regions_of_its_own_size_in_two_processes(monkeypatch, tmp_path):
    """A grid large enough to fuse by regions without being asked, on 1 and 2 processes."""
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(grid_structure(8, 8)))
    one = _files(path, 1, monkeypatch, tmp_path, None)
    assert _files(path, 2, monkeypatch, tmp_path, None) == one


def test_a_cells_history_read_back_answers_as_its_fuse():
    """Every sub-shape of a cell's arguments: the images the child's maps give, in the
    result read back, are the images of its own fuse (same index, same orientation)."""
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    from shipcad.repair.cells import decoded, encoded
    from shipcad.repair.fuse import compound, general_fuse_shapes
    from test_fuse_history import _pieces

    pieces, fuzzy = _pieces(ROOT / "fixtures" / "deck_panel.json")
    arguments = [p.shape for p in pieces]
    fused = general_fuse_shapes(arguments, fuzzy, parallel=False)
    back = decoded(arguments, encoded(arguments, fused))
    here, there = TopTools_IndexedMapOfShape(), TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(fused.result, here)
    TopExp.MapShapes_s(back.result, there)
    assert here.Extent() == there.Extent()
    everything = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(compound(arguments), everything)
    changed = 0
    for i in range(1, everything.Extent() + 1):
        for shape in (everything.FindKey(i), everything.FindKey(i).Reversed()):
            mine = fused.images(shape)
            theirs = back.images(shape)
            if all(here.FindIndex(s) for s in mine):
                assert [(here.FindIndex(s), s.Orientation()) for s in mine] == \
                       [(there.FindIndex(s), s.Orientation()) for s in theirs]
                changed += any(not s.IsSame(shape) for s in mine)
            else:  # a wire or compound: no history, answered as itself
                assert [s.IsEqual(shape) for s in theirs] == [True]
    assert changed > 100
