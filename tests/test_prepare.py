"""The repair's kernel-free preparation (`shipcad.repair.prepare`): it loads no kernel;
a repair given it makes what a repair that prepares itself makes, byte for byte;
`shipcad run` prepares the model in its own process while the child forked ahead loads
the kernel, and the child starts on the shapes."""
from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from shipcad import api
from shipcad.outputs import write_brep
from shipcad.repair import pipeline
from shipcad.repair.prepare import prepare

from conftest import FIXTURES

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_preparation_loads_no_kernel():
    code = ("import sys\nfrom shipcad.api import load_checked\nfrom shipcad.repair.prepare import prepare\n"
            "model, _ = load_checked(sys.argv[1])\nprepared = prepare(model)\n"
            "print(len(prepared.layouts), len(prepared.fixes), sorted(prepared.costs), 'OCP' in sys.modules)")
    done = _python(code, str(FIXTURES / "double_bottom_dirty.json"))
    assert done.returncode == 0, done.stderr[-3000:]
    layouts, fixes, *rest = done.stdout.strip().split(" ", 2)
    assert int(layouts) > 0 and int(fixes) > 0
    assert rest[0] == "['repair.layouts', 'repair.snap'] False", done.stdout


@pytest.mark.parametrize("name", ["double_bottom_dirty", "deck_panel_dirty"])
def test_a_repair_given_its_preparation_makes_what_it_would_make_itself(name, tmp_path):
    model, _ = api.load(FIXTURES / f"{name}.json")
    prepared = pickle.loads(pickle.dumps(prepare(model)))  # as the child forked ahead receives it
    given = pipeline.repair(model, prepared=prepared)
    itself = pipeline.repair(model)
    write_brep(tmp_path / "given.brep", given.shape)
    write_brep(tmp_path / "itself.brep", itself.shape)
    assert (tmp_path / "given.brep").read_bytes() == (tmp_path / "itself.brep").read_bytes()
    assert given.manifest.dumps() == itself.manifest.dumps()
    untimed = {"timings_s", "resources"}
    assert ({k: v for k, v in given.report.items() if k not in untimed}
            == {k: v for k, v in itself.report.items() if k not in untimed})
    assert list(given.report["timings_s"]) == list(itself.report["timings_s"])
    assert {"snap", "layouts", "build"} <= set(given.report["timings_s"])


RUN_PREFORKED = """
import json, sys
from shipcad import api, repair_process
from shipcad.meshing import MeshSettings
from mesher.timeline import Timeline

repair_process.PREPARE_HERE_UP_TO_PLATES = int(sys.argv[3])
repair_process.prefork()  # as `shipcad run` does first
timeline = Timeline()
repaired, stage = api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2), timeline=timeline)
spans = {step: (process, start, end) for step, process, start, end, _ in timeline.spans}
print(json.dumps({"spans": {k: spans[k] for k in ("repair.snap", "repair.layouts", "repair.build")},
                  "resources": {k: v["process"] for k, v in repaired.report["resources"].items()}}))
"""


def test_run_prepares_the_model_while_the_child_forked_ahead_loads_the_kernel(tmp_path):
    done = _python(RUN_PREFORKED, str(FIXTURES / "double_bottom_dirty.json"), str(tmp_path / "out"), "400")
    assert done.returncode == 0, done.stderr[-3000:]
    said = json.loads(done.stdout.strip().splitlines()[-1])
    spans, resources = said["spans"], said["resources"]
    assert spans["repair.snap"][0] == spans["repair.layouts"][0] == "shipcad"
    assert spans["repair.build"][0] == "shipcad.repair"
    assert spans["repair.build"][1] >= spans["repair.layouts"][2]  # the child built from the preparation sent
    assert resources["repair.snap"] == resources["repair.layouts"] == "shipcad"
    assert resources["repair.build"] == resources["repair.fuse"] == "shipcad.repair"
    written = json.loads((tmp_path / "out" / "repair-report.json").read_text())
    assert written["resources"]["repair.snap"]["process"] == "shipcad"
    assert written["timings_s"]["snap"] > 0 and written["timings_s"]["layouts"] > 0


def test_run_leaves_a_large_model_to_the_child_to_prepare(tmp_path):
    """A model of more plates than `PREPARE_HERE_UP_TO_PLATES` (36 > 10 here) is prepared by
    the child, and the files are the same."""
    done = _python(RUN_PREFORKED, str(FIXTURES / "double_bottom_dirty.json"), str(tmp_path / "child"), "10")
    assert done.returncode == 0, done.stderr[-3000:]
    said = json.loads(done.stdout.strip().splitlines()[-1])
    assert {process for process, _, _ in said["spans"].values()} == {"shipcad.repair"}
    assert set(said["resources"].values()) == {"shipcad.repair"}
    here = _python(RUN_PREFORKED, str(FIXTURES / "double_bottom_dirty.json"), str(tmp_path / "here"), "400")
    assert here.returncode == 0, here.stderr[-3000:]
    for name in ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.bdf"):
        assert (tmp_path / "child" / name).read_bytes() == (tmp_path / "here" / name).read_bytes(), name
