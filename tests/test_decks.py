"""The decks are physically right: CalculiX solves what we write, with loads and
supports put on the decks' own sets only (docs/decks.md), and the answers match
closed forms: Navier's plate, composite beam theory, the same stiffened plate turned
in space, the mass of the dictionary's plates and rods."""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import FIXTURES

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from shipcad.api import run_file  # noqa: E402
from shipcad.meshing import MeshSettings  # noqa: E402

needs_ccx = pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX (ccx) is not installed")

E, NU, RHO = 206000.0, 0.3, 7.85e-9


# ------------------------------------------------------------------------- helpers
def dictionary(points, plates, rods=(), response_points=(), **extra) -> dict:
    return {"format": "shipcad", "version": 1, "name": extra.pop("name", "deck-check"),
            "points": [{"id": i, "xyz": list(map(float, p))} for i, p in enumerate(points, start=1)],
            "plates": list(plates), "rods": list(rods),
            "response_points": [{"id": i, "xyz": list(map(float, p))} for i, p in enumerate(response_points, start=1)],
            **extra}


def mesh_dictionary(tmp_path: Path, data: dict, size: float | None = None, name: str = "model") -> Path:
    src = tmp_path / f"{name}.json"
    src.write_text(json.dumps(data))
    out = tmp_path / name
    run_file(src, out, settings=MeshSettings(size=size, jobs=1), force=True)
    return out


def solve(folder: Path, step: str, job: str = "job") -> tuple[str, str]:
    """ccx on the folder's mesh.inp with `step` appended: (log, .dat text)."""
    (folder / f"{job}.inp").write_text((folder / "mesh.inp").read_text() + step)
    env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_EQUATION_SOLVER="1")
    res = subprocess.run(["ccx", "-i", job], cwd=folder, capture_output=True, text=True, timeout=900, env=env)
    log = res.stdout + res.stderr
    assert res.returncode == 0 and "*ERROR" not in log, log[-3000:]
    return log, (folder / f"{job}.dat").read_text()


def printed_displacements(dat: str) -> dict[str, dict[int, np.ndarray]]:
    """set name -> node -> (ux, uy, uz) from the .dat's *NODE PRINT blocks."""
    out: dict[str, dict[int, np.ndarray]] = {}
    current = None
    for line in dat.splitlines():
        m = re.match(r"\s*displacements \(vx,vy,vz\) for set (\S+)", line)
        if m:
            current = out.setdefault(m.group(1), {})
            continue
        parts = line.split()
        if current is not None and len(parts) == 4 and parts[0].isdigit():
            current[int(parts[0])] = np.array([float(v) for v in parts[1:]])
        elif parts and not parts[0].isdigit():
            current = None
    return out


def printed_masses(dat: str) -> dict[str, float]:
    found = re.findall(r"total mass for set (\S+) and time.*?\n\s*\n\s*(\S+)", dat)
    return {name: float(value) for name, value in found}


def inp_sets(text: str) -> dict[str, list[int]]:
    """Every *NSET / *ELSET of a deck, by name (node or element ids)."""
    out, current = {}, None
    for line in text.splitlines():
        if line.startswith("**"):
            continue
        if line.startswith("*"):
            m = re.match(r"\*(?:NSET, NSET|ELSET, ELSET)=(\w+)$", line)
            current = out.setdefault(("N:" if "NSET" in line else "E:") + m.group(1), []) if m else None
        elif current is not None:
            current += [int(v) for v in line.split(",")]
    return out


def inp_mesh(text: str) -> tuple[dict[int, np.ndarray], dict[int, list[int]]]:
    """Nodes and shell elements (S4, S3) of a deck."""
    nodes, shells, block = {}, {}, None
    for line in text.splitlines():
        if line.startswith("*"):
            block = "node" if line.startswith("*NODE") else ("shell" if re.match(r"\*ELEMENT, TYPE=S[34]", line) else None)
            continue
        values = line.split(",")
        if block == "node":
            nodes[int(values[0])] = np.array([float(v) for v in values[1:]])
        elif block == "shell":
            shells[int(values[0])] = [int(v) for v in values[1:]]
    return nodes, shells


def rotation(axis, degrees) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    a = math.radians(degrees)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx


