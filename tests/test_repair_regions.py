"""The fuse by regions (shipcad/repair/regions.py) gives what the one fuse gives.

Each model is repaired twice: as the pipeline fuses it (one operation: these models are
small) and with regions of a few shapes, so that nearly every plate lies on a region's
border. The two results must be valid with the same faces, edges and vertices (counts,
and each with the same role, sources, divisions and size), the same area, the same
topology counts, and a BREP that OCCT reads back with the same counts. A large grid
fuses by regions without being asked; each repair step reports its cost.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from fixtures.generators import grid_structure
from shipcad.api import load
from shipcad.repair import repair

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"
FIXTURES = ["deck_panel", "double_bottom_dirty", "warped_patch", "grid_4x4"]


def _entities(manifest) -> dict[str, dict[tuple, list[tuple[float, ...]]]]:
    """Every face, edge and vertex as what it is (role, sources, ...) with its sizes and
    place, not its number (the numbering of a few edges may differ where a face's wire
    starts elsewhere)."""
    out: dict[str, dict] = {"faces": {}, "edges": {}, "vertices": {}}
    for f in manifest.faces:
        key = (f.role, tuple((s.kind, s.id) for s in f.sources), None if f.web is None else (f.web.web, f.web.strip),
               f.thickness, round(f.target_size, 3), len(f.embedded_edges), len(f.embedded_vertices))
        out["faces"].setdefault(key, []).append((f.area, *f.centroid))
    for e in manifest.edges:
        key = (tuple(e.roles), tuple(sorted((s.kind, s.id) for s in e.sources)), e.divisions, e.rod)
        out["edges"].setdefault(key, []).append((e.length, *e.midpoint))
    for v in manifest.vertices:
        key = (tuple(v.roles), tuple(sorted((s.kind, s.id) for s in v.sources)))
        out["vertices"].setdefault(key, []).append(tuple(v.xyz))
    return out


def _unmatched(ours: list, theirs: list, tolerance: float = 1e-3) -> list:
    """Entries of `ours` with no entry of `theirs` within `tolerance` (each used once)."""
    left = list(theirs)
    missing = []
    for values in sorted(ours):
        k = next((k for k, other in enumerate(left)
                  if all(abs(a - b) <= tolerance * max(1.0, abs(b)) for a, b in zip(values, other))), None)
        if k is None:
            missing.append(values)
        else:
            left.pop(k)
    return missing


def _brep_counts(shape) -> tuple[int, int, int]:
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX

    from shipcad.repair.fuse import shape_map

    return tuple(shape_map(shape, kind).Extent() for kind in (TopAbs_FACE, TopAbs_EDGE, TopAbs_VERTEX))


def _same_repair(path: Path, shapes_per_region: int) -> None:
    model, _ = load(path)
    one = repair(model)
    regions = repair(model, shapes_per_region=shapes_per_region)
    assert "regions" not in one.report["fuse"]
    assert regions.report["fuse"]["cells_fused"] >= 2, regions.report["fuse"]
    assert one.report["valid"] and regions.report["valid"]
    assert regions.report["counts"]["output"] == one.report["counts"]["output"]
    assert _brep_counts(regions.shape) == _brep_counts(one.shape)
    assert regions.report["area"]["output_mm2"] == pytest.approx(one.report["area"]["output_mm2"], rel=1e-9)
    theirs, ours = _entities(one.manifest), _entities(regions.manifest)
    for kind in ours:
        assert ours[kind].keys() == theirs[kind].keys(), kind
        for key, values in ours[kind].items():
            assert len(values) == len(theirs[kind][key]), (kind, key)
            assert not _unmatched(values, theirs[kind][key]), (kind, key, _unmatched(values, theirs[kind][key])[:3])
    assert regions.report["warnings"] == one.report["warnings"]


@pytest.mark.parametrize("name", FIXTURES)
def test_regions_give_the_one_fuse_on_fixtures(name):
    _same_repair(ROOT / "fixtures" / f"{name}.json", shapes_per_region=12)


@pytest.mark.parametrize("name", ["G1", "G2", "W1"])
def test_regions_give_the_one_fuse_on_reference(name):
    path = REFERENCE / f"{name}.json"
    if not path.exists():
        pytest.skip("../shared/reference is absent")
    _same_repair(path, shapes_per_region=40)


def test_a_large_model_fuses_by_regions_and_reports_each_step(tmp_path):
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(grid_structure(8, 8)))
    model, _ = load(path)
    repaired = repair(model)
    fuse = repaired.report["fuse"]
    assert fuse["cells_fused"] >= 2 and fuse["regions"][0] * fuse["regions"][1] >= 2, fuse
    assert repaired.report["valid"]
    steps = repaired.report["resources"]
    assert list(steps) == [f"repair.{s}" for s in ("snap", "layouts", "build", "fuse", "describe", "sharp_corners")]
    for name, cost in steps.items():
        assert cost["seconds"] >= 0 and cost["cpu_seconds"] >= 0, name
        assert 0 < cost["stage_peak_rss_mb"] <= cost["peak_rss_mb"], (name, cost)
        assert cost["rss_mb"] <= cost["stage_peak_rss_mb"] + 1, (name, cost)
    # the fuse needs memory beyond the shapes it is given
    assert steps["repair.fuse"]["stage_peak_rss_mb"] > steps["repair.snap"]["rss_mb"]
