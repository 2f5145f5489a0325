"""Webs exactly `elements_across_web` elements across, as a surveyor counts them (lines
across the height at nine positions along every web), on small structures built with
the fixtures' builder: a web ending on a deeper web, two webs crossing, a tapered
bracket, a web with openings; and the quality flag that this count raises."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fixtures.generators import _Builder, opening
from mesher import checks
from mesher import manifest as manifest_io
from mesher.fullquad import full_quad
from mesher.stage import MeshSettings, opening_band, quality_flag, run_stage, score, summary_lines

ROOT = Path(__file__).resolve().parents[1]


def t_on_deeper() -> dict:
    """A deck over a 600 mm web along x (plate 3) and a 400 mm web along y (plate 4)
    ending on it at x = 2200: the shallow web's bottom corner lies inside the deep web."""
    b = _Builder("t-on-deeper", {"target_size": 100, "elements_across_web": 4})
    b.plate([(0, 0, 0), (4000, 0, 0), (4000, 1500, 0), (0, 1500, 0)], "regular", 10)
    b.plate([(0, 1500, 0), (4000, 1500, 0), (4000, 3000, 0), (0, 3000, 0)], "regular", 10)
    b.plate([(0, 1500, 0), (4000, 1500, 0), (4000, 1500, -600), (0, 1500, -600)], "web", 12)
    b.plate([(2200, 1500, 0), (2200, 3000, 0), (2200, 3000, -400), (2200, 1500, -400)], "web", 10)
    return b.build()


def crossing() -> dict:
    """Two 400 mm webs crossing at (2200, 1500): plate 5 along x, plate 6 along y with a
    slot, whose strips are re-split round it (so their split points differ from 5's)."""
    b = _Builder("crossing", {"target_size": 100, "elements_across_web": 4})
    for x0, x1 in ((0, 2200), (2200, 4000)):
        for y0, y1 in ((0, 1500), (1500, 3000)):
            b.plate([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)], "regular", 10)
    b.plate([(0, 1500, 0), (4000, 1500, 0), (4000, 1500, -400), (0, 1500, -400)], "web", 12)
    b.plate([(2200, 0, 0), (2200, 3000, 0), (2200, 3000, -400), (2200, 0, -400)], "web", 10,
            [opening(700, 220, a=200, b=0, r=90)])
    return b.build()


def bracket() -> dict:
    """A tapered bracket (plate 3: 350 long, 230 high at the wall, 100 at its toe)."""
    b = _Builder("bracket", {"target_size": 50, "elements_across_web": 4})
    b.plate([(0, 0, 0), (1000, 0, 0), (1000, 1000, 0), (0, 1000, 0)], "regular", 10)
    b.plate([(0, 500, 0), (1000, 500, 0), (1000, 500, 400), (0, 500, 400)], "regular", 10)
    b.plate([(500, 500, 0), (500, 850, 0), (500, 850, 100), (500, 500, 230)], "web", 10)
    return b.build()


def with_openings() -> dict:
    """A 500 mm web (plate 2) with a rounded rectangle and a circle."""
    b = _Builder("with-openings", {"target_size": 100, "elements_across_web": 4})
    b.plate([(0, 0, 0), (4000, 0, 0), (4000, 2000, 0), (0, 2000, 0)], "regular", 10)
    b.plate([(0, 1000, 0), (4000, 1000, 0), (4000, 1000, -500), (0, 1000, -500)], "web", 10,
            [opening(1700, 250, a=300, b=100, r=60), opening(2900, 250, r=120)])
    return b.build()


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """name -> (repaired folder, manifest, StageResult with gmsh-pp), made once."""
    from shipcad.api import repair_file

    folders, results = {}, {}

    def get(name: str, backend: str = "gmsh-pp"):
        if name not in folders:
            root = tmp_path_factory.mktemp(name)
            source = root / f"{name}.json"
            source.write_text(json.dumps(globals()[name]()))
            repair_file(source, root / "repaired", force=True)
            folders[name] = root / "repaired"
        if (name, backend) not in results:
            folder = folders[name]
            man = manifest_io.read(folder / "manifest.json")
            results[(name, backend)] = (folder, man, run_stage(folder, MeshSettings(backend=backend)))
        return results[(name, backend)]

    return get


def _web_elements(mesh, man, web):
    faces = [f.index for f in man.faces if f.role == "web_strip" and f.web.web == web]
    return mesh.quads[np.isin(mesh.quad_face, faces)], mesh.trias[np.isin(mesh.tria_face, faces)]


