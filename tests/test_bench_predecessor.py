"""bench/predecessor.py: alternated runs of the predecessor and of `shipcad run`, their
ratios and both meshes scored alike. A stand-in predecessor here (the real one is GPLv3
and not part of the project) writes a known mesh, or fails as the real one does on W1."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "predecessor.py"

STAND_IN = '''
import json, os, sys, time
from pathlib import Path
import meshio
import numpy as np

model = Path(sys.argv[1])
if os.environ.get("STAND_IN_SEEN"):  # what the stand-in was given: the sections of its JSON
    with open(os.environ["STAND_IN_SEEN"], "a") as seen:
        seen.write(model.name + " " + " ".join(sorted(json.loads(model.read_text()))) + "\\n")
if "dirty" in model.name:
    print("Exception: Could not create surface", file=sys.stderr)
    sys.exit(1)
time.sleep(0.2)
points = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0], [3, 0.5, 0]], dtype=float)
cells = [("quad", np.array([[0, 1, 4, 3], [1, 2, 5, 4]])), ("triangle", np.array([[2, 6, 5]]))]
meshio.write(f"RecombinedFinalMesh-{model.stem}.msh", meshio.Mesh(points, cells), file_format="gmsh22", binary=False)
'''


def stand_in(tmp_path: Path) -> Path:
    folder = tmp_path / "pyREMAKEmsh"
    folder.mkdir()
    (folder / "pyREMAKEmsh.py").write_text("# stand-in\n")
    (folder / "Execute-pyREMAKEmsh.py").write_text(STAND_IN)
    return folder


def test_alternated_runs_give_ratios_and_both_meshes_scored_alike(tmp_path):
    out = tmp_path / "side.json"
    models = f"{ROOT / 'fixtures' / 'deck_panel.json'},{ROOT / 'fixtures' / 'deck_panel_dirty.json'}"
    done = subprocess.run([sys.executable, str(SCRIPT), "--predecessor", str(stand_in(tmp_path)),
                           "--python", sys.executable, "--only", models, "--rounds", "2", "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    document = json.loads(out.read_text())
    row = document["models"]["deck_panel"]
    assert row["rounds"] == row["rounds_both_ran"] == 2
    assert row["predecessor_wall_s"] >= 0.2 and row["ours_wall_s"] > 0
    assert row["ratio_wall_s"] == row["ours_wall_s"] / row["predecessor_wall_s"]
    low, high = row["pair_ratio_wall_s"]
    assert 0 < low <= high
    assert row["ours_max_process_rss_mb"] > 0 and row["predecessor_max_process_rss_mb"] > 0
    theirs, ours = document["quality"]["deck_panel"]["predecessor"], document["quality"]["deck_panel"]["shipcad"]
    assert (theirs["n_quads"], theirs["n_trias"], theirs["n_elements"]) == (2, 1, 3)
    assert theirs["eta_bar"] == 100.0 and theirs["hanging_nodes"] == 0
    plates = json.loads((ROOT / "fixtures" / "deck_panel.json").read_text())["plates"]
    assert ours["n_elements"] > len(plates) and ours["hanging_nodes"] == 0
    # a model the predecessor cannot mesh: its error, no ratio; ours still ran
    failed = document["models"]["deck_panel_dirty"]
    assert failed["rounds_both_ran"] == 0 and "ratio_wall_s" not in failed
    assert "Could not create surface" in failed["predecessor_error"] and failed["ours_wall_s"] > 0
    assert "the predecessor did not finish: Exception: Could not create surface" in done.stdout
    assert "deck_panel_dirty" in done.stdout and "eta_bar" in done.stdout
    # the order alternates: the predecessor first in round 1, ours first in round 2
    assert [r["first"] for r in document["runs"]["deck_panel"]] == ["predecessor", "shipcad"]


def test_bad_options_are_refused_in_one_line(tmp_path):
    for argv, said in ((["--predecessor", str(tmp_path)], "holds no Execute-pyREMAKEmsh.py"),
                       (["--predecessor", str(stand_in(tmp_path)), "--python", sys.executable,
                         "--only", "no_such_model"], "no_such_model is neither a reference geometry")):
        done = subprocess.run([sys.executable, str(SCRIPT), *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2 and said in done.stderr and "Traceback" not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def test_a_generated_grid_goes_to_both_tools_as_legacy_json(tmp_path):
    seen = tmp_path / "seen.txt"
    out = tmp_path / "side.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--predecessor", str(stand_in(tmp_path)),
                           "--python", sys.executable, "--only", "grid_1x1", "--rounds", "1", "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "STAND_IN_SEEN": str(seen)})
    assert done.returncode == 0, done.stderr[-2000:]
    name, *sections = seen.read_text().split()
    assert name == "grid_1x1.json"
    assert {"Points", "Surfaces", "WebSurfaces", "SurfacesWithHoles", "Stiffeners", "DistancesForMeshSize"} <= set(sections)
    row = json.loads(out.read_text())["models"]["grid_1x1"]
    assert row["rounds_both_ran"] == 1 and row["ours_wall_s"] > 0
    ours = json.loads(out.read_text())["quality"]["grid_1x1"]["shipcad"]
    assert ours["n_elements"] > 0 and ours["hanging_nodes"] == 0