# ------------------------------------------------------------------ Navier's plate
def navier_centre_deflection(a: float, b: float, t: float, q: float, terms: int = 199) -> float:
    """Simply supported a x b plate under uniform q: w at the centre (Navier's double series)."""
    d = E * t**3 / (12 * (1 - NU**2))
    w = 0.0
    for m in range(1, terms + 1, 2):
        for n in range(1, terms + 1, 2):
            w += math.sin(m * math.pi / 2) * math.sin(n * math.pi / 2) / (m * n * (m**2 / a**2 + n**2 / b**2) ** 2)
    return 16 * q / (math.pi**6 * d) * w


@needs_ccx
def test_simply_supported_plate_matches_navier_at_50_mm(tmp_path):
    a, b, t, q = 2000.0, 1000.0, 10.0, 0.01
    data = dictionary([(0, 0, 0), (a, 0, 0), (a, b, 0), (0, b, 0)],
                      [{"id": 1, "corners": [1, 2, 3, 4], "thickness": t}], response_points=[(a / 2, b / 2, 0)])
    out = mesh_dictionary(tmp_path, data, size=50)
    step = ("*STEP\n*STATIC\n*BOUNDARY\nPLATE_1_BOUNDARY, 3, 3\nPLATE_1_SIDE_4, 1, 1\nPLATE_1_SIDE_1, 2, 2\n"
            f"*DSLOAD\nSURF_PLATE_1, P, {q}\n*NODE PRINT, NSET=POINT_1\nU\n*END STEP\n")
    log, dat = solve(out, step)
    (w,) = printed_displacements(dat)["POINT_1"].values()
    reference = navier_centre_deflection(a, b, t, q)
    # Timoshenko's table for b/a = 2: w = 0.01013 q b^4 / D
    assert reference == pytest.approx(0.01013 * q * b**4 / (E * t**3 / (12 * (1 - NU**2))), rel=0.002)
    assert abs(w[2]) / reference == pytest.approx(1.0, abs=0.01), (w, reference)
    assert w[2] < 0  # P > 0 on the normal (+z) side pushes down
    assert "WARNING" not in log.upper()


# ------------------------------------------------- the stiffened plate turned in space
def stiffened_plate(transform: np.ndarray) -> dict:
    corners = [(0, 0, 0), (2000, 0, 0), (2000, 1000, 0), (0, 1000, 0), (0, 500, 0), (2000, 500, 0)]
    points = [transform @ np.array(p, float) for p in corners]
    return dictionary(points, [{"id": 1, "corners": [1, 2, 3, 4], "thickness": 10}],
                      rods=[{"id": 1, "points": [5, 6]}])


def largest_displacement(tmp_path: Path, transform: np.ndarray, name: str) -> float:
    out = mesh_dictionary(tmp_path, stiffened_plate(transform), size=50, name=name)
    step = ("*STEP\n*STATIC\n*BOUNDARY\nPLATE_1_BOUNDARY, 1, 6\n*DSLOAD\nSURF_PLATE_1, P, 0.01\n"
            "*NODE PRINT, NSET=NALL\nU\n*END STEP\n")
    log, dat = solve(out, step)
    assert "WARNING" not in log.upper(), log[-2000:]
    u = np.array(list(printed_displacements(dat)["NALL"].values()))
    return float(np.linalg.norm(u, axis=1).max())


@needs_ccx
def test_stiffened_plate_deflects_the_same_in_any_plane(tmp_path):
    xy = largest_displacement(tmp_path, np.eye(3), "xy")
    xz = largest_displacement(tmp_path, rotation((1, 0, 0), 90), "xz")
    tilted = largest_displacement(tmp_path, rotation((1, 2, 3), 37), "tilted")
    # an unstiffened clamped 2000 x 1000 x 10 plate deflects 1.35 mm here (0.00254 q b^4 / D): the
    # stiffener must be standing out of the plating, not lying in it
    assert 0.1 < xy < 0.6
    assert xz / xy == pytest.approx(1.0, abs=0.005), (xy, xz)
    assert tilted / xy == pytest.approx(1.0, abs=0.005), (xy, tilted)


