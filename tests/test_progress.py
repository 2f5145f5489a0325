"""Progress (issue 13 item 3): on a terminal a bar per stage with its count and the time
left; plain lines when stderr is no terminal; nothing with -q; --json's stdout untouched;
and the mesh the same bytes whatever is shown. The terminal is a real pseudo-terminal."""
from __future__ import annotations

import fcntl
import io
import json
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from mesher.progress import EngineProgress, Step, send
from shipcad.progress import Bars, PlainLines, open_progress, plain_line

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "fixtures" / "deck_panel.json"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
MESH_FILES = ("mesh.msh", "mesh.vtu", "mesh.bdf", "mesh.inp")


def _shipcad_on_pty(args: list[str], stdout_file: Path, columns: int = 160) -> tuple[int, str]:
    """`shipcad ARGS` with stderr on a pseudo-terminal (stdout to a file); its exit code
    and everything the terminal received."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
    env = dict(os.environ, TERM="xterm-256color", COLUMNS=str(columns), LINES="50")
    env.pop("NO_COLOR", None)
    with open(stdout_file, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "shipcad", *args], stdin=subprocess.DEVNULL, stdout=out,
                                stderr=slave, cwd=ROOT, env=env)
    os.close(slave)
    received = bytearray()
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # EIO: the last holder of the terminal is gone
                    break
                if not data:
                    break
                received += data
            elif proc.poll() is not None:
                break
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return proc.wait(timeout=60), received.decode("utf-8", "replace")


def _shipcad(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shipcad", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def _lines(terminal: str) -> list[str]:
    return [line.strip() for line in re.split(r"[\r\n]", ANSI.sub("", terminal)) if line.strip()]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The deck panel run three ways: on a terminal with --json, with pipes, with -q."""
    base = tmp_path_factory.mktemp("progress")
    code, terminal = _shipcad_on_pty(["run", str(DECK), "-o", str(base / "tty"), "--json"], base / "tty.stdout")
    plain = _shipcad(["run", str(DECK), "-o", str(base / "plain")])
    quiet = _shipcad(["run", str(DECK), "-o", str(base / "quiet"), "-q"])
    return {"base": base, "tty": (code, terminal), "plain": plain, "quiet": quiet}


def _expected_counts(folder: Path) -> dict:
    report = json.loads((folder / "report.json").read_text())
    manifest = json.loads((folder / "manifest.json").read_text())
    return {"faces": len(manifest["faces"]), "groups": report["backend_stats"]["face_groups"],
            "plates": report["repair"]["counts"]["input"]["plates"]}


def test_a_terminal_shows_a_bar_per_stage_with_its_count(runs):
    code, terminal = runs["tty"]
    assert code == 0, terminal[-2000:]
    assert "Traceback" not in terminal
    n = _expected_counts(runs["base"] / "tty")
    lines = _lines(terminal)
    # the running stage's bar redrawn in place (back to the line's start, the line erased), in colour
    assert terminal.count("\r\x1b[2K") >= 10 and "\x1b[38;" in terminal
    bar = "\u2501"  # rich's bar character

    def row(stage: str, count: str) -> str:
        found = [line for line in lines if re.match(rf"(\S )?{re.escape(stage)} +{bar}", line) and count in line]
        assert found, f"no row '{stage} ... {count}' in:\n" + "\n".join(lines[-40:])
        return found[-1]

    assert f"{n['groups']}/{n['groups']} groups" in row("mesh 2D", f"{n['faces']}/{n['faces']} faces")
    row("build", f"{n['plates']}/{n['plates']} plates")
    from mesher.stage import SCORE_PARTS

    row("describe", "")
    row("score", f"{len(SCORE_PARTS)}/{len(SCORE_PARTS)} steps")
    row("export", f"{len(MESH_FILES)}/{len(MESH_FILES)} files")
    row("fuse", "shapes")
    row("write geometry", "4/4 files")
    assert any(line.startswith("repairing deck-panel") for line in lines), "the notes are shown above the bars"
    assert re.search(r"\d+:\d\d:\d\d", terminal), "the time each stage took"


def test_json_on_stdout_is_untouched_by_the_bars(runs):
    stdout = (runs["base"] / "tty.stdout").read_text()
    assert "\x1b" not in stdout
    assert json.loads(stdout) == json.loads((runs["base"] / "tty" / "report.json").read_text())


def test_without_a_terminal_progress_is_plain_lines(runs):
    plain = runs["plain"]
    assert plain.returncode == 0, plain.stderr
    assert "\x1b" not in plain.stderr and "\x1b" not in plain.stdout
    n = _expected_counts(runs["base"] / "plain")
    lines = [line.strip() for line in plain.stderr.splitlines()]
    assert f"mesh 2D 40% 0/{n['faces']} faces (0/{n['groups']} groups)" in lines
    assert any(re.fullmatch(rf"mesh 2D 90% {n['faces']}/{n['faces']} faces \({n['groups']}/{n['groups']} groups\), "
                            r"\d+\.\d s", line) for line in lines), lines
    assert any(re.fullmatch(r"export 4/4 files, \d+\.\d s", line) for line in lines), lines
    assert any(line.startswith("fuse: ") and line.endswith(" shapes") for line in lines), lines
    assert len(lines) < 40, "a log, not an animation"
    assert plain.stdout.splitlines()[0].startswith("deck-panel: ")


def test_quiet_shows_no_progress(runs):
    quiet = runs["quiet"]
    assert quiet.returncode == 0, quiet.stderr
    warnings = json.loads((runs["base"] / "quiet" / "repair-report.json").read_text())["warnings"]
    assert quiet.stderr == "".join(f"warning: {w}\n" for w in warnings[:10])
    # the results are printed as without -q (the first line holds the repair's time)
    assert quiet.stdout.splitlines()[1:] == runs["plain"].stdout.splitlines()[1:]


