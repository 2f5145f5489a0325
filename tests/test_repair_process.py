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

import pytest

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
    # (the command prepares the model, kernel-free, while the child forked ahead loads the kernel)
    prepared_here = {"repair.snap", "repair.layouts"}
    assert {name for name, r in resources.items() if r["process"] == "shipcad"} == prepared_here, resources
    assert {r["process"] for name, r in resources.items() if name not in prepared_here} == {"shipcad.repair"}
    assert {"repair.fuse", "write.geometry.brep", "write.geometry.step"} <= set(resources)
    in_itself = json.loads((tmp_path / "repair" / "repair-report.json").read_text())["resources"]
    assert {r["process"] for r in in_itself.values()} == {"shipcad"}


FAILING = """
import os, signal, sys
from shipcad import api
from shipcad.errors import GeometryError
from shipcad.meshing import MeshSettings

def failing(*args, **kwargs):
    if sys.argv[2] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    raise GeometryError(FAILURES[sys.argv[4]])

FAILURES = {"repair": "deck-panel: repair stage, general fuse: it broke",
            "files": "deck-panel: geometry.step: the disk broke"}
if sys.argv[4] == "repair":
    api.repair = failing  # the fork inherits it
else:
    api.write_repair_rest = failing  # after geometry.brep and, with two jobs, the manifest's hand-over
try:
    api.run_file(sys.argv[1], sys.argv[3], settings=MeshSettings(jobs=int(sys.argv[5])))
except GeometryError as exc:
    print(f"GeometryError: {exc}")
print("OCP" in sys.modules)
"""


def test_an_error_in_the_child_is_raised_here_and_nothing_is_written(tmp_path):
    done = _python(FAILING, str(DECK), "raise", str(tmp_path / "out"), "repair", "1")
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: repair stage, general fuse: it broke",
                                        "False"], (done.stdout, done.stderr)
    assert not (tmp_path / "out").exists()


def test_a_child_that_dies_is_named_and_nothing_is_written(tmp_path):
    done = _python(FAILING, str(DECK), "kill", str(tmp_path / "out"), "repair", "1")
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: the repair process ended without a result "
                                        "(killed by SIGKILL)", "False"], (done.stdout, done.stderr)
    assert not (tmp_path / "out").exists()


MESHING_MEANWHILE = """
import hashlib, json, sys
from pathlib import Path
import time
from shipcad import api, cad_export
from shipcad.meshing import MeshSettings

prepare_step = cad_export.prepare_step

def slow_prepare_step(*args, **kwargs):  # a STEP as slow as a large model's: the mesh must not wait for it
    time.sleep(float(sys.argv[3]))
    return prepare_step(*args, **kwargs)

cad_export.prepare_step = slow_prepare_step  # the fork inherits it
repaired, stage = api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2))
folder = Path(sys.argv[2])
digests = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in folder.iterdir()}
spans = json.loads((folder / "report.json").read_text())["timeline"]
print(json.dumps({"digests": digests, "spans": spans, "ocp": "OCP" in sys.modules,
                  "repair_report": repaired.report == json.loads((folder / "repair-report.json").read_text())}))
"""


IN_THIS_PROCESS = """
import sys
import OCP  # a process that has loaded the kernel repairs in itself, the STEP in a thread
from shipcad.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_with_two_jobs_the_mesh_is_made_while_the_child_writes_the_step(tmp_path):
    """With two jobs, the repair child hands the mesher its manifest once geometry.brep is
    written and writes the STEP while the mesh is made: the same files as the run that
    repairs in its own process, the STEP's writing inside the meshing's span."""
    done = _python(MESHING_MEANWHILE, str(DECK), str(tmp_path / "apart"), "4")
    assert done.returncode == 0, done.stderr[-3000:]
    apart = json.loads(done.stdout.strip().splitlines()[-1])
    assert apart["ocp"] is False and apart["repair_report"] is True
    here = _python(IN_THIS_PROCESS, "run", str(DECK), "-o", str(tmp_path / "here"), "-q", "--jobs", "2")
    assert here.returncode == 0, here.stderr[-3000:]
    assert "shipcad.repair" not in {s["process"] for s in json.loads((tmp_path / "here" / "report.json").read_text())["timeline"]}
    for name, digest in apart["digests"].items():
        if name not in ("report.json", "repair-report.json", "report.html"):  # timings differ
            assert digest == _digest(tmp_path / "here" / name), name
    assert set(apart["digests"]) == {f.name for f in (tmp_path / "here").iterdir()}
    spans = {(s["step"], s["process"]): s for s in apart["spans"]}
    step = max((s for s in apart["spans"] if s["step"] == "write.geometry.step"), key=lambda s: s["start_s"])
    assert step["process"] == "shipcad.repair"
    meshing = spans["mesh.mesh", "mesher.worker"]
    assert spans["write.geometry.brep", "shipcad.repair"]["end_s"] <= meshing["start_s"] < step["start_s"], spans
    report = json.loads((tmp_path / "apart" / "report.json").read_text())
    assert report["repair"]["resources"]["write.geometry.step"]["process"] == "shipcad.repair"


def test_a_child_failing_while_the_mesh_is_made_fails_the_run_and_nothing_is_written(tmp_path):
    done = _python(FAILING, str(DECK), "raise", str(tmp_path / "out"), "files", "2")
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: geometry.step: the disk broke", "False"], \
        (done.stdout, done.stderr[-3000:])
    assert not (tmp_path / "out").exists()
    done = _python(FAILING, str(DECK), "kill", str(tmp_path / "out"), "files", "2")
    assert done.stdout.splitlines() == ["GeometryError: deck-panel: the repair process ended without a result "
                                        "(killed by SIGKILL)", "False"], (done.stdout, done.stderr[-3000:])
    assert not (tmp_path / "out").exists()


SHORT_OF_MEMORY = """
import sys
from shipcad import api, repair_process
from shipcad.meshing import MeshSettings

