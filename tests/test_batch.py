"""`shipcad batch`: every model in its own process; a bad, crashing or hanging model
does not stop the others."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import unicodedata
from pathlib import Path

import pytest

from conftest import FIXTURES, ROOT
from fixtures.generators import grid_structure
from shipcad.batch import (MAX_NAME_BYTES, SUMMARY_NAME, ModelResult, batch_exit_code, expand_inputs, output_names,
                           summary_table)

HOOKS = ("SHIPCAD_TEST_CRASH", "SHIPCAD_TEST_HANG", "SHIPCAD_TEST_STUBBORN", "SHIPCAD_TEST_GRACE")
LONG_GRACE = 60.0  # on a slow machine `run` may need more than the 5 s default to stop


@pytest.fixture(scope="module")
def batch_run(tmp_path_factory):
    inputs = tmp_path_factory.mktemp("inputs")
    deck = inputs / "deck_panel.json"
    shutil.copy(FIXTURES / "deck_panel.json", deck)
    bad = inputs / "bad.json"
    doc = json.loads(deck.read_text())
    doc["plates"][0]["corners"] = [1, 2, 3, 9999]
    bad.write_text(json.dumps(doc))
    crash = inputs / "crashes.json"
    shutil.copy(deck, crash)
    hang = inputs / "hangs.json"
    shutil.copy(deck, hang)
    out = tmp_path_factory.mktemp("batch") / "results"
    env = dict(os.environ, SHIPCAD_TEST_CRASH="crashes", SHIPCAD_TEST_HANG="hangs")
    t = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "shipcad", "batch", deck, bad, crash, hang, "-o", out,
                             "--jobs", "2", "--timeout", "20", "-q"],
                            capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    return result, out, time.monotonic() - t


def test_batch_goes_on_past_bad_crashing_and_hanging_models(batch_run):
    result, out, _ = batch_run
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    summary = json.loads((out / "batch-summary.json").read_text())
    status = {m["model"]: m["status"] for m in summary["models"]}
    assert status["deck_panel"] in ("ok", "flagged")
    assert status == {"deck_panel": status["deck_panel"], "bad": "bad-input", "crashes": "crashed",
                      "hangs": "timeout"}
    assert summary["all_ok"] is False
    assert sum(summary["counts"].values()) == 4


def test_batch_summary_carries_scores_and_messages(batch_run):
    result, out, _ = batch_run
    models = {m["model"]: m for m in json.loads((out / "batch-summary.json").read_text())["models"]}
    deck = models["deck_panel"]
    assert deck["n_elements"] > 0 and 0 < deck["tau"] <= 100 and deck["eta_bar"] > 0
    assert (out / "deck_panel" / "report.json").exists() and (out / "deck_panel" / "mesh.msh").exists()
    assert "plate 1: corner point 9999 does not exist" in models["bad"]["message"]
    assert models["bad"]["exit_code"] == 2
    assert "SIGABRT" in models["crashes"]["message"]
    assert models["hangs"]["time_s"] >= 20 and models["hangs"]["exit_code"] is None
    # the table on stdout: a header and one row per model with its status
    lines = result.stdout.splitlines()
    assert lines[0].split()[:4] == ["model", "status", "time", "s"]
    for name, m in models.items():
        row = next(line for line in lines if line.startswith(name + " "))
        assert m["status"] in row.split()
    deck_row = next(line for line in lines if line.startswith("deck_panel "))
    assert str(deck["n_elements"]) in deck_row


def test_the_hanging_model_is_killed_at_its_timeout(batch_run):
    _, out, elapsed = batch_run
    assert elapsed < 300  # the hang cost its 20 s, not forever
    _no_worker_left(str(out))  # (this run's own folder: other test sessions may run batches too)


@pytest.fixture
def no_hooks(monkeypatch):
    for name in HOOKS:
        monkeypatch.delenv(name, raising=False)


def test_all_good_exits_0(tmp_path, no_hooks):
    deck = tmp_path / "deck_panel.json"
    shutil.copy(FIXTURES / "deck_panel.json", deck)
    from shipcad.cli import main

    out = tmp_path / "results"
    assert main(["batch", str(deck), "-o", str(out), "-q", "--jobs", "1"]) == 0
    summary = json.loads((out / "batch-summary.json").read_text())
    assert summary["all_ok"] and summary["models"][0]["status"] == "ok"
    assert summary["exit_code"] == 0 and summary["stopped_by"] is None


def test_bad_batch_options(tmp_path, capsys):
    from shipcad.cli import main

    assert main(["batch", str(FIXTURES / "deck_panel.json"), "-o", str(tmp_path / "o"), "--jobs", "0"]) == 2
    assert "--jobs 0" in capsys.readouterr().err
    assert main(["batch", str(FIXTURES / "deck_panel.json"), "-o", str(tmp_path / "o"), "--timeout", "-1"]) == 2
    assert "--timeout" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["batch", str(empty), "-o", str(tmp_path / "o")]) == 2
    assert "holds no .json" in capsys.readouterr().err


def test_folder_inputs_and_unique_names(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        (tmp_path / d / "m.json").write_text("{}")
    (tmp_path / "a" / "notes.txt").write_text("")
    paths = expand_inputs([tmp_path / "a", tmp_path / "b"])
    assert [p.name for p in paths] == ["m.json", "m.json"]
    assert output_names(paths) == [("m", ""),
                                   ("m-2", "an earlier model of the batch has the folder 'm' (ignoring case)")]
    table = summary_table([ModelResult("m", "m.json", "o/m", status="timeout", time_s=20.0, message="killed")])
    assert "timeout" in table and "m: timeout: killed" in table


# --------------------------------------------------------------------------- folder names
def _bad_model(path: Path) -> Path:
    """A deck panel whose first plate names a missing corner: its worker exits 2 at once."""
    doc = json.loads((FIXTURES / "deck_panel.json").read_text())
    doc["plates"][0]["corners"] = [1, 2, 3, 9999]
    path.write_text(json.dumps(doc))
    return path


HOSTILE_STEMS = ["..", ".", "a\\..\\b", "-rf", ".hidden", "Deck", "deck", "DECK", "Stra\u00dfe", "STRASSE",
                 "L\u00e4ngstr\u00e4ger", "e\u0301", "x" * 300, "\u00e4" * 200, "tab\there", "bell\x07",
                 "\u202eevil", "\udcff\udcfe", "con", "batch-summary.json", "a b", "trailing.", "m", "m-2", "m"]


def test_folder_names_are_safe_unique_and_deterministic():
    paths = [Path("in") / f"{stem}.json" for stem in HOSTILE_STEMS]
    names = output_names(paths)
    assert output_names(paths) == names  # decided by the input list alone
    folders = [name for name, _ in names]
    assert len({f.casefold() for f in folders}) == len(folders)  # unique, ignoring case
    assert SUMMARY_NAME.casefold() not in {f.casefold() for f in folders}
    for folder in folders:
        assert folder not in ("", ".", "..") and folder[0] not in ".-" and not folder.endswith(".")
        assert "/" not in folder and "\\" not in folder and " " not in folder
        assert all(unicodedata.category(ch)[0] in "LNM" or ch in "-_." for ch in folder), folder
        assert len(folder.encode("utf-8")) <= MAX_NAME_BYTES
        assert Path("out", folder).parent == Path("out")
    by_stem = dict(zip(HOSTILE_STEMS, names))
    assert by_stem["Deck"] == ("Deck", "") and by_stem["L\u00e4ngstr\u00e4ger"] == ("L\u00e4ngstr\u00e4ger", "")
    assert by_stem["deck"][0] == "deck-2" and by_stem["DECK"][0] == "DECK-3"
    assert by_stem["STRASSE"][0] == "STRASSE-2"  # "Straße" casefolds to "strasse"
    assert "not a safe folder name" in by_stem[".."][1] and "'..'" in by_stem[".."][1]
    assert by_stem["con"][0] != "con"
    # long names keep their beginning and get a digest of the whole stem
    assert by_stem["x" * 300][0].startswith("x" * 50) and by_stem["x" * 300][0] != by_stem["\u00e4" * 200][0]
    long_names = output_names([Path("x" * 300 + "1.json"), Path("x" * 300 + "2.json")])
    assert long_names[0][0] != long_names[1][0]
    assert all(note.endswith("is too long for a safe folder name") for _, note in long_names)  # no "-2" clash


def test_inputs_named_dot_dot_stay_inside_the_output_folder(tmp_path, no_hooks):
    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "...json")  # stem ".."
    # (more names in test_folder_names_are_safe_unique_and_deterministic; here: one worker each)
    hostile = ["..json", "-rf.json", "Deck.json", "deck.json", "L\u00e4ngs.json", os.fsdecode(b"\xff\xfe.json")]
    for name in hostile:
        _bad_model(inputs / name)
    work = tmp_path / "work"
    out = work / "out"
    out.mkdir(parents=True)
    (work / "report.json").write_text("the user's own report\n")
    (out / "report.json").write_text("another of the user's files\n")
    result = subprocess.run([sys.executable, "-m", "shipcad", "batch", *sorted(inputs.iterdir()), "-o", out,
                             "-q", "--jobs", "2"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert result.returncode == 2, result.stderr  # the bad inputs; the deck panel is ok
    assert (work / "report.json").read_text() == "the user's own report\n"
    assert (out / "report.json").read_text() == "another of the user's files\n"
    assert sorted(p.name for p in work.iterdir()) == ["out", "report.json"]
    models = json.loads((out / SUMMARY_NAME).read_text())["models"]
    by_input = {Path(m["input"]).name: m for m in models}
    by_input[os.fsdecode(b"\xff\xfe.json")] = by_input.pop("\\xff\\xfe.json")  # as UTF-8 text in the JSON
    deck = by_input["...json"]
    assert deck["status"] == "ok" and deck["model"] == "model" and "'..'" in deck["folder_note"]
    assert Path(deck["output"]) == out / "model" and (out / "model" / "report.json").exists()
    for name in hostile:  # each worker read its own file (not an option, not another model's)
        m = by_input[name]
        assert m["status"] == "bad-input", m
        assert "plate 1: corner point 9999 does not exist" in m["message"]
        assert Path(m["output"]).parent == out
    assert {by_input["Deck.json"]["model"].casefold(), by_input["deck.json"]["model"].casefold()} == \
        {"deck", "deck-2"}
    assert by_input["L\u00e4ngs.json"]["model"] == "L\u00e4ngs"
    assert "...json -> model/: the stem '..' is not a safe folder name" in result.stdout


# --------------------------------------------------------------------------- exit codes and arguments
@pytest.mark.parametrize("statuses, code", [
    (["ok", "ok"], 0), (["ok", "flagged"], 3), (["flagged", "bad-input"], 2), (["bad-input", "timeout"], 4),
    (["timeout", "crashed", "ok"], 1), (["failed", "flagged"], 1), (["interrupted", "ok"], 1), ([], 0)])
def test_the_batch_exits_with_its_most_severe_model(statuses, code):
    assert batch_exit_code([ModelResult(f"m{i}", "i", "o", status=s) for i, s in enumerate(statuses)]) == code


def test_flagged_bad_input_and_timeout_give_the_codes_of_run(tmp_path):
    deck = tmp_path / "deck_panel.json"
    shutil.copy(FIXTURES / "deck_panel.json", deck)
    bad = _bad_model(tmp_path / "bad.json")
    stubborn = shutil.copy(FIXTURES / "deck_panel.json", tmp_path / "stubborn.json")
    env = {k: v for k, v in os.environ.items() if k not in HOOKS}

    def batch(*args, hang_hook=False):
        run_env = dict(env, SHIPCAD_TEST_STUBBORN="stubborn", SHIPCAD_TEST_GRACE="1") if hang_hook else env
        return subprocess.run([sys.executable, "-m", "shipcad", "batch", *args, "-q", "--jobs", "2"],
                              capture_output=True, text=True, cwd=ROOT, env=run_env, timeout=600)

    # tau 98.5 on the deck panel: flagged under --tau-min 99.9, as `shipcad run` exits 3
    flagged = batch(deck, "-o", tmp_path / "flagged", "--tau-min", "99.9")
    assert flagged.returncode == 3, flagged.stderr
    assert json.loads((tmp_path / "flagged" / SUMMARY_NAME).read_text())["models"][0]["status"] == "flagged"
    bad_run = batch(bad, "-o", tmp_path / "bad")
    assert bad_run.returncode == 2, bad_run.stderr
    # a model at its timeout ignores the SIGTERM: SIGKILLed after the grace, its litter removed
    timed = batch(stubborn, "-o", tmp_path / "timed", "--timeout", "1", hang_hook=True)
    assert timed.returncode == 4, timed.stderr
    summary = json.loads((tmp_path / "timed" / SUMMARY_NAME).read_text())
    assert [m["status"] for m in summary["models"]] == ["timeout"] and summary["exit_code"] == 4
    assert "SIGKILL" in summary["models"][0]["message"] and "removed 3 temporary" in summary["models"][0]["message"]
    assert _leftovers(tmp_path / "timed") == []
    assert "Traceback" not in flagged.stderr + bad_run.stderr + timed.stderr


@pytest.mark.parametrize("args, words", [
    (["--jobs", "0"], "--jobs 0"), (["--timeout", "nan"], "--timeout nan"), (["--timeout", "inf"], "--timeout inf"),
    (["--timeout", "-1"], "--timeout -1"), (["--size", "0"], "--size 0"), (["--size", "nan"], "--size nan"),
    (["--tau-min", "101"], "--tau-min 101"), (["--tau-min", "nan"], "--tau-min nan"),
    (["--tolerance", "-1"], "--tolerance -1"), (["--backend", "nope"], "--backend nope"),
    (["MISSING"], "does not exist"), (["/dev/null"], "is not a file or folder"),
])
def test_every_batch_argument_is_checked_before_any_worker(tmp_path, capsys, args, words):
    from shipcad.cli import main

    out = tmp_path / "out"
    extra = [str(tmp_path / "missing.json")] if args == ["MISSING"] else args
    argv = ["batch", str(FIXTURES / "deck_panel.json"), *extra, "-o", str(out), "-q"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0], err
    assert not out.exists()  # no worker ran, nothing was written


def test_an_output_that_is_a_file_is_refused(tmp_path, capsys):
    from shipcad.cli import main

    out = tmp_path / "out"
    out.write_text("a file of the user's")
    assert main(["batch", str(FIXTURES / "deck_panel.json"), "-o", str(out), "-q"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert out.read_text() == "a file of the user's"


def test_an_earlier_summary_is_refused_unless_force(tmp_path, capsys, no_hooks):
    from shipcad.cli import main

    bad = _bad_model(tmp_path / "bad.json")
    out = tmp_path / "out"
    out.mkdir()
    (out / SUMMARY_NAME).write_text('{"earlier": true}\n')
    assert main(["batch", str(bad), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"already holds {SUMMARY_NAME}" in err and "--force" in err
    assert (out / SUMMARY_NAME).read_text() == '{"earlier": true}\n'
    assert sorted(p.name for p in out.iterdir()) == [SUMMARY_NAME]
    assert main(["batch", str(bad), "-o", str(out), "-q", "--force"]) == 2  # the model's own bad input
    summary = json.loads((out / SUMMARY_NAME).read_text())
    assert summary["models"][0]["status"] == "bad-input"
    # written in place with its page, no temporary left
    assert sorted(p.name for p in out.iterdir()) == ["batch-report.html", SUMMARY_NAME]


# --------------------------------------------------------------------------- SIGTERM and SIGINT
@pytest.fixture(scope="module")
def grid_input(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "grid.json"
    path.write_text(json.dumps(grid_structure(12, 12)))  # its repair takes seconds: time to interrupt it
    return path


def _start_batch(inputs, out: Path, jobs: int, env: dict) -> subprocess.Popen:
    # a shell running the tests in the background may ignore SIGINT: give the batch the default
    return subprocess.Popen([sys.executable, "-m", "shipcad", "batch", *inputs, "-o", out, "--jobs", str(jobs),
                             "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for(paths: list[Path], proc: subprocess.Popen, limit: float = 120) -> None:
    end = time.monotonic() + limit
    while not all(p.exists() for p in paths):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"never appeared: {paths}"
        time.sleep(0.05)


def _stop(proc: subprocess.Popen, sig: int) -> tuple[int, str, str, float]:
    t = time.monotonic()
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:  # pragma: no cover - a hung batch fails the test
        proc.kill()
        proc.communicate()
        pytest.fail("the batch did not stop after the signal")
    return proc.returncode, out, err, time.monotonic() - t


def _leftovers(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.name.startswith("."))


def _workers(marker: str) -> list[str]:
    ps = subprocess.run(["ps", "-ww", "-eo", "args"], capture_output=True, text=True).stdout
    return [line for line in ps.splitlines() if marker in line and "shipcad.batch" in line]


def _no_worker_left(marker: str) -> None:
    assert _workers(marker) == []


def test_sigterm_stops_the_workers_cleans_up_and_writes_the_summary(tmp_path, grid_input):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    grid = shutil.copy(grid_input, inputs / "grid.json")
    stubborn = shutil.copy(FIXTURES / "deck_panel.json", inputs / "stubborn.json")
    later = shutil.copy(FIXTURES / "deck_panel.json", inputs / "later.json")
    out = tmp_path / "results"
    env = dict({k: v for k, v in os.environ.items() if k not in HOOKS}, SHIPCAD_TEST_STUBBORN="stubborn",
               SHIPCAD_TEST_GRACE=str(LONG_GRACE))
    proc = _start_batch([grid, stubborn, later], out, 2, env)
    # the grid is repairing (its folder is made after loading), the stubborn worker has left its litter
    _wait_for([out / "grid", out / "stubborn" / ".mesh.msh.test.tmp"], proc)
    t = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    while _workers(str(grid)) and time.monotonic() - t < LONG_GRACE:  # `run` stops on the forwarded SIGTERM
        time.sleep(0.05)
    assert proc.poll() is None and _workers(str(stubborn)), ("the stubborn worker is waited for",
                                                            _workers("shipcad"), time.monotonic() - t)
    code, stdout, stderr, _ = _stop(proc, signal.SIGTERM)  # a second SIGTERM: no more waiting
    took = time.monotonic() - t
    assert code == 143, stderr
    assert stderr.strip().splitlines()[-1] == "terminated" and "Traceback" not in stderr
    assert took < LONG_GRACE
    assert _leftovers(out) == []  # no .*.tmp, no staging folder
    summary = json.loads((out / SUMMARY_NAME).read_text())
    models = {m["model"]: m for m in summary["models"]}
    assert {name: m["status"] for name, m in models.items()} == \
        {"grid": "interrupted", "stubborn": "interrupted", "later": "not-run"}
    assert models["grid"]["exit_code"] == 143  # the forwarded SIGTERM: `run` cleaned up and stopped itself
    assert models["stubborn"]["exit_code"] == -signal.SIGKILL and "SIGKILL" in models["stubborn"]["message"]
    assert "removed 3 temporary" in models["stubborn"]["message"]
    assert summary["stopped_by"] == "SIGTERM" and summary["exit_code"] == 143
    assert summary["counts"]["interrupted"] == 2 and summary["counts"]["not-run"] == 1
    assert not (out / "later").exists()
    assert "not-run" in stdout
    _no_worker_left(str(inputs))


def test_sigint_stops_the_batch_with_130(tmp_path, grid_input):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    grid = shutil.copy(grid_input, inputs / "grid.json")
    later = shutil.copy(FIXTURES / "deck_panel.json", inputs / "later.json")
    out = tmp_path / "results"
    env = dict({k: v for k, v in os.environ.items() if k not in HOOKS}, SHIPCAD_TEST_GRACE=str(LONG_GRACE))
    proc = _start_batch([grid, later], out, 1, env)
    _wait_for([out / "grid"], proc)
    code, _, stderr, took = _stop(proc, signal.SIGINT)
    assert code == 130, stderr
    assert stderr.strip().splitlines()[-1] == "interrupted" and "Traceback" not in stderr
    assert took < LONG_GRACE  # `run` stopped itself on the forwarded SIGINT: no SIGKILL needed
    assert _leftovers(out) == []
    summary = json.loads((out / SUMMARY_NAME).read_text())
    assert [(m["model"], m["status"], m["exit_code"]) for m in summary["models"]] == \
        [("grid", "interrupted", 130), ("later", "not-run", None)]
    assert summary["stopped_by"] == "SIGINT" and summary["exit_code"] == 130
    _no_worker_left(str(inputs))
