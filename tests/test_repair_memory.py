"""What the repair child holds while it writes its files (issue 10, memory): the STEP's
document is made first, manifest.json written from it, and with `release` the shape and
the manifest are let go before the STEP's transfer, the largest step; the writer lets
go of the document before it builds the file's text. The files are the same bytes
either way. The memory figures themselves are measured by bench/speed.py, not here."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from shipcad.errors import GeometryError

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
FILES = ("geometry.brep", "geometry.step", "manifest.json")


def _repaired(name: str):
    from shipcad.api import load, repair

    model, _ = load(FIXTURES / f"{name}.json")
    return repair(model)


@pytest.mark.parametrize("name", ["deck_panel", "grid_4x4"])
def test_released_before_the_transfer_and_the_same_bytes(name, tmp_path, monkeypatch):
    from shipcad import api, cad_export

    held = _repaired(name)
    kept = tmp_path / "kept"
    kept.mkdir()
    api.write_repair_files(held, kept)
    assert held.shape is not None and held.manifest is not None, "without release the caller keeps them"

    released = _repaired(name)
    seen = []
    real_write = cad_export.StepToWrite.write

    def spy(step, path):
        folder = Path(path).parent
        seen.append((released.shape is None, released.manifest is None, (folder / "manifest.json").exists()))
        faces = real_write(step, path)
        seen.append(step.doc is None)
        return faces

    monkeypatch.setattr(cad_export.StepToWrite, "write", spy)
    let_go = tmp_path / "released"
    let_go.mkdir()
    api.write_repair_files(released, let_go, release=True)
    # the shape and the manifest were gone, and manifest.json written, when the STEP was transferred;
    # the document was gone once the file was written
    assert seen == [(True, True, True), True]
    for file in FILES:
        assert (let_go / file).read_bytes() == (kept / file).read_bytes(), file
    assert (let_go / "repair-report.json").exists()


def test_a_step_document_is_written_once(tmp_path):
    from mesher import manifest as manifest_io
    from shipcad.cad_export import prepare_step, read_cad_file

    repaired = _repaired("deck_panel")
    step = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    faces = step.write(tmp_path / "a.step")
    assert faces.file == "a.step" and len(faces.faces) >= len(repaired.manifest.faces)
    assert step.doc is None
    with pytest.raises(GeometryError, match="b.step"):
        step.write(tmp_path / "b.step")
    assert not (tmp_path / "b.step").exists()
    shape, names = read_cad_file(tmp_path / "a.step")  # OCCT reads the file back, every face named
    assert sorted(names) == sorted(f.name for f in faces.faces)
    assert manifest_io.StepFaces(file="a.step", faces=faces.faces, left_inside=faces.left_inside) == faces


def test_the_write_steps_report_their_cpu_time_and_peak(tmp_path):
    from shipcad import api

    repaired = _repaired("deck_panel")
    api.write_repair_files(repaired, tmp_path, release=True)
    costs = repaired.report["resources"]
    for step in ("write.geometry.step", "write.manifest.json"):
        cost = costs[step]
        assert cost["seconds"] > 0 and 0 <= cost["cpu_seconds"], cost
        assert 0 < cost["rss_mb"] <= cost["peak_rss_mb"] and 0 < cost["stage_peak_rss_mb"] <= cost["peak_rss_mb"], cost
        assert cost["process"] == "shipcad"


def test_a_step_done_in_parts_adds_up_and_keeps_its_highest_peak():
    from shipcad.repair.stage_costs import StageCosts

    with StageCosts(prefix="write.") as costs:
        with costs.stage("x"):
            big = b"\x01" * (150 << 20)  # touched: resident
            time.sleep(0.05)
            del big
        first = dict(costs.costs["write.x"])
        with costs.stage("y"):
            time.sleep(0.02)
        with costs.stage("x"):
            time.sleep(0.05)
    x = costs.costs["write.x"]
    assert x["seconds"] >= first["seconds"] + 0.05
    assert x["cpu_seconds"] >= first["cpu_seconds"]
    assert x["stage_peak_rss_mb"] == first["stage_peak_rss_mb"] >= first["rss_mb"] + 100
    assert costs.costs["write.y"]["stage_peak_rss_mb"] < first["stage_peak_rss_mb"] - 100


HANDED_OVER = """
import sys
from pathlib import Path
from mesher import manifest as manifest_io
from shipcad import api
from shipcad.repair_process import repair_and_write

model, warnings = api.load(sys.argv[1])
folder = Path(sys.argv[2])
folder.mkdir()
done = repair_and_write(model, folder, warnings)
print(done.manifest == manifest_io.read(folder / "manifest.json"), done.manifest.step is not None,
      done.shape is None, "OCP" in sys.modules)
"""


def test_the_child_hands_over_the_manifest_that_manifest_json_holds(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", HANDED_OVER, str(FIXTURES / "grid_4x4.json"), str(tmp_path / "out")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.stdout.split() == ["True", "True", "True", "False"], (done.stdout, done.stderr[-2000:])
