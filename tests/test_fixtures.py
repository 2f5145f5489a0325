"""The generated fixtures: schema-valid, current on disk, geometrically sound.

The dirty twins must stay within 1.5 mm of their clean twins (below the default
repair tolerance of 2.0 mm) so that, repaired, they give the same topology.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jsonschema  # noqa: E402

import fixtures  # noqa: E402
from fixtures import generators as gen  # noqa: E402
from fixtures import geometry as geo  # noqa: E402

SCHEMA_PATH = ROOT / "shipcad" / "schema" / "shipcad.schema.json"
CLEAN = {"deck_panel": gen.deck_panel, "double_bottom": gen.double_bottom, "warped_patch": gen.warped_patch,
         "grid_4x4": lambda: gen.grid_structure(4, 4), "grid_3x5": lambda: gen.grid_structure(3, 5),
         "grid_1x0": lambda: gen.grid_structure(1, 0)}
TWINS = {"deck_panel_dirty": gen.deck_panel, "double_bottom_dirty": gen.double_bottom,
         "warped_patch_dirty": gen.warped_patch}
SLIP_MAX = 1.5


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _errors(validator, model):
    return [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(model)]


def _pts(model):
    return {p["id"]: np.array(p["xyz"], dtype=float) for p in model["points"]}


# --------------------------------------------------------------------------- schema
@pytest.mark.parametrize("name", sorted(gen.BUNDLED))
def test_bundled_fixture_validates(validator, name):
    assert _errors(validator, gen.BUNDLED[name]()) == []


def test_large_grid_validates(validator):
    assert _errors(validator, gen.grid_structure(30, 30)) == []


@pytest.mark.parametrize("mutate, fragment", [
    (lambda m: m.pop("format"), "'format' is a required property"),
    (lambda m: m.update(version=2), "1 was expected"),
    (lambda m: m.update(colour="red"), "Additional properties"),
    (lambda m: m["points"][0].update(xyz=[0, 0]), "too short"),
    (lambda m: m["points"][0].update(xyz=[0, 0, 0, 0]), "too long"),
    (lambda m: m["points"][0].update(id=-1), "less than the minimum"),
    (lambda m: m["points"][0].update(id=1.5), "is not of type 'integer'"),
    (lambda m: m["plates"][0].update(corners=[1, 2]), "too short"),
    (lambda m: m["plates"][0].update(corners=[1, 2, 3, 4, 5]), "too long"),
    (lambda m: m["plates"][0].update(kind="bracket"), "is not one of"),
    (lambda m: m["plates"][0].update(thickness=0), "less than or equal to the minimum"),
    (lambda m: m["plates"][0].update(colour=1), "Additional properties"),
    (lambda m: m["plates"][1]["openings"][0].update(shape="circle"), "0 was expected"),
    (lambda m: m["plates"][1]["openings"][0].update(a=0, b=0, r=0, shape="rectangle"), ""),
    (lambda m: m["plates"][1]["openings"][0].pop("x"), "'x' is a required property"),
    (lambda m: m["rods"][0].update(points=[1, 1]), "non-unique"),
    (lambda m: m["rods"][0].update(kind="tube"), "is not one of"),
    (lambda m: m["mesh"].update(elements_across_web=0), "less than the minimum"),
    (lambda m: m.update(units="m"), "is not one of"),
])
def test_schema_rejects(validator, mutate, fragment):
    m = gen.deck_panel()
    mutate(m)
    errors = _errors(validator, m)
    assert errors, "the schema accepted an invalid model"
    assert any(fragment in e for e in errors), errors


def test_schema_accepts_minimal_and_yaml(validator):
    import yaml

    minimal = {"format": "shipcad", "version": 1,
               "points": [{"id": 0, "xyz": [0, 0, 0]}, {"id": 1, "xyz": [1000, 0, 0]},
                          {"id": 2, "xyz": [0, 1000, 0]}],
               "plates": [{"id": 0, "corners": [0, 1, 2], "openings": [{"x": 200, "y": 200, "r": 50}]}]}
    assert _errors(validator, minimal) == []
    assert _errors(validator, yaml.safe_load(yaml.safe_dump(gen.warped_patch()))) == []


def test_shape_rule_matches_model():
    model = pytest.importorskip("shipcad.model")
    for a, b, r in [(0, 0, 50), (200, 0, 50), (200, 100, 50), (200, 100, 0)]:
        assert geo.shape_of(a, b, r) == model.shape_of(a, b, r)


# --------------------------------------------------------------------------- files on disk
def test_bundled_files_are_current():
    on_disk = {p.stem for p in gen.FIXTURES_DIR.glob("*.json")}
    assert on_disk == set(gen.BUNDLED), "run `python -m fixtures` to rewrite fixtures/"
    for stem, make in gen.BUNDLED.items():
        text = (gen.FIXTURES_DIR / f"{stem}.json").read_text(encoding="utf-8")
        assert json.loads(text) == make(), f"fixtures/{stem}.json is stale: run `python -m fixtures`"
        assert text == gen.dumps(make()), f"fixtures/{stem}.json is not in the writer's format"


def test_generators_are_deterministic():
    for make in gen.BUNDLED.values():
        assert make() == make()
    assert gen.dirty(gen.deck_panel(), 7) == gen.dirty(gen.deck_panel(), 7)
    assert gen.dirty(gen.deck_panel(), 7) != gen.dirty(gen.deck_panel(), 8)


def test_main_writes_everything(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fixtures", str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    assert len(out.stdout.split()) == len(gen.BUNDLED)
    for stem, make in gen.BUNDLED.items():
        assert json.loads((tmp_path / f"{stem}.json").read_text()) == make()


# --------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("name", sorted(CLEAN))
def test_clean_fixture_is_sound(name):
    assert geo.sanity_problems(CLEAN[name]()) == []


@pytest.mark.parametrize("name", sorted(CLEAN))
def test_openings_inside_plates_sampled(name):
    """Independent of fixtures.geometry: numpy frames, sampled opening outlines."""
    m = CLEAN[name]()
    pts = _pts(m)
    for pl in m["plates"]:
        ops = pl.get("openings", [])
        if not ops:
            continue
        cs = [pts[c] for c in pl["corners"]]
        u = (cs[1] - cs[0]) / np.linalg.norm(cs[1] - cs[0])
        v = (cs[-1] - cs[0]) / np.linalg.norm(cs[-1] - cs[0])
        assert abs(u @ v) < 1e-6, f"plate {pl['id']}: no right angle at corner 0"
        n = np.cross(u, v)
        assert all(abs((c - cs[0]) @ n) < 1e-6 for c in cs), f"plate {pl['id']}: openings in a non-planar plate"
        poly = np.array([[(c - cs[0]) @ u, (c - cs[0]) @ v] for c in cs])
        regions = [("plate", poly)]
        if pl.get("kind") == "web":
            band3 = [cs[0] + 0.25 * (cs[3] - cs[0]), cs[1] + 0.25 * (cs[2] - cs[1]),
                     cs[1] + 0.75 * (cs[2] - cs[1]), cs[0] + 0.75 * (cs[3] - cs[0])]
            regions.append(("middle half", np.array([[(q - cs[0]) @ u, (q - cs[0]) @ v] for q in band3])))
        outlines = []
        for op in ops:
            outline = _sampled_outline(op)
            outlines.append(outline)
            for label, region in regions:
                assert _inside_convex(outline, region), f"plate {pl['id']} opening {op}: not inside the {label}"
        for i in range(len(ops)):
            for j in range(i + 1, len(ops)):
                assert not _overlap(ops[i], outlines[i], ops[j], outlines[j]), \
                    f"plate {pl['id']}: openings {i} and {j} overlap"


def _sampled_outline(op, n=200):
    x, y = op["x"], op["y"]
    phi = math.radians(op.get("phi", 0))
    a, b, r = op.get("a", 0), op.get("b", 0), op.get("r", 0)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    cu, cv = np.cos(t), np.sin(t)
    # support-style parametrisation: core corner by quadrant plus r along the direction
    du = np.sign(cu) * a / 2 + r * cu
    dv = np.sign(cv) * b / 2 + r * cv
    if r == 0:  # rectangle: its four corners are enough for convex containment
        du = np.array([-a / 2, a / 2, a / 2, -a / 2])
        dv = np.array([-b / 2, -b / 2, b / 2, b / 2])
    c, s = math.cos(phi), math.sin(phi)
    return np.stack([x + du * c - dv * s, y + du * s + dv * c], axis=1)


def _inside_convex(points, poly):
    sign = np.sign(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        cross = (b[0] - a[0]) * (points[:, 1] - a[1]) - (b[1] - a[1]) * (points[:, 0] - a[0])
        if np.any(sign * cross <= 0):
            return False
    return True


def _overlap(op1, out1, op2, out2):
    """Openings are convex: they overlap iff some sample of one lies inside the other."""
    return _inside_any(out1, out2) or _inside_any(out2, out1)


def _inside_any(points, poly):
    sign = np.sign(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
    inside = np.ones(len(points), dtype=bool)
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        cross = (b[0] - a[0]) * (points[:, 1] - a[1]) - (b[1] - a[1]) * (points[:, 0] - a[0])
        inside &= sign * cross > 0
    return bool(inside.any())


@pytest.mark.parametrize("name", sorted(CLEAN))
def test_web_convention(name):
    m = CLEAN[name]()
    pts = _pts(m)
    webs = [pl for pl in m["plates"] if pl.get("kind") == "web"]
    if name != "grid_1x0":
        assert webs
    for pl in webs:
        assert len(pl["corners"]) == 4
        c0, c1, c2, c3 = (pts[c] for c in pl["corners"])
        length, h0, h1 = np.linalg.norm(c1 - c0), np.linalg.norm(c3 - c0), np.linalg.norm(c2 - c1)
        assert length > max(h0, h1), f"web {pl['id']}: corner0->corner1 is not the long side"
        assert abs((c1 - c0) @ (c3 - c0)) / (length * h0) < 1e-6, f"web {pl['id']}: no right angle at corner 0"
        assert geo.off_plane([tuple(c) for c in (c0, c1, c2, c3)]) < 1e-6


@pytest.mark.parametrize("name", sorted(CLEAN))
def test_warped_or_exactly_planar(name):
    m = CLEAN[name]()
    pts = _pts(m)
    warped = 0
    for pl in m["plates"]:
        if len(pl["corners"]) < 4:
            continue
        c = [pts[k] for k in pl["corners"]]
        nrm = np.cross(c[1] - c[0], c[2] - c[0])
        d = abs((c[3] - c[0]) @ nrm) / np.linalg.norm(nrm)
        if pl.get("kind") == "regular" and name == "warped_patch":
            assert d > 20.0, f"plate {pl['id']} is only {d} mm warped"
            warped += 1
        else:
            assert d < 1e-6, f"plate {pl['id']} is {d} mm off-plane"
    assert warped == (9 if name == "warped_patch" else 0)


def test_areas():
    """Areas against hand sums (rounded rectangle: (a+2r)(b+2r) - (4-pi) r^2)."""
    def rr(a, b, r):
        return (a + 2 * r) * (b + 2 * r) - (4 - math.pi) * r * r

    deck = 6000 * 4000 - rr(1200, 200, 200)
    webs = 2 * 6000 * 400 - 3 * rr(250, 0, 75) - 2 * rr(300, 50, 50)
    flanges = 2 * 6000 * 150
    assert geo.area_m2(gen.deck_panel()) == pytest.approx((deck + webs + flanges) / 1e6, abs=1e-9)
    db = 2 * 4800 * 6000 + 3 * (4800 * 1200 - 3 * rr(400, 200, 100)) + 8 * (1500 * 1200 - math.pi * 250 ** 2)
    assert geo.area_m2(gen.double_bottom()) == pytest.approx(db / 1e6, abs=1e-9)
    # hull patch: integrate |S_x x S_y| of the bilinear pieces finely, independently
    m = gen.warped_patch()
    pts = _pts(m)
    hull = 0.0
    s = (np.arange(200) + 0.5) / 200
    S, T = np.meshgrid(s, s, indexing="ij")
    for pl in m["plates"]:
        if pl["kind"] != "regular":
            continue
        p0, p1, p2, p3 = (pts[c] for c in pl["corners"])
        du = (p1 - p0)[None, None] * (1 - T[..., None]) + (p2 - p3)[None, None] * T[..., None]
        dv = (p3 - p0)[None, None] * (1 - S[..., None]) + (p2 - p1)[None, None] * S[..., None]
        hull += np.linalg.norm(np.cross(du, dv), axis=-1).mean()
    webs = sum(geo.plate_area([tuple(pts[c]) for c in pl["corners"]])
               - sum(math.pi * op["r"] ** 2 for op in pl["openings"])
               for pl in m["plates"] if pl["kind"] == "web")
    assert geo.area_m2(m) == pytest.approx((hull + webs) / 1e6, rel=1e-7)
    assert hull > 9e6  # warped: more than the 3000 x 3000 projection


def test_grid_structure_scales(validator):
    m = gen.grid_structure(30, 30)
    c = geo.counts(m)
    assert c["plates"] > 2500
    assert c["plates"] == 31 * 31 + 2 * 30 + 2 * 30 * 31
    assert c["webs"] == 30 + 30 * 31 and c["flanges"] == 30 + 30 * 31
    assert geo.sanity_problems(m) == []


# --------------------------------------------------------------------------- dirty twins
@pytest.mark.parametrize("name", sorted(TWINS))
def test_dirty_twin_slips_below_tolerance(name):
    clean = TWINS[name]()
    dirty = gen.BUNDLED[name]()
    cp, dp = _pts(clean), _pts(dirty)
    clean_xyz = np.array(list(cp.values()))
    moved = []
    for pid, p in dp.items():
        nearest = np.min(np.linalg.norm(clean_xyz - p, axis=1))
        assert nearest < SLIP_MAX, f"dirty point {pid} is {nearest} mm from every clean point"
        if pid in cp:
            assert np.array_equal(cp[pid], p), "a kept point id must keep its position"
    cplates = {pl["id"]: pl for pl in clean["plates"]}
    dplates = {pl["id"]: pl for pl in dirty["plates"]}
    assert set(cplates) <= set(dplates)
    for pid, pl in cplates.items():
        dpl = dplates[pid]
        assert len(dpl["corners"]) == len(pl["corners"])
        assert {k: v for k, v in dpl.items() if k not in ("corners", "openings")} == \
               {k: v for k, v in pl.items() if k not in ("corners", "openings")}
        for a, b in zip(pl["corners"], dpl["corners"]):
            d = np.linalg.norm(cp[a] - dp[b])
            assert d < SLIP_MAX, f"plate {pid}: corner moved {d} mm"
            if d > 0:
                moved.append(d)
        # openings stay where they were in space
        fc = geo.local_frame([tuple(cp[c]) for c in pl["corners"]])
        fd = geo.local_frame([tuple(dp[c]) for c in dpl["corners"]])
        for oc, od in zip(pl.get("openings", []), dpl.get("openings", [])):
            assert {k: oc[k] for k in ("shape", "a", "b", "r")} == {k: od[k] for k in ("shape", "a", "b", "r")}
            gc = np.array(geo.from_local((oc["x"], oc["y"]), fc))
            gd = np.array(geo.from_local((od["x"], od["y"]), fd))
            assert np.linalg.norm(gc - gd) < 1e-5
            assert abs(oc["phi"] - od["phi"]) < 1e-4
        assert len(pl.get("openings", [])) == len(dpl.get("openings", []))
    extra = [dplates[k] for k in set(dplates) - set(cplates)]
    assert len(extra) == 1, "exactly one duplicated plate"
    twin = {k: v for k, v in extra[0].items() if k != "id"}
    assert any({k: v for k, v in pl.items() if k != "id"} == twin for pl in dirty["plates"] if pl is not extra[0])
    # every kind of slip is there, and all are below 1.5 mm
    gaps = [d for d in moved if 0.5 <= d < SLIP_MAX]
    dups = [d for d in moved if abs(d - 0.3) < 1e-5]
    assert len(gaps) >= 4, "a gap and an overlap (two corners each)"
    assert len(dups) >= 3, "points duplicated 0.3 mm away"
    crods = {r["id"]: r for r in clean["rods"]}
    floating = 0
    for r in dirty["rods"]:
        c = crods[r["id"]]
        ds = [np.linalg.norm(cp[a] - dp[b]) for a, b in zip(c["points"], r["points"])]
        assert max(ds) < SLIP_MAX
        floating += all(abs(d - 1.0) < 1e-5 for d in ds)
    assert floating == 1, "one stiffener floats 1 mm off its plate"
    assert {json.dumps(x, sort_keys=True) for x in clean["lines"]} == \
           {json.dumps(x, sort_keys=True) for x in dirty["lines"]}
    assert clean["response_points"] == sorted(dirty["response_points"], key=lambda e: e["id"])
    assert [p["id"] for p in dirty["points"]] != sorted(p["id"] for p in dirty["points"]), "points shuffled"
    assert [p["id"] for p in dirty["plates"]] != sorted(p["id"] for p in dirty["plates"]), "plates shuffled"


@pytest.mark.parametrize("name", sorted(TWINS))
def test_dirty_twin_is_sound_within_tolerance(name):
    m = gen.BUNDLED[name]()
    # openings, webs and warps still right; attachments hold to 1.5 mm
    assert geo.sanity_problems(m, planar_eps=1e-3, min_point_gap=None, on_eps=SLIP_MAX) == []
    # but it is really dirty: exactly, some rod or point is off its plate
    assert geo.sanity_problems(m, planar_eps=1e-3, min_point_gap=None) != []


@pytest.mark.parametrize("seed", range(6))
def test_dirty_any_seed(seed):
    for make in (gen.deck_panel, gen.double_bottom, gen.warped_patch, lambda: gen.grid_structure(2, 2)):
        clean = make()
        m, log = gen.dirty_with_log(clean, seed)
        assert len(log) >= 6
        assert geo.sanity_problems(m, planar_eps=1e-3, min_point_gap=None, on_eps=SLIP_MAX) == []
        cxyz = np.array([p["xyz"] for p in clean["points"]], dtype=float)
        for p in m["points"]:
            assert np.min(np.linalg.norm(cxyz - np.array(p["xyz"]), axis=1)) < SLIP_MAX


def test_clean_points_far_apart():
    """No two distinct clean points closer than 10 mm: the repair cannot merge them."""
    for make in CLEAN.values():
        assert not [p for p in geo.sanity_problems(make()) if "apart" in p]


# --------------------------------------------------------------------------- docs
def test_schema_doc_example(validator):
    """The complete example in docs/schema.md validates, is sound and has the area it states."""
    import re

    text = (ROOT / "docs" / "schema.md").read_text(encoding="utf-8")
    blocks = [json.loads(b) for b in re.findall(r"```json\n(.*?)```", text, re.S) if '"format"' in b]
    assert len(blocks) == 1
    example = blocks[0]
    assert _errors(validator, example) == []
    assert geo.sanity_problems(example) == []
    assert f"{geo.area_m2(example):.3f} m2" in text
