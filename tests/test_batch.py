"""`shipcad batch`: every model in its own process; a bad, crashing or hanging model
does not stop the others."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from conftest import FIXTURES, ROOT
from shipcad.batch import _output_names, expand_inputs, summary_table, ModelResult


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
    _, _, elapsed = batch_run
    assert elapsed < 300  # the hang cost its 20 s, not forever
    # no worker process of the batch is left behind
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert "hangs.json" not in ps


def test_all_good_exits_0(tmp_path):
    deck = tmp_path / "deck_panel.json"
    shutil.copy(FIXTURES / "deck_panel.json", deck)
    from shipcad.cli import main

    out = tmp_path / "results"
    env_before = {k: os.environ.pop(k, None) for k in ("SHIPCAD_TEST_CRASH", "SHIPCAD_TEST_HANG")}
    try:
        assert main(["batch", str(deck), "-o", str(out), "-q", "--jobs", "1"]) in (0,)
    finally:
        for k, v in env_before.items():
            if v is not None:
                os.environ[k] = v
    summary = json.loads((out / "batch-summary.json").read_text())
    assert summary["all_ok"] and summary["models"][0]["status"] in ("ok", "flagged")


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
    assert _output_names(paths) == ["m", "m-2"]
    table = summary_table([ModelResult("m", "m.json", "o/m", status="timeout", time_s=20.0, message="killed")])
    assert "timeout" in table and "m: timeout: killed" in table
