"""`run` repairs in a child process that ends before meshing (shipcad/repair_process.py):
the command's own process never loads OCP, the files are those `shipcad repair` writes
in its own process, and a failure or a crash in the child comes back as one named
error with nothing written. Each case runs in a fresh interpreter, as a command does
(a process that has loaded OCP already repairs in itself)."""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "fixtures" / "deck_panel.json"


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_run_repairs_in_a_child_and_writes_what_repair_writes(tmp_path):
    probe = ("import sys\nfrom shipcad.cli import main\ncode = main(sys.argv[1:])\n"
             "print('OCP' in sys.modules, code, file=sys.stderr)")
    done = _python(probe, "run", str(DECK), "-o", str(tmp_path / "run"), "-q", "--jobs", "1")
    assert done.stderr.strip().splitlines()[-1] == "False 0", done.stderr
    done = _python(probe, "repair", str(DECK), "-o", str(tmp_path / "repair"), "-q")
    assert done.stderr.strip().splitlines()[-1] == "True 0", done.stderr
    for name in ("geometry.brep", "geometry.step", "manifest.json"):
        assert _digest(tmp_path / "run" / name) == _digest(tmp_path / "repair" / name), name
    assert (tmp_path / "run" / "mesh.msh").stat().st_size > 0
    # the repair's costs name the process that paid them, as the timeline does
    resources = json.loads((tmp_path / "run" / "repair-report.json").read_text())["resources"]
    assert {r["process"] for r in resources.values()} == {"shipcad.repair"}, resources
    assert {"repair.fuse", "write.geometry.brep", "write.geometry.step"} <= set(resources)
    in_itself = json.loads((tmp_path / "repair" / "repair-report.json").read_text())["resources"]
    assert {r["process"] for r in in_itself.values()} == {"shipcad"}


FAILING = """
import os, signal, sys
from shipcad import api
from shipcad.errors import GeometryError
from shipcad.meshing import MeshSettings

def failing(model, progress=None, timeline=None):
    if sys.argv[2] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    raise GeometryError(f"{model.name}: repair stage, general fuse: it broke")

api.repair = failing  # the fork inherits it
try:
    api.run_file(sys.argv[1], sys.argv[3], settings=MeshSettings(jobs=1))
except GeometryError as exc:
    print(f"GeometryError: {exc}")
print("OCP" in sys.modules)
"""


def test_an_error_in_the_child_is_raised_here_and_nothing_is_written(tmp_path):
    done = _python(FAILING, str(DECK), "raise", str(tmp_path / "out"))
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: repair stage, general fuse: it broke",
                                        "False"], (done.stdout, done.stderr)
    assert not (tmp_path / "out").exists()


def test_a_child_that_dies_is_named_and_nothing_is_written(tmp_path):
    done = _python(FAILING, str(DECK), "kill", str(tmp_path / "out"))
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: the repair process ended without a result "
                                        "(killed by SIGKILL)", "False"], (done.stdout, done.stderr)
    assert not (tmp_path / "out").exists()


GEOMETRY_FIRST = """
import json, sys
from shipcad import api
from shipcad.meshing import MeshSettings

api.REPAIR_APART_PLATES = 1  # as a model of 1,000 plates or more
api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2))
print("OCP" in sys.modules)
"""
SAME_BYTES = ("geometry.brep", "geometry.step", "manifest.json", "repair-report.json", "mesh.msh", "mesh.bdf",
              "mesh.inp")


def test_two_jobs_on_a_large_model_mesh_while_the_child_writes_the_step(tmp_path):
    """With two jobs, the child hands over geometry.brep first: the same files as one job
    (repair apart, then mesh), the repair's report whole in report.json, and the STEP
    written while the mesher works."""
    done = _python(GEOMETRY_FIRST, str(DECK), str(tmp_path / "first"))
    assert done.returncode == 0 and done.stdout.strip() == "False", (done.stdout, done.stderr)
    sequential = _python("import sys\nfrom shipcad.cli import main\nsys.exit(main(sys.argv[1:]))",
                         "run", str(DECK), "-o", str(tmp_path / "one"), "-q", "--jobs", "1")
    assert sequential.returncode == 0, sequential.stderr
    for name in SAME_BYTES:
        if name == "repair-report.json":  # its resources hold times
            a, b = (json.loads((tmp_path / d / name).read_text()) for d in ("first", "one"))
            for report in (a, b):
                report.pop("resources"), report.pop("timings_s")
            assert a == b
        else:
            assert _digest(tmp_path / "first" / name) == _digest(tmp_path / "one" / name), name
    report = json.loads((tmp_path / "first" / "report.json").read_text())
    assert "write.geometry.step" in report["repair"]["resources"]
    s = {span["step"]: span for span in report["timeline"]}
    assert s["write.geometry.step"]["process"] == "shipcad.repair"
    assert s["write.geometry.brep"]["end_s"] <= s["mesh.check"]["start_s"] + 0.05
    assert s["write.geometry.step"]["start_s"] < s["mesh.mesh"]["end_s"]


STEP_FAILS = """
import sys
from shipcad import api
from shipcad.errors import GeometryError
from shipcad.meshing import MeshSettings

def failing(*args, **kwargs):
    raise GeometryError("deck-panel: cannot write geometry.step")

api.REPAIR_APART_PLATES = 1
api.write_repair_rest = failing  # the fork inherits it: fails after geometry.brep, while the mesher works
try:
    api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2))
except GeometryError as exc:
    print(f"GeometryError: {exc}")
"""


def test_a_step_that_fails_while_the_mesher_works_is_named_and_nothing_is_left(tmp_path):
    done = _python(STEP_FAILS, str(DECK), str(tmp_path / "out"))
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: cannot write geometry.step"], \
        (done.stdout, done.stderr)
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == []
