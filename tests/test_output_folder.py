"""The output folder as a user meets it: arguments checked before any work, earlier
results kept until a new complete set replaces them, one command at a time, a full
disk named, and nothing left behind."""
from __future__ import annotations

import errno
import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fixtures.generators import grid_structure
from shipcad import api
from shipcad.cli import main
from shipcad.outputs import LOCK_NAME, STAGING_PREFIX, OutputError, OutputFolder

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "fixtures" / "deck_panel.json"


def shipcad(*args, **kw):
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, **kw)


def _start(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "shipcad", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _digest(folder: Path) -> dict[str, str]:
    """Every entry of the folder, hidden ones too, with the hash of its bytes."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory) -> Path:
    """A folder holding a complete `run` of the deck fixture (14 files, nothing hidden)."""
    out = tmp_path_factory.mktemp("earlier") / "out"
    result = shipcad("run", DECK, "-o", out, "-q", "--tau-min", "100")
    assert result.returncode == 3, result.stderr  # flagged: the full-quad set is written too
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 14 and not any(n.startswith(".") for n in names), names
    return out


@pytest.fixture(scope="module")
def grid_input(tmp_path_factory) -> Path:
    """A model whose repair takes a few seconds: time to interrupt it."""
    path = tmp_path_factory.mktemp("grid") / "grid-10x10.json"
    path.write_text(json.dumps(grid_structure(10, 10)))
    return path


def _copy_folder(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


# ------------------------------------------------------------------ arguments before work
@pytest.mark.parametrize("args, words", [
    (["--size", "0"], ["--size", "positive"]),
    (["--size", "nan"], ["--size", "not a finite number"]),
    (["--size", "-5"], ["--size", "positive"]),
    (["--tau-min", "101"], ["--tau-min", "between 0 and 100"]),
    (["--tau-min", "nan"], ["--tau-min"]),
    (["--max-elements", "0"], ["--max-elements"]),
    (["--backend", "nope"], ["--backend"]),
], ids=lambda v: " ".join(v) if isinstance(v, list) and v and v[0].startswith("--") else None)
def test_run_refuses_bad_arguments_before_writing_anything(tmp_path, args, words):
    out = tmp_path / "out"
    result = shipcad("run", DECK, "-o", out, *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for word in words:
        assert word in lines[0], lines
    assert not out.exists(), sorted(out.iterdir())


def test_refusals_come_before_the_repair(tmp_path, monkeypatch, earlier_run):
    def no_repair(*a, **k):
        raise AssertionError("the repair ran before the refusal")

    monkeypatch.setattr(api, "repair", no_repair)
    folder = _copy_folder(earlier_run, tmp_path / "held")
    assert main(["repair", str(DECK), "-o", str(folder), "-q"]) == 2     # earlier results, no --force
    assert main(["run", str(DECK), "-o", str(folder), "-q"]) == 2
    assert main(["run", str(DECK), "-o", str(tmp_path / "new"), "--size", "0.001", "-q"]) == 2
    assert not (tmp_path / "new").exists()
    assert _digest(folder) == _digest(earlier_run)


# ------------------------------------------------------------------ element budget
def test_an_absurd_size_is_refused_with_the_estimate(tmp_path):
    t0 = time.monotonic()
    result = shipcad("run", DECK, "-o", tmp_path / "out", "--size", "1e-6")
    assert result.returncode == 2, result.stderr
    assert time.monotonic() - t0 < 60
    line = result.stderr.strip()
    assert "elements" in line and "--max-elements" in line and "\n" not in line, line
    estimate = int(line.split("about ")[1].split(" elements")[0].replace(",", ""))
    assert estimate > 10**12
    assert not (tmp_path / "out").exists()


def test_a_tiny_target_size_in_the_dictionary_fails_validation(tmp_path):
    doc = json.loads(DECK.read_text())
    doc["mesh"]["target_size"] = 0.001
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(doc))
    result = shipcad("validate", path)
    assert result.returncode == 2
    assert "target_size 0.001" in result.stderr and "elements" in result.stderr


def test_the_mesh_stage_checks_the_budget_from_the_manifest(tmp_path):
    rep = tmp_path / "rep"
    assert main(["repair", str(DECK), "-o", str(rep), "-q"]) == 0
    # a normal size under a small limit: refused, with the estimate from the manifest's faces
    assert main(["mesh", str(rep), "-o", str(tmp_path / "m"), "--max-elements", "500", "-q"]) == 2
    assert not (tmp_path / "m").exists()
    assert main(["mesh", str(rep), "-o", str(tmp_path / "m"), "--max-elements", "100000", "-q"]) in (0, 3)


# ------------------------------------------------------------------ --force and interruptions
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_force_run_keeps_the_earlier_results(tmp_path, earlier_run, grid_input, sig):
    folder = _copy_folder(earlier_run, tmp_path / "out")
    before = _digest(folder)
    proc = _start("run", grid_input, "-o", folder, "--force")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(p.name.startswith(STAGING_PREFIX) for p in folder.iterdir()):
        time.sleep(0.01)
    time.sleep(0.5)  # well inside the repair
    assert proc.poll() is None, "the run ended before the signal"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig], err
    assert _digest(folder) == before  # all 14 earlier files, byte for byte; nothing added


def test_a_force_run_replaces_the_whole_set(tmp_path, earlier_run):
    folder = _copy_folder(earlier_run, tmp_path / "out")
    (folder / "notes.txt").write_text("the user's own file")
    result = shipcad("run", DECK, "-o", folder, "--force", "-q")  # not flagged this time
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in folder.iterdir())
    assert "mesh-fullquad.msh" not in names, "a stale full-quad mesh from the earlier run was kept"
    assert "notes.txt" in names and (folder / "notes.txt").read_text() == "the user's own file"
    assert not any(n.startswith(".") for n in names), names


def test_a_new_repair_makes_an_earlier_mesh_stale(tmp_path, earlier_run):
    folder = _copy_folder(earlier_run, tmp_path / "out")
    assert main(["repair", str(DECK), "-o", str(folder), "-q"]) == 2  # it holds a mesh: refused
    assert main(["repair", str(DECK), "-o", str(folder), "--force", "-q"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == sorted(api.REPAIR_OUTPUTS)


def test_leftovers_of_a_killed_run_are_removed(tmp_path, earlier_run):
    folder = _copy_folder(earlier_run, tmp_path / "out")
    (folder / ".mesh-fullquad.bdf.x1y2z3.tmp").write_text("half a deck")
    (folder / f"{STAGING_PREFIX}dead").mkdir()
    (folder / f"{STAGING_PREFIX}dead" / "mesh.msh").write_text("half a mesh")
    result = shipcad("run", DECK, "-o", folder, "--force", "-q")
    assert result.returncode == 0, result.stderr
    assert not any(p.name.startswith(".") for p in folder.iterdir()), sorted(folder.iterdir())


def test_sigkill_leaves_no_final_name_half_written(tmp_path, grid_input):
    out = tmp_path / "out"
    proc = _start("run", grid_input, "-o", out)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out.exists() and any(out.iterdir())):
        time.sleep(0.01)
    time.sleep(1.0)
    proc.kill()
    proc.communicate()
    visible = [p.name for p in out.iterdir() if not p.name.startswith(".")]
    assert visible == [], visible  # the staging folder holds the partial files, never `out` itself


# ------------------------------------------------------------------ one command at a time
def test_a_second_command_on_a_busy_folder_is_refused(tmp_path, grid_input):
    out = tmp_path / "out"
    first = _start("run", grid_input, "-o", out)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / LOCK_NAME).exists():
        time.sleep(0.01)
    assert first.poll() is None
    second = shipcad("run", DECK, "-o", out, "--force")
    assert second.returncode == 2, second.stderr
    assert "another shipcad command" in second.stderr and f"pid {first.pid}" in second.stderr
    _, err = first.communicate(timeout=600)
    assert first.returncode in (0, 3), err
    report = json.loads((out / "report.json").read_text())
    assert report["model"] == json.loads(grid_input.read_text())["name"]  # the first run's files, whole
    assert not (out / LOCK_NAME).exists()


def test_the_lock_is_released_when_a_command_fails(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(RuntimeError):
        with OutputFolder(folder, ("a.txt",)) as staging:
            (staging.path / "a.txt").write_text("x")
            raise RuntimeError("boom")
    assert list(folder.iterdir()) == []
    with OutputFolder(folder, ("a.txt",)) as staging:  # free again
        (staging.path / "a.txt").write_text("y")
    assert (folder / "a.txt").read_text() == "y"


# ------------------------------------------------------------------ disk full
def test_a_full_disk_names_the_file_and_keeps_the_earlier_set(tmp_path, monkeypatch, earlier_run):
    from mesher import export

    def full_disk(mesh, path, **kw):
        Path(path).with_name(f".{Path(path).name}.abc.tmp").write_text("partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    from shipcad.meshing import MeshSettings

    monkeypatch.setitem(export.WRITERS, "bdf", full_disk)
    folder = _copy_folder(earlier_run, tmp_path / "out")
    before = _digest(folder)
    with pytest.raises(OutputError) as info:  # --jobs 1: this process writes every file (with more, the mesher
        api.run_file(DECK, folder, settings=MeshSettings(jobs=1), force=True)  # writes bdf: test_overlap.py)
    assert "mesh.bdf" in str(info.value) and "No space left" in str(info.value)
    assert _digest(folder) == before
    fresh = tmp_path / "fresh"
    assert main(["run", str(DECK), "-o", str(fresh), "-q", "--jobs", "1"]) == 1
    assert not fresh.exists()


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    yield mount
    subprocess.run(["umount", str(mount)], capture_output=True)


def test_a_really_full_disk(small_disk):
    out = small_disk / "out"
    result = shipcad("run", DECK, "-o", out)
    assert result.returncode == 1, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: output ") and "cannot write" in line and "No space left" in line, line
    assert any(name in line for name in ("geometry.", "manifest.json", "mesh.", "report.json")), line
    assert "Traceback" not in result.stderr
    assert not out.exists()
    assert list(small_disk.iterdir()) == []


# ------------------------------------------------------------------ convert
def test_convert_writes_yaml_for_yaml_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "deck.yaml"
    assert main(["convert", str(DECK), "-o", str(out), "-q"]) == 0
    data = yaml.safe_load(out.read_text())
    assert data["format"] == "shipcad" and len(data["plates"]) == 9
    assert not out.read_text().lstrip().startswith("{")
    again = api.load(out)[0]
    assert len(again.plates) == 9
    assert main(["convert", str(DECK), "-o", str(out), "-q"]) == 2  # exists: needs --force
    assert main(["convert", str(DECK), "-o", str(out), "--force", "-q"]) == 0
    assert main(["convert", str(out), "-o", str(out), "--force", "-q"]) == 2  # never its own input
    assert yaml.safe_load(out.read_text()) == data


def test_convert_json_prints_json(tmp_path, capsys):
    assert main(["convert", str(DECK), "-o", str(tmp_path / "d.json"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["format"] == "json" and printed["plates"] == 9


def test_usage_errors_are_one_line(tmp_path):
    result = shipcad("run", DECK)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "-o/--output" in result.stderr, result.stderr


def test_the_meshing_watchdog_is_set_from_the_command_line(tmp_path):
    out = tmp_path / "out"
    result = shipcad("run", DECK, "-o", out, "--mesh-timeout", "0.05")
    assert result.returncode == 1, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ") and "exceeded 0.05 s" in line, line
    assert not out.exists()
    assert shipcad("run", DECK, "-o", out, "--memory-limit", "0").returncode == 2