repair_process.OVERLAP_ROOM = 1e9  # no machine has that much: the child writes its four files first
repaired, stage = api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2))
print(repaired.manifest.step is not None, "OCP" in sys.modules)
"""


def test_short_of_memory_the_child_writes_its_files_before_the_mesh_is_made(tmp_path):
    done = _python(SHORT_OF_MEMORY, str(DECK), str(tmp_path / "out"))
    assert done.stdout.split() == ["True", "False"], (done.stdout, done.stderr[-3000:])
    spans = json.loads((tmp_path / "out" / "report.json").read_text())["timeline"]
    last_file = max(s["end_s"] for s in spans if s["process"] == "shipcad.repair")
    meshing = next(s for s in spans if s["step"] == "mesh.mesh")
    assert last_file <= meshing["start_s"], spans
    here = _python(IN_THIS_PROCESS, "run", str(DECK), "-o", str(tmp_path / "here"), "-q", "--jobs", "2")
    assert here.returncode == 0, here.stderr[-3000:]
    for name in ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.bdf", "mesh.inp", "mesh.vtu"):
        assert _digest(tmp_path / "out" / name) == _digest(tmp_path / "here" / name), name


def _sharp_corner_doc() -> dict:
    """W1's roof triangle on its flange strip, 6.45 degrees apart (test_slivers): a sharp
    corner, its warning and an extreme to report."""
    points = {1: (5500, 3713, 9050), 2: (6500, 3600, 9056), 3: (5500, 3913, 9050),
              4: (5500, 3713, 8400), 5: (5530, 3713, 8400), 6: (5530, 3713, 9050)}
    return {"format": "shipcad", "version": 1, "name": "sharp", "tolerance": 2.0, "mesh": {"target_size": 20},
            "points": [{"id": i, "xyz": list(xyz)} for i, xyz in points.items()],
            "plates": [{"id": 28, "corners": [1, 2, 3], "thickness": 10},
                       {"id": 54, "corners": [1, 4, 5, 6], "kind": "flange", "thickness": 10}]}


def _without_costs(report: dict) -> dict:
    return {k: v for k, v in report.items() if k not in ("timings_s", "resources")}


def test_the_child_checks_the_shape_after_handing_over_and_reports_as_the_repair_does(tmp_path):
    """With two jobs the child hands the mesher its manifest before it looks for short
    edges, sharp corners and extreme sizes (report sections and warnings only): its
    repair report is the one `shipcad repair` writes, in the same order, timings apart."""
    doc = tmp_path / "sharp.json"
    doc.write_text(json.dumps(_sharp_corner_doc()))
    done = _python(MESHING_MEANWHILE, str(doc), str(tmp_path / "apart"), "0")
    assert done.returncode == 0, done.stderr[-3000:]
    here = _python(IN_THIS_PROCESS, "repair", str(doc), "-o", str(tmp_path / "here"), "-q")
    assert here.returncode == 0, here.stderr[-3000:]
    apart = json.loads((tmp_path / "apart" / "repair-report.json").read_text())
    alone = json.loads((tmp_path / "here" / "repair-report.json").read_text())
    assert apart["sharp_corners"]["count"] >= 1 and any("sharp corner" in w for w in apart["warnings"])
    assert _without_costs(apart) == _without_costs(alone)
    assert list(apart) == list(alone)
    assert list(apart["timings_s"]) == list(alone["timings_s"])
    assert list(apart["resources"]) == list(alone["resources"])
    assert apart["timings_s"]["total"] >= apart["timings_s"]["sharp_corners"] > 0
    spans = json.loads((tmp_path / "apart" / "report.json").read_text())["timeline"]
    checks = next(s for s in spans if s["step"] == "repair.short edges and sharp corners")
    brep = next(s for s in spans if s["step"] == "write.geometry.brep")
    assert checks["process"] == "shipcad.repair" and checks["start_s"] >= brep["end_s"], spans
    assert report_warnings_are_in_report_json(tmp_path / "apart")


def report_warnings_are_in_report_json(folder: Path) -> bool:
    """report.json's copy of the repair report has the checks' warnings too."""
    report = json.loads((folder / "report.json").read_text())
    return any("sharp corner" in w for w in report["repair"]["warnings"])


PREFORK = """
import json, os, sys, time
from shipcad import repair_process