def test_a_web_ending_on_a_deeper_web_is_four_across_everywhere(staged):
    folder, man, result = staged("t_on_deeper")
    cs = result.report["scores"]["web_cross_sections"]
    assert cs["webs"] == 2 and cs["cross_sections"] == 18
    # before the cuts the deep web was 5 across at all nine positions: the shallow web's
    # bottom corner made its strip 1 a free face along its whole length
    assert cs["exact"] == cs["cross_sections"], cs["webs_off_rule"]
    assert not result.flagged
    # the deep web is cut across its height at the junction and 1.5 strip heights (225)
    # either side of it, in four pieces each (one per strip)
    cuts = sorted(round(e.midpoint[0]) for e in man.edges
                  if "virtual_stiffener" in e.roles and abs(e.midpoint[1] - 1500) < 1e-6)
    assert set(cuts) == {1975, 2200, 2425} and cuts.count(1975) == 4 == cuts.count(2425)
    # triangles on webs only in the cells beside the junction, where its 5 segments
    # (4 strips of the shallow web, then the rest) must become 4
    _, trias = _web_elements(result.mesh, man, 3)
    xs = result.mesh.nodes[trias].mean(axis=1)[:, 0]
    assert np.all(np.abs(xs - 2200) <= 225 + 1e-6), xs


def test_crossing_webs_bend_to_meet_and_are_four_across(staged):
    folder, man, result = staged("crossing")
    webs = json.loads((folder / "repair-report.json").read_text())["webs"]
    assert webs["5"]["aligned_with"] == [6]  # the plain web bends to the re-split web's points
    assert webs["6"]["resplit"] and webs["6"]["ratios"] != [0.25] * 4
    cs = result.report["scores"]["web_cross_sections_outside_openings"]
    assert cs["webs"] == 2 and cs["exact"] == cs["cross_sections"] >= 16, cs["webs_off_rule"]
    # the line through the crossing shares both webs' split points: web 5 is one element
    # across in every strip piece there (no strip face left free on either side)
    quads, trias = _web_elements(result.mesh, man, 5)
    assert len(trias) == 0
    assert not result.flagged and result.report["quality_flag"]["reasons"] == []


def test_a_tapered_bracket_is_four_quads_across_with_no_triangle(staged):
    _, man, result = staged("bracket")
    cs = result.report["scores"]["web_cross_sections"]
    assert cs["cross_sections"] == 9 and cs["exact"] == 9
    quads, trias = _web_elements(result.mesh, man, 3)
    assert len(trias) == 0 and len(quads) >= 4
    from metrics import quality_summary

    q = quality_summary(result.mesh.nodes, quads, trias)
    assert 45 <= q["min_angle_deg"] and q["max_angle_deg"] <= 135 and q["max_quad_aspect"] <= 3


def test_a_web_with_openings_is_four_across_outside_their_bands(staged):
    _, man, result = staged("with_openings")
    scores = result.report["scores"]
    every = scores["web_cross_sections"]
    outside = scores["web_cross_sections_outside_openings"]
    assert outside["cross_sections"] >= 6 and outside["exact"] == outside["cross_sections"], outside
    assert outside["cross_sections"] <= every["cross_sections"]
    # the band: web elements with a node on a hole, round each of the two holes
    quad_mask, tria_mask = opening_band(result.mesh, man)
    band = np.concatenate([result.mesh.quads[quad_mask].ravel(), result.mesh.trias[tria_mask].ravel()])
    xs = result.mesh.nodes[band][:, 0]
    assert np.any(np.abs(xs - 1700) < 300) and np.any(np.abs(xs - 2900) < 250)
    assert np.all((np.abs(xs - 1700) < 400) | (np.abs(xs - 2900) < 350)), "band elements away from the holes"
    assert not result.flagged


def test_every_triangle_on_a_web_is_listed_with_its_reason(staged):
    for name in ("with_openings", "t_on_deeper"):
        _, man, result = staged(name)
        scores = result.report["scores"]
        listed = scores["web_triangles"]
        assert listed["total"] == scores["triangles_on_webs"] == sum(f["triangles"] for f in listed["faces"])
        assert listed["total"] == sum(listed["by_reason"].values())
        strips = {f.index: f for f in man.faces if f.role == "web_strip"}
        mesh = result.mesh
        for entry in listed["faces"]:
            assert entry["triangles"] == int(np.count_nonzero(mesh.tria_face == entry["face"]))
            assert entry["web"] == strips[entry["face"]].web.web
            if entry["reason"] == "odd_boundary":  # a face whose segments round it are odd
                cells = [mesh.quads[mesh.quad_face == entry["face"]], mesh.trias[mesh.tria_face == entry["face"]]]
                edges = np.concatenate([np.sort(np.stack([c, np.roll(c, -1, 1)], 2).reshape(-1, 2), 1) for c in cells if len(c)])
                _, uses = np.unique(edges, axis=0, return_counts=True)
                assert np.count_nonzero(uses == 1) % 2 == 1
    # the holes' strips carry their triangles
    _, _, result = staged("with_openings")
    if result.report["scores"]["triangles_on_webs"]:
        assert result.report["scores"]["web_triangles"]["by_reason"]["opening"] > 0


