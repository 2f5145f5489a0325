"""The whole pipeline through the CLI: run, mesh, score; CalculiX solves our deck."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import FIXTURES

OUTPUTS = {"geometry.brep", "geometry.step", "manifest.json", "repair-report.json", "mesh.msh", "mesh.vtu",
           "mesh.bdf", "mesh.inp", "report.json", "report.html"}


def shipcad(*args):
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def deck_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "deck"
    result = shipcad("run", FIXTURES / "deck_panel.json", "-o", out, "-q")
    return out, result


def test_run_writes_every_output_and_a_report(deck_run):
    out, result = deck_run
    assert result.returncode in (0, 3), result.stderr
    names = {p.name for p in out.iterdir()}
    assert OUTPUTS <= names
    report = json.loads((out / "report.json").read_text())
    flagged = report["quality_flag"]["raised"]
    assert (result.returncode == 3) == flagged
    assert flagged == ({"mesh-fullquad.msh", "mesh-fullquad.inp"} <= names)
    scores = report["scores"]
    assert scores["conformity"]["hanging_nodes"] == 0
    assert scores["conformity"]["duplicate_nodes"] == 0
    assert scores["webs"]["violations"] == 0 and scores["webs"]["checked_edges"] > 0
    assert scores["response_points"]["not_nodes"] == []
    assert scores["quality"]["n_elements"] == report["counts"]["quads"] + report["counts"]["trias"]
    assert set(report["versions"]) >= {"gmsh", "numpy"}
    assert "repair" in report and report["repair"]["valid"]


def test_mesh_from_a_repaired_folder_and_exit_codes(tmp_path):
    repaired = tmp_path / "rep"
    assert shipcad("repair", FIXTURES / "warped_patch.json", "-o", repaired, "-q").returncode == 0
    out = tmp_path / "mesh"
    low = shipcad("mesh", repaired, "-o", out, "--tau-min", "0", "-q")
    assert low.returncode == 0, low.stderr
    assert not (out / "mesh-fullquad.msh").exists()
    high = shipcad("mesh", repaired, "-o", tmp_path / "mesh2", "--tau-min", "100", "-q")
    assert high.returncode == 3, high.stderr
    report = json.loads((tmp_path / "mesh2" / "report.json").read_text())
    assert report["fullquad"]["quality"]["n_trias"] == 0
    assert report["fullquad"]["conformity"]["hanging_nodes"] == 0
    bad = shipcad("mesh", tmp_path / "nothing", "-o", tmp_path / "m3", "-q")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_score_reads_any_mesh_and_reports_json(deck_run):
    out, _ = deck_run
    result = shipcad("score", out / "mesh.vtu", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    report = json.loads((out / "report.json").read_text())
    assert data["quality"]["n_elements"] == report["scores"]["quality"]["n_elements"]
    assert data["quality"]["eta_bar"] == pytest.approx(report["scores"]["quality"]["eta_bar"], abs=1e-6)
    missing = shipcad("score", out / "nope.msh")
    assert missing.returncode == 2 and "nope.msh" in missing.stderr


def test_meshes_are_byte_identical_run_to_run(deck_run, tmp_path):
    out, _ = deck_run
    again = tmp_path / "again"
    shipcad("run", FIXTURES / "deck_panel.json", "-o", again, "-q")
    for name in ("geometry.brep", "mesh.msh", "mesh.bdf", "mesh.inp"):
        assert (out / name).read_bytes() == (again / name).read_bytes(), name


@pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX (ccx) is not installed")
def test_calculix_solves_the_fixture_deck(deck_run, tmp_path):
    out, _ = deck_run
    model = (out / "mesh.inp").read_text()
    nodes = []
    in_nodes = False
    for line in model.splitlines():
        if line.upper().startswith("*NODE"):
            in_nodes = True
            continue
        if line.startswith("*"):
            in_nodes = False
        elif in_nodes and line.strip():
            parts = [p.strip() for p in line.split(",")]
            nodes.append((int(parts[0]), float(parts[1]), float(parts[2]), float(parts[3])))
    xyz = np.array([n[1:] for n in nodes])
    ids = np.array([n[0] for n in nodes])
    x0 = xyz[:, 0].min()
    clamped = ids[np.abs(xyz[:, 0] - x0) < 1e-6]
    far = ids[np.argmax(xyz[:, 0])]
    step = ["*NSET, NSET=CLAMPED"] + [", ".join(map(str, clamped[i:i + 16])) for i in range(0, len(clamped), 16)]
    step += ["*STEP", "*STATIC", "*BOUNDARY", "CLAMPED, 1, 6", "*CLOAD", f"{far}, 3, -1000.",
             "*NODE FILE", "U", "*NODE PRINT, NSET=NALL", "U", "*END STEP"]
    job = tmp_path / "deck.inp"
    job.write_text(model + "\n" + "\n".join(step) + "\n")
    result = subprocess.run(["ccx", "deck"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:]
    assert "ERROR" not in result.stdout.upper()
    dat = (tmp_path / "deck.dat").read_text()
    values = [abs(float(v)) for line in dat.splitlines()[3:] for v in line.split()[1:4]
              if line.strip() and line.split()[0].isdigit()]
    assert values and max(values) > 0
