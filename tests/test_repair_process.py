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
