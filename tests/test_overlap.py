"""Independent work overlapped (issue 10, small models fast): with more than one job the
meshing worker starts before the repair, the STEP and the manifest are written while it
meshes (by the repair child, `repair_process`), and it writes mesh.bdf and mesh.inp
while the command scores; report.json's `timeline` shows it. The files are the same bytes as one thing at a time (--jobs 1), and
a failure on either side still leaves no files and no process behind."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import child_pids
from shipcad import api
from shipcad.errors import GeometryError
from shipcad.meshing import MeshSettings, mesh_stage
from shipcad.outputs import OutputError

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "fixtures" / "deck_panel.json"
REFERENCE_G1 = ROOT.parent / "shared" / "reference" / "G1.json"
SAME_BYTES = ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.vtu", "mesh.bdf", "mesh.inp",
              "report.html")


def run(source: Path, out: Path, jobs: int) -> dict:
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(source), "-o", str(out), "-q", "--force",
                           "--jobs", str(jobs)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 3), done.stderr
    return json.loads((out / "report.json").read_text())


def digests(folder: Path) -> dict[str, str]:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in SAME_BYTES}


def spans(report: dict) -> dict[str, dict]:
    return {s["step"]: s for s in report["timeline"]}


@pytest.fixture(scope="module")
def deck_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("overlap")
    return {jobs: (base / f"jobs{jobs}", run(DECK, base / f"jobs{jobs}", jobs)) for jobs in (1, 2)}


def test_the_files_are_the_same_bytes_overlapped_or_not(deck_runs):
    (one, _), (two, _) = deck_runs[1], deck_runs[2]
    assert digests(one) == digests(two)
    assert json.loads((one / "report.json").read_text())["outputs"] == \
        json.loads((two / "report.json").read_text())["outputs"]


def test_the_timeline_shows_what_ran_beside_what(deck_runs):
    _, report = deck_runs[2]
    s = spans(report)
    # the worker started before the repair was done, and waited for its job meanwhile
    assert s["mesh.start"]["process"] == "mesher.worker"
    assert s["mesh.start"]["start_s"] < s["repair"]["end_s"] <= s["mesh.wait_for_job"]["end_s"] + 0.05
    # the repair and its files in a child, which handed the mesher its manifest once geometry.brep was
    # written and wrote the STEP meanwhile (that the mesh does not wait for the STEP: test_repair_process,
    # with a STEP slow enough to tell); the bdf, inp and msh by the mesher, while this process scored (and
    # wrote the vtu)
    assert s["repair"]["process"] == s["write.geometry.step"]["process"] == "shipcad.repair"
    assert s["write.geometry.brep"]["end_s"] <= s["mesh"]["start_s"]
    assert s["write.geometry.step"]["end_s"] < s["mesh"]["end_s"]
    assert s["export.mesh.bdf"]["process"] == s["export.mesh.inp"]["process"] == "mesher.worker"
    assert s["export.mesh.bdf"]["start_s"] < s["score"]["end_s"]
    assert s["export.mesh.msh"]["process"] == "mesher.worker"
    assert s["export.mesh.vtu"]["process"] == "shipcad"
    assert report["resources"]["export.mesh.bdf"]["process"] == "mesher.worker"
    # this process read the child's manifest only once the mesh was back (it holds no manifest
    # through the mesher's peak); the worker had it as the bytes the child sent
    assert s["read.manifest_received"]["process"] == "shipcad"
    assert s["read.manifest_received"]["start_s"] >= s["mesh"]["end_s"] - 0.005
    assert s["read.manifest_received"]["end_s"] <= s["score"]["start_s"] + 0.005
    # every face group is there, in the worker's children
    groups = [k for k in s if k.startswith("mesh.2d.group ")]
    assert len(groups) == report["backend_stats"]["face_groups"]
    assert {s[k]["process"] for k in groups} == {"mesher.group"}


def test_one_job_runs_one_thing_at_a_time(deck_runs):
    _, report = deck_runs[1]
    timeline = report["timeline"]
    s = spans(report)
    assert s["mesh.start"]["start_s"] >= s["write.repair-report.json"]["end_s"] - 0.005
    assert s["export.mesh.bdf"]["process"] == "shipcad"
    starts = [t["start_s"] for t in timeline]
    assert starts == sorted(starts)
    for t in timeline:
        assert t["end_s"] >= t["start_s"] >= 0 and t["cpu_s"] >= 0 and t["wall_s"] == pytest.approx(
            t["end_s"] - t["start_s"], abs=0.0015)


def test_a_file_the_worker_cannot_write_is_named_and_nothing_is_left(repaired, tmp_path):
    folder = repaired("deck_panel")
    out = tmp_path / "out"
    out.mkdir()
    (out / "mesh.bdf").mkdir()  # the worker's rename onto it fails
    (out / "mesh.bdf" / "keep").write_text("x")
    before = set(child_pids(os.getpid(), living_only=True))
    with pytest.raises(OutputError) as info:
        mesh_stage(folder, out, MeshSettings(jobs=2), check_folder=False)
    assert "mesh.bdf" in str(info.value)
    assert set(child_pids(os.getpid(), living_only=True)) <= before
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_a_failed_repair_stops_the_worker_started_for_it(tmp_path, monkeypatch):
    started = []
    from mesher import isolated

    real_start = isolated.start_worker

    def start(backend):
        worker = real_start(backend)
        started.append(worker)
        return worker

    def broken_repair(model, progress=None, timeline=None):
        raise GeometryError(f"{model.name}: repair stage: broken on purpose")

    monkeypatch.setattr(isolated, "start_worker", start)
    monkeypatch.setattr(api, "repair", broken_repair)
    out = tmp_path / "out"
    with pytest.raises(GeometryError):
        api.run_file(DECK, out, settings=MeshSettings(jobs=2))
    assert len(started) == 1 and started[0].process.poll() is not None
    assert not out.exists()


@pytest.mark.skipif(not REFERENCE_G1.exists(), reason="../shared/reference/G1.json is not there")
def test_g1_is_the_same_mesh_overlapped_or_not(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    r1, r2 = run(REFERENCE_G1, one, 1), run(REFERENCE_G1, two, 2)
    assert digests(one) == digests(two)
    assert r1["scores"]["quality"] == r2["scores"]["quality"]
    assert r1["scores"]["web_cross_sections"] == r2["scores"]["web_cross_sections"]