def test_what_is_shown_does_not_change_the_mesh(runs):
    for name in MESH_FILES:
        tty = (runs["base"] / "tty" / name).read_bytes()
        assert tty == (runs["base"] / "plain" / name).read_bytes() == (runs["base"] / "quiet" / name).read_bytes(), name


def test_score_shows_a_bar_on_a_terminal_and_no_line_elsewhere(runs):
    mesh = runs["base"] / "tty" / "mesh.msh"
    code, terminal = _shipcad_on_pty(["score", str(mesh)], runs["base"] / "score.stdout")
    assert code == 0, terminal
    assert any(re.match(r"(\S )?read and score +\u2501+ .*mesh\.msh$", line) for line in _lines(terminal)), terminal
    assert (runs["base"] / "score.stdout").read_text().startswith("file ")
    plain = _shipcad(["score", str(mesh)])
    assert plain.returncode == 0 and plain.stderr == ""


# --- the pieces ---------------------------------------------------------------------------

def test_plain_line_words_a_step_with_its_count_and_the_time_left():
    assert plain_line(Step("mesh 2D", fraction=0.4), 0.0) == "mesh 2D 40%"
    assert plain_line(Step("fuse", detail="16 shapes"), 3.0) == "fuse: 16 shapes"
    mid = Step("mesh 2D", done=48, total=96, unit="faces", detail="1/2 groups", fraction=0.65)
    assert plain_line(mid, 2.0) == "mesh 2D 65% 48/96 faces (1/2 groups), 2.0 s, 2 s left"
    assert plain_line(Step("export", done=4, total=4, unit="files"), 1.25) == "export 4/4 files, 1.2 s"


def test_plain_lines_print_a_counted_stage_where_it_starts_and_ends():
    out = io.StringIO()
    lines = PlainLines(out)
    lines("a note")
    for i in range(101):
        lines(Step("score", done=i, total=100, unit="steps"))
    lines(Step("export", done=0, total=2, unit="files"))
    lines(Step("mesher: load and check", logged=False))
    printed = out.getvalue().splitlines()
    assert printed[0] == "  a note"
    assert printed[1] == "  score 0/100 steps"
    assert re.fullmatch(r"  score 100/100 steps, \d\.\d s", printed[2])
    assert printed[3] == "  export 0/2 files" and len(printed) == 4


class _Terminal(io.StringIO):
    encoding = "utf-8"

    def isatty(self):
        return True


def test_bars_show_the_count_and_the_time_left(monkeypatch):
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.setenv("COLUMNS", "120")
    screen = _Terminal()
    with open_progress(screen) as progress:
        assert isinstance(progress, Bars)
        progress(Step("mesh 2D", done=0, total=4, unit="faces", detail="0/2 groups"))
        time.sleep(0.05)
        progress(Step("mesh 2D", done=1, total=4, unit="faces", detail="1/2 groups"))
        progress.bars.refresh()
        middle = ANSI.sub("", screen.getvalue())
    assert "1/4 faces  1/2 groups" in middle and re.search(r"\d+:\d\d left", middle), middle
    assert "4/4 faces" in ANSI.sub("", screen.getvalue()), "closing marks the last stage done"


def test_open_progress_picks_the_drawing_by_the_stream(monkeypatch):
    monkeypatch.setenv("TERM", "xterm")
    with open_progress(io.StringIO()) as progress:
        assert isinstance(progress, PlainLines)
    with open_progress(_Terminal(), quiet=True) as progress:
        assert progress is None
    monkeypatch.setenv("TERM", "dumb")
    with open_progress(_Terminal()) as progress:
        assert isinstance(progress, PlainLines)


def test_an_engine_callback_gets_a_step_whole_or_its_stage_and_fraction():
    pairs, steps = [], []
    step = Step("mesh 2D", done=3, total=9, unit="faces", fraction=0.5)
    send(lambda stage, fraction: pairs.append((stage, fraction)), step)
    send(EngineProgress(steps.append), step)
    send(None, step)
    assert pairs == [("mesh 2D", 0.5)] and steps == [step]
    EngineProgress(steps.append)("done", 1.0)  # the engine's closing word is no stage
    EngineProgress(steps.append)("import", 0.0)
    assert steps == [step, Step("import", fraction=0.0)]


@pytest.fixture(scope="module")
def repaired_deck(tmp_path_factory) -> Path:
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp("deck")
    repair_file(DECK, folder, force=True)
    return folder


def test_the_face_groups_counted_in_the_worker_reach_the_caller(repaired_deck):
    """The groups are meshed in processes forked from the meshing worker: their count
    crosses the worker's pipe whole, as it reaches a caller in the same process."""
    from mesher.run import mesh_folder

    seen = {}
    for isolated in (False, True):
        steps = []
        # one group at a time: with two, which finishes first is a race (the free group's
        # relocation made the two about as long)
        mesh_folder(repaired_deck, isolated=isolated, jobs=1, progress=EngineProgress(steps.append))
        seen[isolated] = [s for s in steps if s.stage == "mesh 2D"]
    assert seen[True] == seen[False]
    faces = len(json.loads((repaired_deck / "manifest.json").read_text())["faces"])
    counted = seen[True]
    assert counted[0].done == 0 and counted[-1].done == counted[-1].total == faces
    assert [s.done for s in counted] == sorted(s.done for s in counted)
    assert counted[-1].detail == f"{len(counted) - 1}/{len(counted) - 1} groups"
