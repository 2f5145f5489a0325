"""Interrupting a repair (SIGINT, SIGTERM): a clean exit, no traceback, no partial or
temporary file under the output folder."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import child_pids

from fixtures.generators import grid_structure

ROOT = Path(__file__).resolve().parents[1]
FINAL_NAMES = {"geometry.brep", "geometry.step", "manifest.json", "repair-report.json"}
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


@pytest.fixture(scope="module")
def big_input(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("signals") / "grid-12x12.json"
    path.write_text(json.dumps(grid_structure(12, 12)))
    return path


def _start(path: Path, out: Path) -> subprocess.Popen:
    # a shell running the tests in the background may ignore SIGINT, and children inherit that:
    # give the child the default disposition, as an interactive shell would
    return subprocess.Popen([sys.executable, "-m", "shipcad", "repair", str(path), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _check_folder(out: Path) -> list[str]:
    """Every file present carries a final name and is complete; nothing temporary is left."""
    names = sorted(p.name for p in out.iterdir()) if out.exists() else []
    for name in names:
        assert name in FINAL_NAMES, f"left behind: {name}"
        path = out / name
        if name.endswith(".json"):
            json.loads(path.read_text())
        elif name == "geometry.brep":
            from OCP.BRep import BRep_Builder
            from OCP.BRepTools import BRepTools
            from OCP.TopoDS import TopoDS_Shape

            shape = TopoDS_Shape()
            assert BRepTools.Read_s(shape, str(path), BRep_Builder()) and not shape.IsNull()
        elif name == "geometry.step":
            assert path.read_text(encoding="latin-1").rstrip().endswith("END-ISO-10303-21;")
    return names


def _interrupt(proc: subprocess.Popen, sig: int, timeout: float = 300) -> tuple[int, str, str]:
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:  # pragma: no cover - a hung process fails the test
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"the process did not stop within {timeout} s of the signal")
    return proc.returncode, out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_early_signal_stops_the_repair_cleanly(tmp_path, big_input, sig):
    out = tmp_path / "out"
    proc = _start(big_input, out)
    time.sleep(1.5)
    assert proc.poll() is None, "the repair ended before the signal"
    code, _, err = _interrupt(proc, sig)
    assert code != 0
    assert code == EXIT[sig], (code, err)
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1] in ("interrupted", "terminated"), err
    _check_folder(out)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_while_writing_leaves_only_complete_files(tmp_path, sig):
    """The signal arrives as soon as the first output (temporary or final) appears."""
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(grid_structure(3, 3)))
    out = tmp_path / "out"
    proc = _start(path, out)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if out.exists() and any(out.iterdir()):
            break
        time.sleep(0.002)
    if proc.poll() is not None:
        pytest.skip("the repair finished before the signal could be sent")
    code, _, err = _interrupt(proc, sig)
    if code == 0:  # the last file was renamed into place before the signal: a complete result
        assert _check_folder(out) == sorted(FINAL_NAMES)
        return
    assert code == EXIT[sig], (code, err)
    assert "Traceback" not in err, err
    _check_folder(out)


# --- while meshing: the mesher runs in a child process, so the CLI's handler still runs --------

@pytest.fixture(scope="module")
def repaired_grid(tmp_path_factory) -> Path:
    """A repaired 4 x 4 grid (635 faces): meshing takes several seconds."""
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp("grid-repaired")
    repair_file(ROOT / "fixtures" / "grid_4x4.json", folder, force=True)
    return folder


@pytest.mark.parametrize("command", ["mesh", "run"])
def test_sigterm_while_meshing_exits_143_and_leaves_nothing(tmp_path, repaired_grid, command):
    out = tmp_path / "out"
    source = repaired_grid if command == "mesh" else ROOT / "fixtures" / "grid_4x4.json"
    proc = subprocess.Popen([sys.executable, "-m", "shipcad", command, str(source), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    seen = []
    for line in proc.stderr:  # progress lines: wait until the 2D meshing runs in the child
        seen.append(line)
        if "mesh 2D" in line:
            break
    assert proc.poll() is None, "".join(seen)
    # the meshing process, found as soon as it says it meshes the faces: on the 4 x 4 grid
    # it has meshed, extracted and written its decks half a second later (its 2D: 0.24 s)
    mesher = child_pids(proc.pid)
    assert mesher, "the meshing runs in no child process"
    time.sleep(0.1)
    code, _, err = _interrupt(proc, signal.SIGTERM, timeout=60)
    assert code == 143, (code, err)
    assert err.strip().splitlines()[-1] == "terminated", err
    assert "Traceback" not in err, err
    assert not [p for p in mesher if Path(f"/proc/{p}").exists()], "the mesher outlived the command"
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert not [n for n in left if n.startswith(".") or n.endswith(".tmp")], left
    assert not [n for n in left if n.startswith("mesh")], left


def test_sigterm_while_writing_the_mesh_leaves_only_complete_files(tmp_path, repaired_grid):
    """Before, gmsh in the CLI's own process kept the handler from running: SIGTERM during the
    export killed it outright (-15) and left .mesh-*.tmp files."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "shipcad", "mesh", str(repaired_grid), "-o", str(out),
                             "--tau-min", "100"],  # the full-quad mesh too: more files to write
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:  # the first mesh file being written
        staging = list(out.glob(".shipcad-staging-*")) if out.exists() else []
        if any(any(s.iterdir()) for s in staging if s.is_dir()):
            break
        time.sleep(0.002)
    if proc.poll() is not None:
        pytest.skip("the mesh stage finished before the signal could be sent")
    code, _, err = _interrupt(proc, signal.SIGTERM, timeout=60)
    names = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert not [n for n in names if n.startswith(".") or n.endswith(".tmp")], names
    final = {f"{stem}.{ext}" for stem in ("mesh", "mesh-fullquad") for ext in ("msh", "vtu", "bdf", "inp")}
    assert set(names) <= final | {"report.json"}, names
    if code in (0, 3):  # the last file was in place before the signal: a complete result
        assert "report.json" in names
        return
    assert code == 143, (code, err)
    assert err.strip().splitlines()[-1] == "terminated", err
    assert "Traceback" not in err, err