# ---------------------------------------------------------- composite cantilever strip
def composite_tip_deflection(length, width, t, rectangles, load) -> float:
    """P L^3 / (3 E I) of the plate strip with its stiffener standing on one face: the
    neutral axis and I of the composite section, the plate's mid-plane at z = 0, the
    stiffener's rectangles (width, depth, height of the rectangle's foot above the plate's
    face) hanging below it."""
    parts = [(width, t, 0.0)] + [(b, d, -(t / 2 + foot + d / 2)) for b, d, foot in rectangles]
    area = sum(b * d for b, d, _ in parts)
    z_na = sum(b * d * z for b, d, z in parts) / area
    inertia = sum(b * d**3 / 12 + b * d * (z - z_na) ** 2 for b, d, z in parts)
    return load * length**3 / (3 * E * inertia)


CANTILEVERS = {
    "flat bar 100 x 10": ({"shape": "flat_bar", "h": 100, "tw": 10}, [(10, 100, 0)], 13.97),
    "tee 200 x 10 + 100 x 15": ({"shape": "tee", "h": 200, "tw": 10, "bf": 100, "tf": 15},
                                [(10, 185, 0), (100, 15, 185)], 0.957),
}


@needs_ccx
@pytest.mark.parametrize("name", sorted(CANTILEVERS))
def test_cantilever_strip_with_a_stiffener_matches_composite_beam_theory(tmp_path, name):
    profile, rectangles, expected = CANTILEVERS[name]
    length, width, t = 3000.0, 300.0, 10.0
    data = dictionary([(0, 0, 0), (length, 0, 0), (length, width, 0), (0, width, 0), (0, width / 2, 0),
                       (length, width / 2, 0)],
                      [{"id": 1, "corners": [1, 2, 3, 4], "thickness": t}],
                      rods=[{"id": 1, "points": [5, 6], "profile": profile}])
    # CalculiX ties each beam node to its shell node's expansion with a rigid knot, which
    # stiffens the flat-bar strip a little: -3.2 % at 25 mm, -3.8 % at the default size, -4.3 % at 50 mm
    out = mesh_dictionary(tmp_path, data, size=25)
    sets = inp_sets((out / "mesh.inp").read_text())
    tip = sets["N:PLATE_1_SIDE_2"]
    assert len(tip) >= 3
    step = (f"*STEP\n*STATIC\n*BOUNDARY\nPLATE_1_SIDE_4, 1, 6\n*CLOAD\nPLATE_1_SIDE_2, 3, {-1000.0 / len(tip)!r}\n"
            "*NODE PRINT, NSET=PLATE_1_SIDE_2\nU\n*END STEP\n")
    log, dat = solve(out, step)
    assert "WARNING" not in log.upper()
    w = np.mean([u[2] for u in printed_displacements(dat)["PLATE_1_SIDE_2"].values()])
    theory = composite_tip_deflection(length, width, t, rectangles, 1000.0)
    assert theory == pytest.approx(expected, rel=1e-3)
    assert w < 0 and abs(w) / theory == pytest.approx(1.0, abs=0.04), (w, theory)


# --------------------------------------------------------------- the deck fixture
def clamp_and_pressure(fixture: dict) -> str:
    """Supports and loads from the dictionary's ids only: every plate clamped at both
    ends (its sides 2 and 4: every plate of the deck runs from x = 0 to x = 6000 along
    its first side), the deck's long free edges clamped, 0.01 MPa on the deck plating."""
    ends = [f"PLATE_{p['id']}_SIDE_{k}" for p in fixture["plates"] for k in (2, 4)]
    deck = [p["id"] for p in fixture["plates"] if p.get("kind", "regular") == "regular"]
    lines = ends + [f"PLATE_{min(deck)}_SIDE_1", f"PLATE_{max(deck)}_SIDE_3"]
    return ("*STEP\n*STATIC\n*BOUNDARY\n" + "".join(f"{name}, 1, 6\n" for name in lines)
            + "*DSLOAD\n" + "".join(f"SURF_PLATE_{p}, P, 0.01\n" for p in deck)
            + "*NODE PRINT, NSET=POINT_1\nU\n*END STEP\n")


@pytest.fixture(scope="module")
def deck_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("deck")
    return mesh_dictionary(tmp, json.loads((FIXTURES / "deck_panel.json").read_text()), name="deck")


@needs_ccx
def test_deck_fixture_clamped_and_pressed_with_its_sets_solves_without_warnings(deck_folder):
    fixture = json.loads((FIXTURES / "deck_panel.json").read_text())
    step = clamp_and_pressure(fixture)
    log, dat = solve(deck_folder, step)
    assert "WARNING" not in log.upper(), log[-3000:]
    assert "opposite normals" not in log
    (u,) = printed_displacements(dat)["POINT_1"].values()
    assert u[2] < -0.1  # the pressure pushes the deck down, against its +z normal


