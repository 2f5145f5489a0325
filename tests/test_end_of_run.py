"""The end of a run: mesh.vtu written beside report.html (`mesher.stage.VTU_BESIDE`), and
the command's process ending without taking its heap down (`shipcad.exits.end_process`)."""
from __future__ import annotations

import errno
import json
import subprocess
import sys
import textwrap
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


ENDING = textwrap.dedent("""
    import atexit, sys, threading, time
    from pathlib import Path
    from shipcad.exits import end_process
    out, how = Path(sys.argv[1]), sys.argv[2]

    class TornDown:
        def __del__(self):
            (out / "torn down").write_text("x")

    kept = TornDown()
    atexit.register(lambda: (out / "atexit").write_text("x"))
    if how == "thread":
        def late():
            time.sleep(0.3)
            (out / "thread").write_text("x")
        threading.Thread(target=late).start()
    sys.stdout.write("still in the buffer")
    sys.stderr.write("on stderr")
    if how == "sys.exit":
        sys.exit(3)
    end_process(3)
""")


def _ending(tmp_path: Path, how: str) -> tuple[subprocess.CompletedProcess, set[str]]:
    out = tmp_path / how
    out.mkdir()
    done = subprocess.run([sys.executable, "-c", ENDING, str(out), how], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)
    return done, {p.name for p in out.iterdir()}


def test_the_process_ends_with_its_code_output_and_exit_functions_but_no_tear_down(tmp_path):
    done, left = _ending(tmp_path, "end_process")
    assert done.returncode == 3
    assert done.stdout == "still in the buffer" and done.stderr == "on stderr"
    assert left == {"atexit"}  # the heap was not taken down object by object
    normal, left = _ending(tmp_path, "sys.exit")  # the same script's ordinary way out does
    assert normal.returncode == 3 and left == {"atexit", "torn down"}


def test_a_thread_still_at_work_is_waited_for(tmp_path):
    done, left = _ending(tmp_path, "thread")
    assert done.returncode == 3 and done.stdout == "still in the buffer"
    assert {"thread", "atexit"} <= left


def test_the_console_script_and_module_end_through_end_process():
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["shipcad"] == "shipcad.cli:command"
    assert "command()" in (ROOT / "shipcad" / "__main__.py").read_text()
    done = subprocess.run([sys.executable, "-m", "shipcad", "validate", str(DECK)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip()  # what it printed got out before the process ended
