"""The end of a run: report.html written while the meshing process still writes its mesh
files, and mesh.vtu in a thread beside both (`mesher.stage.write_stage`)."""
from __future__ import annotations

import errno
import json
import threading
from pathlib import Path

import pytest

from shipcad import api
from shipcad.outputs import OutputError
from shipcad.meshing import MeshSettings

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "fixtures" / "deck_panel.json"


def _spans(folder: Path) -> dict[str, dict]:
    return {s["step"]: s for s in json.loads((folder / "report.json").read_text())["timeline"]}


@pytest.mark.parametrize("jobs", [1, 2])
def test_mesh_vtu_is_written_while_the_report_page_is(tmp_path, monkeypatch, jobs):
    """The vtu writer waits until report.html has begun: written one after the other, as
    before, it would wait in vain (and the page would never begin)."""
    from mesher import export
    from mesher import stage

    page_begun = threading.Event()
    real_vtu, real_page = export.WRITERS["vtu"], stage.write_report_html

    def vtu_once_the_page_has_begun(mesh, path, **options):
        assert page_begun.wait(60), "report.html was not begun while mesh.vtu was written"
        real_vtu(mesh, path, **options)

    def page(*args, **kwargs):
        page_begun.set()
        real_page(*args, **kwargs)

    monkeypatch.setitem(export.WRITERS, "vtu", vtu_once_the_page_has_begun)
    monkeypatch.setattr(stage, "write_report_html", page)
    out = tmp_path / "out"
    api.run_file(DECK, out, settings=MeshSettings(jobs=jobs), force=True)
    import meshio

    read = meshio.read(out / "mesh.vtu")
    report = json.loads((out / "report.json").read_text())
    assert len(read.points) == report["counts"]["nodes"]
    assert (out / "report.html").stat().st_size > 0
    spans = _spans(out)
    vtu, page_span = spans["export.mesh.vtu"], spans["write.report.html"]
    assert vtu["start_s"] <= page_span["start_s"] <= vtu["end_s"]  # the two overlap
    assert report["resources"]["export.mesh.vtu"]["seconds"] > 0
    assert "mesh.vtu" in report["outputs"]
    assert report["timings_s"]["export"] >= vtu["wall_s"] - 0.01


def test_the_page_is_written_before_the_wait_for_the_meshing_process_files(tmp_path, monkeypatch):
    """report.html is written while the meshing process still writes mesh.bdf, .inp and
    .msh: the wait for them comes after it (30 x 30 grid: the page's 1.9 s beside the
    worker's last 2 s)."""
    from mesher import stage
    from mesher.isolated import Worker

    order: list[str] = []
    real_page, real_exported = stage.write_report_html, Worker.exported

    def page(*args, **kwargs):
        order.append("page")
        real_page(*args, **kwargs)

    def exported(self, file):
        order.append("wait")
        return real_exported(self, file)

    monkeypatch.setattr(stage, "write_report_html", page)
    monkeypatch.setattr(Worker, "exported", exported)
    out = tmp_path / "out"
    api.run_file(DECK, out, settings=MeshSettings(jobs=2), force=True)
    assert order == ["page", "wait"]
    report = json.loads((out / "report.json").read_text())
    assert {"export.mesh.bdf", "export.mesh.inp", "export.mesh.msh"} <= set(report["resources"])  # the worker's costs
    assert report["outputs"][:4] == ["mesh.msh", "mesh.vtu", "mesh.bdf", "mesh.inp"]
    assert all((out / name).is_file() for name in report["outputs"])


def test_a_meshing_process_file_that_fails_takes_the_page_back(tmp_path, monkeypatch):
    from mesher import export
    from mesher.isolated import Worker
    from mesher.stage import REPORT_HTML, REPORT_NAME, run_stage, write_stage

    folder = tmp_path / "repaired"
    api.repair_file(DECK, folder, force=True)
    monkeypatch.setattr(Worker, "exported",
                        lambda self, file: {"costs": {}, "spans": [], "error": ("mesh.inp", "inp", "disk on fire")})
    from mesher.isolated import start_worker

    out = tmp_path / "out"
    out.mkdir()
    worker = start_worker("gmsh-pp")
    try:
        result = run_stage(folder, worker=worker, export_to=out)
        assert result.written_by_worker
        with pytest.raises(export.WriteError) as info:
            write_stage(result, out)
    finally:
        worker.close()
    assert "mesh.inp" in str(info.value) and "disk on fire" in str(info.value)
    assert not (out / REPORT_HTML).exists() and not (out / REPORT_NAME).exists()


def test_a_vtu_that_cannot_be_written_fails_the_run_and_names_it(tmp_path, monkeypatch):
    from mesher import export

    def full_disk(mesh, path, **options):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setitem(export.WRITERS, "vtu", full_disk)
    out = tmp_path / "out"
    with pytest.raises(OutputError) as info:
        api.run_file(DECK, out, settings=MeshSettings(jobs=2), force=True)
    assert "mesh.vtu" in str(info.value) and "No space left" in str(info.value)
    assert not out.exists()  # nothing of the run left: not its report page either


def test_the_page_is_taken_back_when_the_vtu_fails_after_it(tmp_path, monkeypatch):
    """`write_stage` without a staging folder: the page written meanwhile goes, as it
    would never have been written without the thread."""
    from mesher import export
    from mesher.stage import REPORT_HTML, REPORT_NAME, run_stage, write_stage

    def failing(mesh, path, **options):
        raise OSError(errno.EIO, "Input/output error")

    folder = tmp_path / "repaired"
    api.repair_file(DECK, folder, force=True)
    result = run_stage(folder)
    monkeypatch.setitem(export.WRITERS, "vtu", failing)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(export.WriteError):
        write_stage(result, out)
    assert not (out / REPORT_HTML).exists() and not (out / REPORT_NAME).exists()
    assert (out / "mesh.msh").is_file()  # what was written before it stays, as before