def test_deck_normals_agree_across_coplanar_plates(deck_folder):
    nodes, shells = inp_mesh((deck_folder / "mesh.inp").read_text())
    normal = {}
    for eid, conn in shells.items():
        p = np.array([nodes[n] for n in conn])
        n = np.cross(p[2] - p[0], p[-1] - p[1]) if len(conn) == 4 else np.cross(p[1] - p[0], p[2] - p[0])
        normal[eid] = n / np.linalg.norm(n)
    by_edge: dict[tuple[int, int], list[int]] = {}
    for eid, conn in shells.items():
        for a, b in zip(conn, conn[1:] + conn[:1]):
            by_edge.setdefault((min(a, b), max(a, b)), []).append(eid)
    coplanar_pairs = 0
    for elements in by_edge.values():
        for i, e1 in enumerate(elements):
            for e2 in elements[i + 1:]:
                c = normal[e1] @ normal[e2]
                if abs(c) > 0.9:
                    coplanar_pairs += 1
                    assert c > 0, (e1, e2)
    assert coplanar_pairs > 1000
    # the rule: each sheet along its dominant axis: deck and flanges +z, webs +y
    sets = inp_sets((deck_folder / "mesh.inp").read_text())
    for plate, axis in ((1, 2), (2, 2), (3, 2), (5, 2), (6, 2), (8, 2), (9, 2), (4, 1), (7, 1)):
        for eid in sets[f"E:PLATE_{plate}"]:
            assert normal[eid][axis] > 0.99, (plate, eid)


