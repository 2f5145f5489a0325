"""Interrupting a repair (SIGINT, SIGTERM): a clean exit, no traceback, no partial or
temporary file under the output folder."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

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