def test_cross_sections_off_the_rule_raise_the_flag(staged):
    _, man, result = staged("crossing")
    good = quality_flag(result.report["scores"], 95.0)
    assert not good["raised"]
    # every element split in four: every strip two elements across, 8 at every line
    doubled = score(full_quad(result.mesh), man)
    flag = quality_flag(doubled, 95.0)
    assert flag["raised"] and flag["reasons"] == ["web_cross_sections", "web_divisions"]
    assert flag["webs_off_rule"] == [5, 6]
    assert flag["web_cross_sections_off_rule"] == doubled["web_cross_sections_outside_openings"]["cross_sections"]


def test_gmsh_qqs_ignores_the_strips_and_raises_the_flag(staged):
    _, _, result = staged("crossing", "gmsh-qqs")
    flag = result.report["quality_flag"]
    assert result.flagged and "web_cross_sections" in flag["reasons"] and flag["web_cross_sections_off_rule"] > 0
    lines = summary_lines(result.report)
    assert any("web cross-sections outside the openings' bands not 4 elements across" in line for line in lines)
    assert any(line.strip().startswith("web 5:") or line.strip().startswith("web 6:") for line in lines)
    assert result.fullquad is not None  # flagged: the full-quad mesh is built too


def test_input_order_does_not_change_the_cuts_or_the_bends(tmp_path):
    from shipcad.api import repair_file

    doc = crossing()
    flipped = dict(doc, points=doc["points"][::-1], plates=doc["plates"][::-1])
    out = []
    for name, d in (("a", doc), ("b", flipped)):
        (tmp_path / f"{name}.json").write_text(json.dumps(d))
        repair_file(tmp_path / f"{name}.json", tmp_path / name, force=True)
        out.append((tmp_path / name / "manifest.json").read_bytes())
    assert out[0] == out[1]


# --- a strip notched by an opening: its ligament sets the element length ---------------------

def _strip_quad_aspects(mesh, man):
    strips = [f.index for f in man.faces if f.role == "web_strip"]
    quads = mesh.quads[np.isin(mesh.quad_face, strips)]
    p = mesh.nodes[quads]
    sides = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=2)
    return sides.max(axis=1) / sides.min(axis=1)


def test_notched_strips_keep_quads_under_aspect_3(tmp_path):
    """deck_panel's lightening holes leave 33 mm ligaments in the middle strips, whose far
    edges are 600 mm long: at the strips' element size (115 mm) the quads along them
    are 3.6 long for 1 high. The ligament rule raises those edges' counts."""
    from shipcad.api import repair_file

    from mesher.run import mesh_folder

    repair_file(ROOT / "fixtures" / "deck_panel.json", tmp_path / "repaired", force=True)
    man = manifest_io.read(tmp_path / "repaired" / "manifest.json")
    with_rule = _strip_quad_aspects(mesh_folder(tmp_path / "repaired").mesh, man)
    without = _strip_quad_aspects(mesh_folder(tmp_path / "repaired", extra={"ligament_aspect": 0}).mesh, man)
    print("strip quads above aspect 3:", int((without > 3).sum()), "->", int((with_rule > 3).sum()))
    assert (without > 3).sum() >= 30  # the notched strips as they were: 40
    assert (with_rule > 3).sum() <= 4  # where the opening's rounded ends meet the strip line
    assert with_rule.max() < 3.3


def test_web_parameters_remembered_give_the_same_layouts(monkeypatch):
    """The layouts' memo of `web_parameters` (`webs.parameters_remembered`) changes no bit
    of any layout, answers read-only arrays, and ends with the layouts."""
    import contextlib
    import pickle

    from shipcad import api
    from shipcad.repair import prepare, webs as web_module

    from conftest import FIXTURES

    model, _ = api.load(FIXTURES / "double_bottom.json")
    remembered = prepare.web_layouts(model)
    assert web_module._REMEMBERED is None
    monkeypatch.setattr(prepare, "parameters_remembered", contextlib.nullcontext)
    assert pickle.dumps(prepare.web_layouts(model)) == pickle.dumps(remembered)

    c = np.array([[0, 0, 0], [1000, 0, 0], [1000, 0, 400], [0, 0, 400]], dtype=float)
    points = np.array([[250, 0, 100], [500, 0, 300]], dtype=float)
    with web_module.parameters_remembered():
        first = web_module.web_parameters(c, points)
        again = web_module.web_parameters(c, points.copy())
        assert again is first and not first.flags.writeable
        np.testing.assert_array_equal(first, web_module.web_parameters(c, points[::-1])[::-1])
    assert web_module.web_parameters(c, points).flags.writeable
    np.testing.assert_allclose(first, [[0.25, 0.25], [0.5, 0.75]], atol=1e-12)