def test_deck_sets_trace_back_to_the_dictionary(deck_folder):
    text = (deck_folder / "mesh.inp").read_text()
    fixture = json.loads((FIXTURES / "deck_panel.json").read_text())
    points = {p["id"]: np.array(p["xyz"], float) for p in fixture["points"]}
    sets = inp_sets(text)
    nodes, _ = inp_mesh(text)
    for plate in fixture["plates"]:
        corners = [points[c] for c in plate["corners"]]
        boundary = set()
        for k in range(4):
            side = sets[f"N:PLATE_{plate['id']}_SIDE_{k + 1}"]
            a, b = corners[k], corners[(k + 1) % 4]
            for n in side:  # every node on the segment from corner k to corner k + 1
                s = np.clip((nodes[n] - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
                assert np.linalg.norm(nodes[n] - (a + s * (b - a))) < 1e-6
            ends = {n for n in side if min(np.linalg.norm(nodes[n] - a), np.linalg.norm(nodes[n] - b)) < 1e-6}
            assert len(ends) == 2
            boundary |= set(side)
        assert set(sets[f"N:PLATE_{plate['id']}_BOUNDARY"]) == boundary
    for rod in fixture["rods"]:
        rod_nodes = sets[f"N:ROD_{rod['id']}_NODES"]
        a, b = points[rod["points"][0]], points[rod["points"][1]]
        assert len(rod_nodes) == len(sets[f"E:ROD_{rod['id']}"]) + 1
        for n in rod_nodes:
            assert np.linalg.norm(np.cross(nodes[n] - a, b - a)) / np.linalg.norm(b - a) < 1e-6
    for rp in fixture["response_points"]:
        (n,) = sets[f"N:POINT_{rp['id']}"]
        assert np.allclose(nodes[n], rp["xyz"])
    assert sorted(sets["E:MAT_STEEL"]) == sorted(sets["E:SHELL_T10"] + sets["E:SHELL_T15"]
                                                 + [e for r in fixture["rods"] for e in sets[f"E:ROD_{r['id']}"]])
    assert text.count("*SURFACE, NAME=SURF_PLATE_") == len(fixture["plates"])


# ---------------------------------------------------------------- mass, profiles, materials
ALUMINIUM = {"name": "aluminium", "E": 70000.0, "nu": 0.33, "rho": 2.7e-9}
PROFILES = {2: {"shape": "tee", "h": 200, "tw": 10, "bf": 100, "tf": 15},
            3: {"shape": "bulb", "h": 160, "tw": 9},
            4: {"shape": "angle", "h": 150, "tw": 9, "bf": 90, "tf": 12}}


def profile_area(p: dict | None) -> float:
    if p is None:
        return 100.0 * 10.0
    if p["shape"] == "flat_bar":
        return p["h"] * p["tw"]
    if p["shape"] == "bulb":  # its equivalent angle (DNV): tf = h/9.2 - 2, bf = alpha (tw + h/6.7 - 2)
        h, tw = p["h"], p["tw"]
        alpha = 1.1 + (120 - h) ** 2 / 3000 if h <= 120 else 1.0
        tf, bf = h / 9.2 - 2, alpha * (tw + h / 6.7 - 2)
        return (h - tf) * tw + bf * tf
    return (p["h"] - p["tf"]) * p["tw"] + p["bf"] * p["tf"]


def profiled_deck() -> dict:
    data = json.loads((FIXTURES / "deck_panel.json").read_text())
    data["materials"] = [ALUMINIUM]
    for plate in data["plates"]:
        if plate.get("kind") == "flange":
            plate["material"] = "aluminium"
    for rod in data["rods"]:
        if rod["id"] in PROFILES:
            rod["profile"] = PROFILES[rod["id"]]
    data["rods"][0]["material"] = "aluminium"
    return data


@needs_ccx
def test_deck_mass_is_plates_and_rods_of_their_materials(tmp_path):
    from shipcad.api import load
    from shipcad.repair.duplicates import plate_area

    data = profiled_deck()
    out = mesh_dictionary(tmp_path, data, name="profiled")
    model, _ = load(tmp_path / "profiled.json")
    points = {p["id"]: np.array(p["xyz"], float) for p in data["points"]}
    rho = {"steel": RHO, "aluminium": ALUMINIUM["rho"]}
    expected = {"steel": 0.0, "aluminium": 0.0}
    for plate in data["plates"]:
        expected[plate.get("material", "steel")] += plate_area(model, model.plates[plate["id"]]) * plate["thickness"] \
            * rho[plate.get("material", "steel")]
    for rod in data["rods"]:
        length = np.linalg.norm(points[rod["points"][1]] - points[rod["points"][0]])
        expected[rod.get("material", "steel")] += length * profile_area(rod.get("profile")) \
            * rho[rod.get("material", "steel")]
    step = ("*STEP\n*STATIC\n*BOUNDARY\nPLATE_1_SIDE_4, 1, 6\n"
            "*EL PRINT, ELSET=MAT_STEEL, TOTALS=ONLY\nEMAS\n*EL PRINT, ELSET=MAT_ALUMINIUM, TOTALS=ONLY\nEMAS\n"
            "*END STEP\n")
    log, dat = solve(out, step)
    masses = printed_masses(dat)
    assert masses["MAT_STEEL"] / expected["steel"] == pytest.approx(1.0, abs=0.005), (masses, expected)
    assert masses["MAT_ALUMINIUM"] / expected["aluminium"] == pytest.approx(1.0, abs=0.005), (masses, expected)
    text = (out / "mesh.inp").read_text()
    assert text.count("*MATERIAL, NAME=") == 2 and "*MATERIAL, NAME=ALUMINIUM" in text
    assert "70000.0, 0.33" in text and "2.7E-9" in text


def _beam_sections(text: str) -> dict[str, tuple[dict, list[float], np.ndarray]]:
    """elset -> (its options, (depth, width), n1) of every *BEAM SECTION."""
    out = {}
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if line.startswith("*BEAM SECTION"):
            options = dict(part.strip().split("=") for part in line.split(",")[1:])
            out[options["ELSET"]] = (options, [float(v) for v in lines[k + 1].split(",")],
                                     np.array([float(v) for v in lines[k + 2].split(",")]))
    return out


def _beam_elements(text: str) -> dict[int, tuple[int, int]]:
    out = {}
    for block in re.findall(r"\*ELEMENT, TYPE=B31\n((?:[^*].*\n)+)", text):
        for line in block.splitlines():
            eid, a, b = (int(v) for v in line.split(","))
            out[eid] = (a, b)
    return out


def test_profiles_stand_on_their_side_as_web_and_flange(tmp_path):
    """Each rectangle of each profile where it belongs: CalculiX puts a section's centre at
    node - OFFSET1 depth n1 - OFFSET2 width n2, n2 = t x n1 (t from the beam's first node)."""
    data = profiled_deck()
    data["rods"][1]["side"] = [0, 0, 1]  # rod 2 (a tee) on top of the deck
    data["rods"][3]["flange"] = [0, -1, 0]  # rod 4's angle flange towards -y
    out = mesh_dictionary(tmp_path, data, name="sides")
    text = (out / "mesh.inp").read_text()
    sections, elements, sets = _beam_sections(text), _beam_elements(text), inp_sets(text)
    nodes, _ = inp_mesh(text)
    for rod in data["rods"]:
        p = rod.get("profile") or {"shape": "flat_bar", "h": 100, "tw": 10}
        if p["shape"] == "bulb":  # its equivalent angle
            alpha = 1.1 + (120 - p["h"]) ** 2 / 3000 if p["h"] <= 120 else 1.0
            p = {"shape": "angle", "h": p["h"], "tw": p["tw"], "tf": p["h"] / 9.2 - 2,
                 "bf": alpha * (p["tw"] + p["h"] / 6.7 - 2)}
        web_up = 1.0 if rod.get("side") == [0, 0, 1] else -1.0
        # the flange: where `flange` says, else t x web (t = +x, the rod as written)
        flange_y = rod["flange"][1] if "flange" in rod else np.cross([1, 0, 0], [0, 0, web_up])[1]
        if p["shape"] == "flat_bar":
            wanted = {"": (p["h"], p["tw"], p["h"] / 2, 0.0)}
        else:
            reach = 0.0 if p["shape"] == "tee" else (p["bf"] - p["tw"]) / 2
            wanted = {"_WEB": (p["h"] - p["tf"], p["tw"], (p["h"] - p["tf"]) / 2, 0.0),
                      "_FLANGE": (p["tf"], p["bf"], p["h"] - p["tf"] / 2, reach)}
        area = 0.0
        for suffix, (depth, width, height, aside) in wanted.items():
            options, (d, b), n1 = sections[f"ROD_{rod['id']}{suffix}"]
            assert (d, b) == pytest.approx((depth, width), rel=1e-9)
            assert n1.tolist() == [0.0, 0.0, web_up]  # along the deck's normal, below it by default
            area += d * b
            for eid in sets[f"E:ROD_{rod['id']}{suffix}"]:
                a, c = elements[eid]
                t = nodes[c] - nodes[a]
                n2 = np.cross(t / np.linalg.norm(t), n1)
                centre = -float(options.get("OFFSET1", 0)) * d * n1 - float(options.get("OFFSET2", 0)) * b * n2
                # above the deck's face (half its 10 mm) by the rectangle's own height
                assert centre @ n1 == pytest.approx(5.0 + height, rel=1e-9)
                assert centre[1] == pytest.approx(flange_y * aside, abs=1e-9)
        assert area == pytest.approx(profile_area(rod.get("profile")), rel=1e-9)
        if len(wanted) > 1:
            assert sets[f"E:ROD_{rod['id']}"] == sorted(sets[f"E:ROD_{rod['id']}_WEB"]
                                                         + sets[f"E:ROD_{rod['id']}_FLANGE"])
    bdf = (out / "mesh.bdf").read_text()
    assert bdf.count("PBARL") == 1 and bdf.count("PBEAML") == 3
    assert all(len(line) <= 80 for line in bdf.splitlines())


def test_plate_normal_field_turns_its_sheet_and_its_stiffeners(tmp_path):
    data = json.loads((FIXTURES / "deck_panel.json").read_text())
    data["plates"][1]["normal"] = [0, 0, -1]  # plate 2: the deck's normal down
    out = mesh_dictionary(tmp_path, data, name="turned")
    text = (out / "mesh.inp").read_text()
    nodes, shells = inp_mesh(text)
    sets = inp_sets(text)
    for plate in (1, 2, 3):  # one sheet: all three turn with plate 2
        for eid in sets[f"E:PLATE_{plate}"]:
            p = np.array([nodes[n] for n in shells[eid]])
            n = np.cross(p[2] - p[0], p[-1] - p[1]) if len(p) == 4 else np.cross(p[1] - p[0], p[2] - p[0])
            assert n[2] < 0
    for name, (_, _, n1) in _beam_sections(text).items():
        assert n1.tolist() == [0.0, 0.0, 1.0], name  # against the normal: now on top


# ---------------------------------------------------------------------- bad input
BAD = [
    ({"profile": {"shape": "tee", "h": 200, "tw": 10}}, None, "rod 1", "bf"),
    ({"profile": {"shape": "tee", "h": 200, "tw": 10, "bf": 100, "tf": 250}}, None, "rod 1", "tf"),
    ({"profile": {"shape": "flat_bar", "h": 100, "tw": 10, "bf": 50}}, None, "rod 1", "bf"),
    ({"profile": {"shape": "zed", "h": 100, "tw": 10}}, None, "rod 1", "shape"),
    ({"profile": {"shape": "bulb", "h": -100, "tw": 10}}, None, "rod 1", "h"),
    ({"material": "titanium"}, None, "rod 1", "material"),
    ({}, {"name": "alu", "E": 70000, "nu": 0.6, "rho": 2.7e-9}, "material alu", "nu"),
    ({}, {"name": "alu", "E": -1, "nu": 0.3, "rho": 2.7e-9}, "material alu", "E"),
    ({}, [{"name": "alu", "E": 7e4, "nu": 0.3, "rho": 2.7e-9}, {"name": "ALU", "E": 7e4, "nu": 0.3, "rho": 2.7e-9}],
     "material ALU", "name"),
    ({"side": [1, 0, 0]}, None, "rod 1", "side"),
    ({"flange": [0, 0, 1]}, None, "rod 1", "flange"),
    ({"side": [0, 0, 0]}, None, "rod 1", "side"),
]


@pytest.mark.parametrize("rod_extra, material, entity, field", BAD)
def test_bad_profile_or_material_is_one_line_naming_entity_and_field(tmp_path, rod_extra, material, entity, field):
    data = dictionary([(0, 0, 0), (1000, 0, 0), (1000, 1000, 0), (0, 1000, 0), (0, 500, 0), (1000, 500, 0)],
                      [{"id": 1, "corners": [1, 2, 3, 4]}], rods=[{"id": 1, "points": [5, 6], **rod_extra}])
    if material:
        data["materials"] = material if isinstance(material, list) else [material]
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(data))
    res = subprocess.run([sys.executable, "-m", "shipcad", "run", str(src), "-o", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert entity in lines[0] and field in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_unknown_plate_material_names_the_plate(tmp_path):
    data = dictionary([(0, 0, 0), (1000, 0, 0), (1000, 1000, 0), (0, 1000, 0)],
                      [{"id": 7, "corners": [1, 2, 3, 4], "material": "alu"}])
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(data))
    res = subprocess.run([sys.executable, "-m", "shipcad", "validate", str(src)], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 2
    assert res.stderr.strip() == "error: plate 7: material: 'alu' is not defined (defined: steel)"


# ------------------------------------------------------------ what target_size means
def test_target_size_is_the_base_the_mesher_scales_by_its_size_rule(tmp_path):
    """The schema's promise (docs/schema.md): plating elements about 1.15 x target_size,
    a whole number of them along each side of a structured face."""
    from mesher.plan.settings import PlanSettings

    data = dictionary([(0, 0, 0), (2000, 0, 0), (2000, 1000, 0), (0, 1000, 0)],
                      [{"id": 1, "corners": [1, 2, 3, 4]}], mesh={"target_size": 100})
    out = mesh_dictionary(tmp_path, data)
    nodes, shells = inp_mesh((out / "mesh.inp").read_text())
    edges = []
    for conn in shells.values():
        p = np.array([nodes[n] for n in conn])
        edges += np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).tolist()
    size = 100 * PlanSettings().size_rule
    assert len(shells) == math.ceil(2000 / size - 0.5) * math.ceil(1000 / size - 0.5) == 17 * 9
    assert sorted({round(e, 1) for e in edges}) == [111.1, 117.6]
    assert np.median(edges) / size == pytest.approx(1.0, abs=0.05)


# ------------------------------------------------------------ legacy input, old manifests
REFERENCE = ROOT.parent / "shared" / "reference"


@pytest.mark.skipif(not (REFERENCE / "G1.json").exists(), reason="../shared/reference is absent")
def test_legacy_rods_get_the_default_flat_bar_and_steel():
    from shipcad.api import load

    model, _ = load(REFERENCE / "G1.json")
    assert model.rods and all(r.profile.shape == "flat_bar" and (r.profile.h, r.profile.tw) == (100, 10)
                              and r.material == "steel" and r.side is None for r in model.rods.values())
    assert all(p.material == "steel" and p.normal is None for p in model.plates.values())
    assert set(model.materials) == {"steel"}


def test_a_manifest_without_the_deck_fields_meshes_as_steel_and_flat_bars(deck_folder, tmp_path):
    from mesher.export import write
    from mesher.run import mesh_folder

    old = tmp_path / "old"
    old.mkdir()
    shutil.copy(deck_folder / "geometry.brep", old / "geometry.brep")
    manifest = json.loads((deck_folder / "manifest.json").read_text())
    for key in ("materials", "plates", "rods"):
        del manifest[key]
    (old / "manifest.json").write_text(json.dumps(manifest))
    mesh = mesh_folder(old).mesh
    assert set(mesh.materials) == {"steel"} and not mesh.plate_sides
    write(mesh, tmp_path / "old.inp")
    text = (tmp_path / "old.inp").read_text()
    sections = _beam_sections(text)
    assert len(sections) == 4
    for options, (depth, width), n1 in sections.values():
        assert (depth, width) == (100.0, 10.0) and n1.tolist() == [0.0, 0.0, -1.0]
        assert float(options["OFFSET1"]) * depth == pytest.approx(-55.0)
    assert (text.count("*MATERIAL, NAME=STEEL"), text.count("*MATERIAL")) == (1, 1)


@pytest.mark.parametrize("change, message", [
    (lambda m: m["materials"].append({"name": "alu", "E": 0, "nu": 0.3, "rho": 1e-9}), "material 'alu': E 0"),
    (lambda m: m["plates"][0].update(material="alu"), "plate 1: material 'alu'"),
    (lambda m: m["rods"][0]["profile"].update(h=-1), "rod 1: profile h: -1"),
    (lambda m: m["rods"][0].update(side=[0, 0, 0]), "rod 1: side [0, 0, 0]"),
])
def test_bad_deck_fields_in_a_manifest_are_named(deck_folder, change, message):
    from mesher.manifest import ManifestError, from_dict

    manifest = json.loads((deck_folder / "manifest.json").read_text())
    change(manifest)
    with pytest.raises(ManifestError) as info:
        from_dict(manifest)
    assert message in str(info.value)


# ------------------------------------------------------------- order and round trip
def test_entity_order_does_not_change_the_decks(tmp_path):
    data = profiled_deck()
    data["rods"][1]["side"] = [0, 0, 1]
    shuffled = json.loads(json.dumps(data))
    for key in ("points", "plates", "rods", "response_points", "lines", "materials"):
        shuffled[key] = shuffled[key][::-1]
    first = mesh_dictionary(tmp_path, data, name="first")
    second = mesh_dictionary(tmp_path, shuffled, name="second")
    for name in ("mesh.inp", "mesh.bdf", "manifest.json"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), name


def test_convert_keeps_profiles_materials_sides_and_normals(tmp_path):
    from shipcad.api import load
    from shipcad.readers.native import from_dict, to_dict

    data = profiled_deck()
    data["rods"][1]["side"] = [0, 0, 1]
    data["rods"][3]["flange"] = [0, -1, 0]
    data["plates"][1]["normal"] = [0, 0, -1]
    src = tmp_path / "in.json"
    src.write_text(json.dumps(data))
    model, _ = load(src)
    again = from_dict(json.loads(json.dumps(to_dict(model))))
    assert again.rods == model.rods and again.plates == model.plates and again.materials == model.materials
    assert model.rods[2].profile.shape == "tee" and model.rods[2].side == (0.0, 0.0, 1.0)
    assert model.plates[2].normal == (0.0, 0.0, -1.0) and model.plates[5].material == "aluminium"


def test_the_full_quad_mesh_keeps_the_frames_and_the_sides(deck_folder):
    from mesher.fullquad import split
    from mesher.run import mesh_folder

    mesh = mesh_folder(deck_folder).mesh
    full, _ = split(mesh)
    assert len(full.beams) == 2 * len(mesh.beams)
    np.testing.assert_array_equal(full.beam_web, np.repeat(mesh.beam_web, 2, axis=0))
    np.testing.assert_array_equal(full.beam_plate_offset, np.repeat(mesh.beam_plate_offset, 2))
    for key, nodes in mesh.plate_sides.items():
        new = full.plate_sides[key]
        assert set(nodes.tolist()) < set(new.tolist())
        assert len(new) == 2 * len(nodes) - 1  # a midpoint between each two neighbours along the side