repair_process.prefork()  # as `shipcad run` does first
child = repair_process._preforked.pid
os.kill(child, 0)  # alive, loading the kernel or waiting for its job
if sys.argv[1] == "drop":
    repair_process.drop_prefork()
    try:
        os.waitpid(child, os.WNOHANG)
        reaped = False
    except ChildProcessError:
        reaped = True
    print(json.dumps({"reaped": reaped, "ocp": "OCP" in sys.modules}))
else:
    import signal
    from shipcad import api
    from shipcad.errors import GeometryError
    from shipcad.meshing import MeshSettings
    os.kill(child, signal.SIGKILL)
    try:
        api.run_file(sys.argv[2], sys.argv[3], settings=MeshSettings(jobs=int(sys.argv[4])))
    except GeometryError as exc:
        print(f"GeometryError: {exc}")
"""


def test_a_child_forked_ahead_and_never_given_a_job_is_ended_and_reaped():
    done = _python(PREFORK, "drop")
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"reaped": True, "ocp": False}, done.stderr[-3000:]


def test_a_child_forked_ahead_that_dies_before_its_job_is_named_and_nothing_is_written(tmp_path):
    for jobs in ("1", "2"):
        done = _python(PREFORK, "kill", str(DECK), str(tmp_path / "out"), jobs)
        assert done.stdout.splitlines() == ["GeometryError: deck-panel: the repair process ended without a result "
                                            "(killed by SIGKILL)"], (jobs, done.stdout, done.stderr[-3000:])
        assert not (tmp_path / "out").exists()


def test_run_forks_its_repair_child_before_reading_and_writes_the_same_files(tmp_path):
    """`shipcad run` forks the repair's child first, which loads the kernel while the
    command reads the model (the child's `repair.load` begins before `read` ends): the
    files are those of a repair child forked once the model is read."""
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(DECK), "-o", str(tmp_path / "cli"), "-q"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    later = _python(MESHING_MEANWHILE, str(DECK), str(tmp_path / "later"), "0")
    assert later.returncode == 0, later.stderr[-3000:]
    for name in ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.bdf", "mesh.inp", "mesh.vtu"):
        assert _digest(tmp_path / "cli" / name) == _digest(tmp_path / "later" / name), name
    spans = json.loads((tmp_path / "cli" / "report.json").read_text())["timeline"]
    load = next(s for s in spans if s["step"] == "repair.load")
    read = next(s for s in spans if s["step"] == "read")
    assert load["process"] == "shipcad.repair" and load["start_s"] < read["end_s"], spans
    resources = json.loads((tmp_path / "cli" / "repair-report.json").read_text())["resources"]
    assert resources["repair.load"]["seconds"] == pytest.approx(load["wall_s"], abs=0.002)
    assert resources["repair.load"]["process"] == "shipcad.repair"


def test_a_refused_run_leaves_no_child_behind(tmp_path):
    """Bad input: exit 2 at once, one line, no files, and the child forked ahead ended with
    the command (a reader of its output sees the end when the command ends)."""
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "shipcad", "version": 1, "name": "bad", "tolerance": 2.0,
                               "points": [{"id": 1, "xyz": [0, 0, 0]}],
                               "plates": [{"id": 17, "corners": [1, 204, 1], "thickness": 10}]}))
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(bad), "-o", str(tmp_path / "out")],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "204" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


LATE_IMPORTS = """
import json, sys
from shipcad import repair_process

received = repair_process.RepairInFlight.read_until_manifest
loaded = {}

def noting(self):
    received(self)
    loaded["at_hand_over"] = set(sys.modules)

repair_process.RepairInFlight.read_until_manifest = noting
from shipcad.cli import main
code = main(sys.argv[1:])
late = sorted(m for m in set(sys.modules) - loaded["at_hand_over"] if m.split(".")[0] in ("mesher", "metrics") or m == "meshio")
print(json.dumps({"code": code, "late": late}))
"""


def test_run_loads_what_it_needs_to_mesh_and_score_while_the_child_repairs(tmp_path):
    """The command's own modules for the meshing process's job, the scores and the report
    are loaded while the repair runs (`mesher.stage.load_ahead`), not after the manifest
    comes, when the mesh waits for them."""
    done = _python(LATE_IMPORTS, "run", str(DECK), "-o", str(tmp_path / "out"), "-q", "--jobs", "2")
    answer = json.loads(done.stdout.strip().splitlines()[-1])
    assert answer == {"code": 0, "late": []}, (answer, done.stderr[-2000:])


DIRTY = ROOT / "fixtures" / "deck_panel_dirty.json"


def test_the_validation_advice_is_worked_out_while_the_child_repairs_and_reported_in_order(tmp_path):
    """`run` checks the model (every refusal), starts the repair, and only then works out
    the validation's advice (gaps, the fixes the repair will make: `validate.advice`):
    the repair report's warnings are `shipcad repair`'s, in the same order."""
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(DIRTY), "-o", str(tmp_path / "run"), "-q"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    alone = _python(IN_THIS_PROCESS, "repair", str(DIRTY), "-o", str(tmp_path / "alone"), "-q")
    assert alone.returncode == 0, alone.stderr[-3000:]
    ran = json.loads((tmp_path / "run" / "repair-report.json").read_text())["warnings"]
    assert ran == json.loads((tmp_path / "alone" / "repair-report.json").read_text())["warnings"]
    assert sum("the repair will" in w for w in ran) >= 5, ran
    spans = json.loads((tmp_path / "run" / "report.json").read_text())["timeline"]
    advice = next(s for s in spans if s["step"] == "read.advice")
    read = next(s for s in spans if s["step"] == "read")
    load = next(s for s in spans if s["step"] == "repair.load")
    assert advice["process"] == "shipcad" and advice["start_s"] >= read["end_s"] and load["start_s"] < advice["end_s"]


ADVICE = """
import json, sys
from shipcad import api, repair_process
from shipcad.errors import InputError
from shipcad.meshing import MeshSettings

def failing(model):
    raise InputError("plate 3: the advice broke", "plates")

def many(model):
    return [f"warning {i}: " + "x" * 200 for i in range(5000)]  # 1 MB: many times a pipe's buffer

api.advice = failing if sys.argv[3] == "fail" else many
repair_process.prefork()
child = repair_process._preforked.pid
from mesher.timeline import Timeline, clock
heard = []
timeline = Timeline()
try:
    repaired, stage = api.run_file(sys.argv[1], sys.argv[2], settings=MeshSettings(jobs=2),
                                   progress=lambda what: heard.append((getattr(what, "stage", None), clock())),
                                   timeline=timeline)
    warnings = repaired.report["warnings"]
    numbers = [int(w.split(":")[0].split()[1]) for w in warnings if w.startswith("warning ")]
    repair = next(s for s in timeline.spans if s[0] == "repair")
    print(json.dumps({"in_order": numbers == list(range(5000)), "first": warnings.index("warning 0: " + "x" * 200),
                      "heard_while_repairing": any(stage == "build" and t < repair[3] for stage, t in heard)}))
except InputError as exc:
    print(f"InputError: {exc}")
import os
try:
    os.waitpid(child, os.WNOHANG)
    print("child not reaped")
except ChildProcessError:
    print("child reaped")
"""


def test_a_failing_advice_ends_the_child_and_writes_nothing(tmp_path):
    done = _python(ADVICE, str(DIRTY), str(tmp_path / "out"), "fail")
    assert done.stdout.splitlines() == ["InputError: plates: plate 3: the advice broke", "child reaped"], \
        (done.stdout, done.stderr[-3000:])
    assert not (tmp_path / "out").exists()


def test_advice_larger_than_a_pipe_reaches_the_child_while_it_reports_progress(tmp_path):
    """(grid_4x4: a repair long enough for its progress to come while it runs.)"""
    done = _python(ADVICE, str(ROOT / "fixtures" / "grid_4x4.json"), str(tmp_path / "out"), "many")
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and lines[-1] == "child reaped", (done.stdout, done.stderr[-3000:])
    # grid_4x4's check finds no warning; the repair's progress came while it ran (this
    # process was not left waiting for the child to take the warnings, after its repair)
    assert json.loads(lines[-2]) == {"in_order": True, "first": 0, "heard_while_repairing": True}
