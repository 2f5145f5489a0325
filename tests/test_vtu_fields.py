"""The quality fields of mesh.vtu (docs/vtu-fields.md) and the per-element measures
behind them (metrics/elements.py).

mesh.vtu of a real run is read back with meshio and every field checked against the
measures recomputed here, element by element, with plain trigonometry on the points
meshio read (not with `metrics`); the rule bits are checked on elements built to
break one rule each.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

from metrics.elements import BIT, RULE_BITS, element_quality, rules_broken

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ independent measures
def corner_angles(corners: list[np.ndarray]) -> list[float]:
    out = []
    for k, p in enumerate(corners):
        a, b = corners[k - 1] - p, corners[(k + 1) % len(corners)] - p
        cos = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
        out.append(math.degrees(math.acos(max(-1.0, min(1.0, cos)))))
    return out


def warp_deg(c: list[np.ndarray]) -> float:
    def between(n1, n2):
        cos = float(np.dot(n1, n2) / (np.linalg.norm(n1) * np.linalg.norm(n2)))
        return math.degrees(math.acos(max(-1.0, min(1.0, cos))))

    split_02 = between(np.cross(c[1] - c[0], c[2] - c[0]), np.cross(c[2] - c[0], c[3] - c[0]))
    split_13 = between(np.cross(c[2] - c[1], c[3] - c[1]), np.cross(c[3] - c[1], c[0] - c[1]))
    return max(split_02, split_13)


def expected(corners: list[np.ndarray]) -> dict:
    angles = corner_angles(corners)
    edges = [float(np.linalg.norm(corners[(k + 1) % len(corners)] - corners[k])) for k in range(len(corners))]
    quad = len(corners) == 4
    aspect = max(edges) / min(edges)
    bits = 0
    if quad:
        bits |= BIT["quad_angle"] if min(angles) < 45 - 1e-6 or max(angles) > 135 + 1e-6 else 0
        bits |= BIT["quad_aspect"] if aspect > 3 + 1e-9 else 0
        bits |= BIT["quad_warp"] if warp_deg(corners) > 10 + 1e-6 else 0
    else:
        bits |= BIT["tria_aspect"] if aspect > 5 + 1e-9 else 0
    bits |= BIT["angle_below_10"] if min(angles) < 10 - 1e-6 else 0
    bits |= BIT["aspect_above_10"] if aspect > 10 + 1e-9 else 0
    return {"eta": max(1 - max(abs(90 - a) for a in angles) / 90, 0) if quad else -1.0, "aspect_ratio": aspect,
            "min_angle": min(angles), "max_angle": max(angles), "warp": warp_deg(corners) if quad else 0.0,
            "violations": bits}


# ------------------------------------------------------------------ a real run's mesh.vtu
@pytest.fixture(scope="module")
def deck(tmp_path_factory):
    out = tmp_path_factory.mktemp("vtu") / "deck"
    run = subprocess.run([sys.executable, "-m", "shipcad", "run", str(ROOT / "fixtures" / "deck_panel.json"), "-o",
                          str(out), "-q"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode in (0, 3), run.stderr
    return out


def test_every_quality_field_matches_measures_computed_apart(deck):
    m = meshio.read(deck / "mesh.vtu")
    shells = [(b.type, b.data) for b in m.cells if b.type in ("quad", "triangle")]
    fields = {k: np.concatenate(v) for k, v in m.cell_data.items()}
    assert {"eta", "aspect_ratio", "min_angle", "max_angle", "warp", "violations", "source_id", "kind",
            "thickness", "material"} <= set(fields)
    k = 0
    checked = {"quad": 0, "triangle": 0}
    bits_seen = 0
    for kind, cells in shells:
        for conn in cells:
            want = expected([m.points[i] for i in conn])
            for key in ("eta", "aspect_ratio", "min_angle", "max_angle", "warp"):
                assert fields[key][k] == pytest.approx(want[key], abs=1e-6), (kind, k, key)
            assert int(fields["violations"][k]) == want["violations"], (kind, k)
            bits_seen |= want["violations"]
            k += 1
            checked[kind] += 1
    assert checked["quad"] > 1000 and checked["triangle"] > 0
    assert bits_seen, "the deck panel breaks no rule: the bit field went untested"
    beams = fields["element_id"].size - k
    assert beams > 0
    for key in ("eta", "aspect_ratio", "min_angle", "max_angle", "warp"):
        assert (fields[key][k:] == -1).all(), key
    assert (fields["violations"][k:] == 0).all()
    # no materials in the dictionary: every plate the default steel, the one material (1)
    assert (fields["material"][:k] == 1).all()


def test_the_fields_agree_with_the_report_and_the_groups(deck):
    import json

    report = json.loads((deck / "report.json").read_text())
    m = meshio.read(deck / "mesh.vtu")
    fields = {k: np.concatenate(v) for k, v in m.cell_data.items()}
    q = report["scores"]["quality"]
    n_shells = q["n_elements"]
    eta = fields["eta"][:q["n_quads"]]
    assert 100 * eta.mean() == pytest.approx(q["eta_bar"], abs=1e-9)
    assert fields["min_angle"][:n_shells].min() == pytest.approx(q["min_angle_deg"], abs=1e-9)
    assert fields["max_angle"][:n_shells].max() == pytest.approx(q["max_angle_deg"], abs=1e-9)
    class_rules = BIT["quad_angle"] | BIT["quad_aspect"] | BIT["tria_aspect"] | BIT["quad_warp"]
    assert int(np.count_nonzero(fields["violations"][:n_shells] & class_rules)) == q["n_rule_violations"]
    # thickness and kind by source plate, as the manifest says
    manifest = json.loads((deck / "manifest.json").read_text())
    thickness = {s["id"]: f["thickness"] for f in manifest["faces"] for s in f["sources"] if s["kind"] == "plate"}
    for sid, t, kind in zip(fields["source_id"][:n_shells], fields["thickness"][:n_shells], fields["kind"][:n_shells]):
        assert kind == 0 and t == thickness[int(sid)]


# ------------------------------------------------------------------ one rule broken at a time
def quality_of(points, quads=(), trias=(), **kw):
    return element_quality(np.array(points, dtype=float), np.array(quads, dtype=np.int64).reshape(-1, 4),
                           np.array(trias, dtype=np.int64).reshape(-1, 3), **kw)


@pytest.mark.parametrize("points, rules", [
    ([(0, 0, 0), (3, 0, 0), (3, 1, 0), (0, 1, 0)], []),  # 3:1 is the limit itself
    ([(0, 0, 0), (3.5, 0, 0), (3.5, 1, 0), (0, 1, 0)], ["quad_aspect"]),
    ([(0, 0, 0), (1, 0, 0), (1 + math.cos(math.radians(40)), math.sin(math.radians(40)), 0),
      (math.cos(math.radians(40)), math.sin(math.radians(40)), 0)], ["quad_angle"]),
    ([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)], ["quad_angle", "quad_warp", "folded"]),  # a bow tie: its halves face apart
    ([(0, 0, 0), (1, 0, 0), (1, 1, 0.4), (0, 1, 0)], ["quad_warp"]),
    ([(0, 0, 0), (12, 0, 0), (12, 1, 0), (0, 1, 0)], ["quad_aspect", "aspect_above_10"]),
])
def test_each_quad_breaks_the_rules_it_should(points, rules):
    q = quality_of(points, quads=[(0, 1, 2, 3)])
    assert rules_broken(int(q["violations"][0])) == rules


def test_triangle_bits_and_the_web_mask():
    points = [(0, 0, 0), (1, 0, 0), (0.5, 0.8, 0), (6, 0.3, 0), (20, 0, 0)]
    q = quality_of(points, trias=[(0, 1, 2), (0, 3, 1), (0, 4, 2)], tria_on_web=[False, True, False])
    assert rules_broken(int(q["violations"][0])) == []
    assert rules_broken(int(q["violations"][1])) == ["tria_aspect", "angle_below_10", "tria_on_web"]
    assert "aspect_above_10" in rules_broken(int(q["violations"][2]))
    assert np.isnan(q["eta"]).all() and (q["warp_deg"] == 0).all()
    assert q["angle_deviation_deg"][0] == pytest.approx(max(abs(a - 60) for a in corner_angles(
        [np.array(p, dtype=float) for p in points[:3]])))


def test_every_bit_is_one_power_of_two_documented():
    values = [v for v, _, _ in RULE_BITS]
    assert values == [1 << k for k in range(len(values))]
    docs = (ROOT / "docs" / "vtu-fields.md").read_text()
    for value, key, _ in RULE_BITS:
        assert f"| {value} | `{key}` |" in docs, key
    for name in ("eta", "aspect_ratio", "min_angle", "max_angle", "warp", "violations", "source_id", "kind",
                 "thickness", "material", "element_id", "point_id"):
        assert f"`{name}`" in docs, name


# ------------------------------------------------------------------ what ParaView reads
def test_vtk_reads_the_fields_and_its_own_quality_filter_agrees(deck):
    """VTK's own XML reader (ParaView's) finds every field, and VTK's mesh-quality filter
    (Verdict) gives the same smallest and largest angles and edge ratios."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(deck / "mesh.vtu"))
    reader.Update()
    grid = reader.GetOutput()
    cell_data = grid.GetCellData()
    ours = {cell_data.GetArrayName(k): vtk_to_numpy(cell_data.GetArray(k)) for k in range(cell_data.GetNumberOfArrays())}
    assert {"eta", "aspect_ratio", "min_angle", "max_angle", "warp", "violations", "source_id", "kind", "thickness",
            "material", "element_id"} <= set(ours)
    types = np.array([grid.GetCellType(k) for k in range(grid.GetNumberOfCells())])
    shells = np.isin(types, (vtk.VTK_QUAD, vtk.VTK_TRIANGLE))
    assert shells.sum() > 1000

    def verdict(set_measures) -> np.ndarray:
        quality = vtk.vtkMeshQuality()
        quality.SetInputData(grid)
        set_measures(quality)
        quality.Update()
        return vtk_to_numpy(quality.GetOutput().GetCellData().GetArray("Quality"))

    for ours_key, quad, tria in (
            ("min_angle", "SetQuadQualityMeasureToMinAngle", "SetTriangleQualityMeasureToMinAngle"),
            ("max_angle", "SetQuadQualityMeasureToMaxAngle", "SetTriangleQualityMeasureToMaxAngle"),
            ("aspect_ratio", "SetQuadQualityMeasureToEdgeRatio", "SetTriangleQualityMeasureToEdgeRatio")):
        theirs = verdict(lambda q: (getattr(q, quad)(), getattr(q, tria)()))
        np.testing.assert_allclose(ours[ours_key][shells], theirs[shells], rtol=1e-6, atol=1e-6, err_msg=ours_key)
    quads = types == vtk.VTK_QUAD
    lo = verdict(lambda q: q.SetQuadQualityMeasureToMinAngle())[quads]
    hi = verdict(lambda q: q.SetQuadQualityMeasureToMaxAngle())[quads]
    np.testing.assert_allclose(ours["eta"][quads], np.maximum(1 - np.maximum(90 - lo, hi - 90) / 90, 0), atol=1e-6)
