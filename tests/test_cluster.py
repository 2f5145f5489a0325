"""`shipcad batch --cluster local:N` / `--scheduler ADDRESS`: the batch's models as Dask tasks.

A LocalCluster of 2 worker processes on loopback runs 4 fixtures (one bad, one that
aborts); a worker killed mid-task has its model rescheduled; the outputs equal a local
batch's byte for byte; --resume skips complete models and redoes a changed one; a
scheduler that goes away stops the batch with one line, keeping what came back."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import FIXTURES, ROOT

distributed = pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")

from shipcad.batch import RECORD_NAME, REPORT_NAME, SUMMARY_NAME, run_output_names  # noqa: E402
from shipcad.cluster import RecordError, check_record  # noqa: E402

HOOKS = ("SHIPCAD_TEST_CRASH", "SHIPCAD_TEST_HANG", "SHIPCAD_TEST_STUBBORN", "SHIPCAD_TEST_GRACE")
SAME_BYTES = ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.vtu", "mesh.bdf", "mesh.inp")
BIN = Path(sys.executable).parent


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in HOOKS and not k.startswith("DASK_")}
    return dict(env, **extra)


def _bad_model(path: Path) -> Path:
    doc = json.loads((FIXTURES / "deck_panel.json").read_text())
    doc["plates"][0]["corners"] = [1, 2, 3, 9999]
    path.write_text(json.dumps(doc))
    return path


def _batch(*args, env=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shipcad", "batch", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, env=env or _env(), timeout=timeout)


def _summary(out: Path) -> dict:
    return json.loads((out / SUMMARY_NAME).read_text())


def _statuses(out: Path) -> dict:
    return {m["model"]: m["status"] for m in _summary(out)["models"]}


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """Four fixtures: two good, one bad, one whose worker aborts as a crashing kernel would."""
    inputs = tmp_path_factory.mktemp("inputs")
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "deck_panel.json")
    shutil.copy(FIXTURES / "warped_patch.json", inputs / "warped_patch.json")
    _bad_model(inputs / "bad.json")
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "crashes.json")
    return inputs


@pytest.fixture(scope="module")
def on_cluster(four, tmp_path_factory):
    out = tmp_path_factory.mktemp("cluster") / "results"
    result = _batch(four, "-o", out, "--cluster", "local:2", "--timeout", "300",
                    env=_env(SHIPCAD_TEST_CRASH="crashes"))
    return result, out


@pytest.fixture(scope="module")
def on_local(four, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "results"
    result = _batch(four, "-o", out, "--jobs", "2", "--timeout", "300", "-q", env=_env(SHIPCAD_TEST_CRASH="crashes"))
    return result, out


def test_a_local_cluster_runs_good_bad_and_crashing_models(on_cluster):
    result, out = on_cluster
    assert result.returncode == 1, result.stderr  # the crash is the most severe
    assert "Traceback" not in result.stderr + result.stdout
    assert _statuses(out) == {"bad": "bad-input", "crashes": "crashed", "deck_panel": "ok",
                              "warped_patch": _statuses(out)["warped_patch"]}
    assert _statuses(out)["warped_patch"] in ("ok", "flagged")
    models = {m["model"]: m for m in _summary(out)["models"]}
    assert "plate 1: corner point 9999 does not exist" in models["bad"]["message"]
    assert "SIGABRT" in models["crashes"]["message"]
    assert models["deck_panel"]["n_elements"] > 0 and models["deck_panel"]["worker"].startswith("tcp://127.0.0.1:")
    assert models["deck_panel"]["web_lines"] > 0 and models["deck_panel"]["peak_rss_mb"] > 0
    assert _summary(out)["engine"] == "dask local:2"
    for name in ("deck_panel", "warped_patch"):
        record = json.loads((out / name / RECORD_NAME).read_text())
        assert record["source_sha256"] == models[name]["source_sha256"]
        assert set(record["files"]) >= set(SAME_BYTES) | {"report.json", "repair-report.json"}
    assert not (out / "bad").exists() and not (out / "crashes").exists()  # nothing written for them
    # progress on stderr (not a terminal): plain lines, done / running / failed and the time left
    lines = result.stderr.splitlines()
    assert any(line.startswith("batch: 4/4 done, 0 running, 2 failed") for line in lines), result.stderr
    assert any("time left" in line for line in lines)
    assert any(line.startswith("  crashes: crashed (") for line in lines)


def test_cluster_outputs_equal_a_local_batch_byte_for_byte(on_cluster, on_local):
    (cluster_run, cluster_out), (local_run, local_out) = on_cluster, on_local
    assert local_run.returncode == cluster_run.returncode == 1
    assert _statuses(cluster_out) == _statuses(local_out)
    for name in ("deck_panel", "warped_patch"):
        for file in SAME_BYTES:
            assert (cluster_out / name / file).read_bytes() == (local_out / name / file).read_bytes(), (name, file)
    # the summary has the same form (keys, per model too) whichever ran it
    cluster_summary, local_summary = _summary(cluster_out), _summary(local_out)
    assert list(cluster_summary) == list(local_summary)
    assert [list(m) for m in cluster_summary["models"]] == [list(m) for m in local_summary["models"]]
    assert [m["source_sha256"] for m in cluster_summary["models"]] == \
        [m["source_sha256"] for m in local_summary["models"]]


def test_the_batch_report_is_one_offline_page_with_a_row_and_link_per_model(on_cluster, on_local):
    for _, out in (on_cluster, on_local):
        page = (out / REPORT_NAME).read_text()
        assert page.startswith("<!DOCTYPE html>") and "<script>" in page
        assert "http://" not in page and "https://" not in page and " src=" not in page  # nothing fetched
        body = page[page.index("<tbody>"):page.index("</tbody>")]
        assert body.count("<tr ") == 4
        assert '<a href="deck_panel/report.html">deck_panel</a>' in body
        assert '<a href="bad/report.html">' not in body  # no folder, no link
        for head in ("eta_bar", "xi", "tau", "delta", "|T|", "web cross-sections", "quality flag"):
            assert f">{head}</th>" in page
        deck = next(row for row in body.splitlines() if "deck_panel/report.html" in row)
        summary = {m["model"]: m for m in _summary(out)["models"]}["deck_panel"]
        assert f">{summary['n_elements']}<" in deck and f">{summary['web_exact']}/{summary['web_lines']}<" in deck


# --------------------------------------------------------------------------- a worker dies mid-task
def _child_running(root: psutil.Process, marker: str):
    """The `python -m shipcad.batch` child (below `root`) running the input named `marker`."""
    for proc in root.children(recursive=True):
        try:
            cmd = proc.cmdline()
        except psutil.Error:
            continue
        if "shipcad.batch" in cmd and any(arg.endswith(marker) for arg in cmd):
            return proc
    return None


def _cluster_batch_running_the_grid(tmp_path, names, workers: int):
    """A `batch --cluster local:N` of fixtures `names` started in the background, once the
    grid's model child runs: (the batch process, the grid's child, the output folder)."""
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    for name in names:
        shutil.copy(FIXTURES / f"{name}.json", inputs / f"{name}.json")
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "shipcad", "batch", inputs, "-o", out, "--cluster",
                             f"local:{workers}", "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=_env())
    batch = psutil.Process(proc.pid)
    end = time.monotonic() + 300
    child = None
    while child is None:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the grid's child never started"
        child = _child_running(batch, "grid_4x4.json")
        time.sleep(0.05)
    return proc, child, out


def test_a_worker_killed_mid_task_has_its_model_rescheduled(tmp_path):
    # the grid is seconds of work: time to kill its worker
    proc, child, out = _cluster_batch_running_the_grid(tmp_path, ("grid_4x4", "deck_panel"), workers=2)
    worker = child.parent()  # the Dask worker process running the task
    worker.kill()
    try:
        child.wait(timeout=30)  # it dies with its worker (PR_SET_PDEATHSIG): no orphan keeps working
    except psutil.TimeoutExpired:
        pytest.fail("the model's child outlived its killed worker")
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
    assert _statuses(out) == {"grid_4x4": "ok", "deck_panel": "ok"}
    assert (out / "grid_4x4" / "mesh.msh").stat().st_size > 0


# --------------------------------------------------------------------------- --resume
def test_resume_skips_complete_models_and_redoes_a_changed_or_damaged_one(on_cluster, tmp_path):
    _, first = on_cluster
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "deck_panel.json")
    doc = json.loads((FIXTURES / "warped_patch.json").read_text())
    doc["plates"][0]["thickness"] = doc["plates"][0].get("thickness", 10) + 1  # a changed input
    (inputs / "warped_patch.json").write_text(json.dumps(doc))
    out = tmp_path / "results"
    shutil.copytree(first, out)
    deck_files = {p.name: p.stat().st_mtime_ns for p in (out / "deck_panel").iterdir()}
    refused = _batch(inputs, "-o", out, "--cluster", "local:2", "-q")
    assert refused.returncode == 2 and "--resume" in refused.stderr  # an earlier summary, without --resume
    result = _batch(inputs, "-o", out, "--cluster", "local:2", "--resume", "-q")
    assert result.returncode in (0, 3), result.stderr
    models = {m["model"]: m for m in _summary(out)["models"]}
    assert models["deck_panel"]["resumed"] is True and models["deck_panel"]["status"] == "ok"
    assert models["deck_panel"]["n_elements"] > 0  # its measures read back from its report
    assert models["warped_patch"]["resumed"] is False and models["warped_patch"]["worker"].startswith("tcp://")
    assert {p.name: p.stat().st_mtime_ns for p in (out / "deck_panel").iterdir()} == deck_files  # untouched
    assert _summary(out)["resumed"] == 1
    # the local batch reads the same records: a damaged file makes its model run again
    with open(out / "deck_panel" / "mesh.bdf", "ab") as f:
        f.write(b"$ damaged\n")
    again = _batch(inputs, "-o", out, "--resume", "-q", "--jobs", "2")
    assert again.returncode in (0, 3), again.stderr
    models = {m["model"]: m for m in _summary(out)["models"]}
    assert models["deck_panel"]["resumed"] is False and models["deck_panel"]["worker"] == "local"
    assert models["warped_patch"]["resumed"] is True
    assert b"$ damaged" not in (out / "deck_panel" / "mesh.bdf").read_bytes()
    # all complete: nothing to send, so not even a scheduler is needed
    done = _batch(inputs, "-o", out, "--resume", "-q", "--scheduler", f"tcp://127.0.0.1:{_free_port()}")
    assert done.returncode in (0, 3), done.stderr
    assert _summary(out)["resumed"] == 2 and "(not needed)" in _summary(out)["engine"]


# --------------------------------------------------------------------------- a scheduler by hand
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scheduler_and_worker(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = _env()
    scheduler = subprocess.Popen([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 env=env, cwd=tmp_path)
    worker = subprocess.Popen([BIN / "dask", "worker", address, "--nthreads", "1", "--nworkers", "1",
                               "--host", "127.0.0.1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env, cwd=tmp_path, start_new_session=True)
    yield address, scheduler
    for proc in (worker, scheduler):
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL) if proc is worker else proc.kill()
            except ProcessLookupError:
                pass
        proc.wait()


def test_a_scheduler_that_goes_away_stops_the_batch_with_one_line(scheduler_and_worker, tmp_path):
    address, scheduler = scheduler_and_worker
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "a_deck.json")
    shutil.copy(FIXTURES / "grid_4x4.json", inputs / "b_grid.json")
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "shipcad", "batch", inputs, "-o", out, "--scheduler", address,
                             "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=_env(DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="60"))
    end = time.monotonic() + 300
    while not (out / "a_deck" / RECORD_NAME).exists():  # one worker: the deck first, then the grid
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the first model never came back"
        time.sleep(0.05)
    scheduler.kill()
    t = time.monotonic()
    stdout, stderr = proc.communicate(timeout=120)
    took = time.monotonic() - t
    assert proc.returncode == 1, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: scheduler {address}: the scheduler went away"), stderr
    assert "--resume" in lines[0]
    assert took < 30  # not the client's reconnection timeout
    assert _statuses(out) == {"a_deck": "ok", "b_grid": "interrupted"}
    assert (out / "a_deck" / "mesh.msh").exists() and not (out / "b_grid").exists()
    assert _summary(out)["exit_code"] == 1 and "went away" in _summary(out)["error"]
    assert "interrupted" in stdout  # the table of what was done


def test_an_unreachable_scheduler_is_refused_at_once(tmp_path):
    out = tmp_path / "results"
    result = _batch(FIXTURES / "deck_panel.json", "-o", out, "--scheduler", f"tcp://127.0.0.1:{_free_port()}", "-q",
                    env=_env(DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2"))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: scheduler tcp://127.0.0.1:") and "cannot connect" in lines[0]
    assert not out.exists()  # nothing written
    none = _batch(FIXTURES / "deck_panel.json", "-o", out, "--scheduler", "-q")
    assert none.returncode == 2 and "DASK_SCHEDULER_ADDRESS" in none.stderr and not out.exists()
    taken = _batch("--scheduler", FIXTURES / "deck_panel.json", FIXTURES / "warped_patch.json", "-o", out, "-q")
    assert taken.returncode == 2 and "is not a scheduler address" in taken.stderr and not out.exists()
    bad = _batch(FIXTURES / "deck_panel.json", "-o", out, "--cluster", "local:0", "-q")
    assert bad.returncode == 2 and "--cluster local:0" in bad.stderr and not out.exists()


# --------------------------------------------------------------------------- what the client accepts
CLIENT_CHECK = """
import sys
import psutil
from shipcad.cluster import connect, start_local_cluster

class NotPlainData:
    pass

def returns_an_object(_):
    return NotPlainData()

if __name__ == "__main__":
    cluster = start_local_cluster(1, None)
    client = connect(cluster.scheduler_address, None, timeout=30)
    ours = {psutil.Process().pid} | {p.pid for p in psutil.Process().children(recursive=True)}
    listening = sorted({c.laddr.ip for c in psutil.net_connections("inet")
                        if c.status == psutil.CONN_LISTEN and c.pid in ours})
    print("listening", listening)
    try:
        client.submit(returns_an_object, 1, pure=False).result(timeout=60)
        print("object accepted")
    except TypeError as exc:
        print("object refused:", exc)
    print("plain", client.submit(dict, a=b"\\x00", b=1.5, pure=False).result(timeout=60))
    client.close()
    cluster.close()
"""


def test_the_client_takes_only_plain_records_and_listens_on_loopback(tmp_path):
    # in a process of its own: a LocalCluster leaves multiprocessing's helpers behind in its parent
    script = tmp_path / "client_check.py"
    script.write_text(CLIENT_CHECK)
    result = subprocess.run([sys.executable, script], capture_output=True, text=True, cwd=tmp_path, env=_env(),
                            timeout=300)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "listening ['127.0.0.1']" in lines, result.stdout  # every listening socket of its processes
    assert any(line.startswith("object refused: Data serialized with") and "['msgpack']" in line
               for line in lines), result.stdout
    assert "plain {'a': b'\\x00', 'b': 1.5}" in lines, result.stdout


def _record(**changes) -> dict:
    record = {"format": "shipcad-batch-result", "version": 1, "model": "m", "status": "ok", "exit_code": 0,
              "time_s": 1.0, "child_time_s": 0.9, "message": "", "measures": {"eta_bar": 94.5, "n_elements": 10},
              "web_exact": 4, "web_lines": 4, "quality_flag": False, "peak_rss_mb": 300.0, "worker": "tcp://w",
              "files": {"mesh.msh": b"$MeshFormat"}}
    record.update(changes)
    return record


@pytest.mark.parametrize("changes, words", [
    ({"files": {"../escape.msh": b""}}, "not a file `run` writes"),
    ({"files": {"/etc/passwd": b""}}, "not a file `run` writes"),
    ({"files": {".shipcad.lock": b""}}, "not a file `run` writes"),
    ({"files": {"notes.txt": b""}}, "not a file `run` writes"),
    ({"files": {"mesh.msh": "text"}}, "files.mesh.msh is a str"),
    ({"model": "other"}, "field model"),
    ({"status": "great"}, "field status"),
    ({"exit_code": "0"}, "field exit_code"),
    ({"quality_flag": 1}, "field quality_flag"),
    ({"measures": {"eta_bar": True}}, "measures.eta_bar"),
    ({"measures": {"__reduce__": 1.0}}, "measures.__reduce__"),
    ({"extra": 1}, "fields differ"),
    ({"status": "crashed"}, "has no outputs"),
])
def test_a_record_other_than_the_batchs_own_is_refused(changes, words):
    allowed = run_output_names()
    assert check_record(_record(), "m", allowed)["status"] == "ok"
    with pytest.raises(RecordError, match=None) as caught:
        check_record(_record(**changes), "m", allowed)
    assert words in str(caught.value)


# --------------------------------------------------------------------------- TLS, a shared path, stopping
def _certificates(folder: Path) -> tuple[Path, Path, Path]:
    """A CA and one certificate it signed for 127.0.0.1 (openssl, a tool we did not write)."""
    ca_key, ca, key, csr, cert = (folder / n for n in ("ca.key", "ca.pem", "node.key", "node.csr", "node.pem"))
    ext = folder / "ext.cnf"
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")

    def openssl(*args):
        subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", ca_key, "-out", ca, "-days", "2",
            "-subj", "/CN=shipcad test CA")
    openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", "/CN=localhost")
    openssl("x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out", cert, "-days", "2",
            "-extfile", ext)
    return ca, cert, key


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_tls_with_certificates_and_a_shared_output_path(tmp_path):
    ca, cert, key = _certificates(tmp_path)
    out = tmp_path / "results"
    result = _batch(FIXTURES / "deck_panel.json", "-o", out, "--cluster", "local:1", "--tls-ca", ca, "--tls-cert",
                    cert, "--tls-key", key, "--shared-output", "-q")
    assert result.returncode == 0, result.stderr
    deck = _summary(out)["models"][0]
    assert deck["status"] == "ok" and deck["worker"].startswith("tls://127.0.0.1:")
    record = json.loads((out / "deck_panel" / RECORD_NAME).read_text())
    assert set(record["files"]) >= set(SAME_BYTES) and deck["n_elements"] > 0
    half = _batch(FIXTURES / "deck_panel.json", "-o", tmp_path / "o2", "--cluster", "local:1", "--tls-ca", ca, "-q")
    assert half.returncode == 2 and "go together" in half.stderr
    local = _batch(FIXTURES / "deck_panel.json", "-o", tmp_path / "o3", "--shared-output", "-q")
    assert local.returncode == 2 and "--scheduler or --cluster" in local.stderr


def test_sigterm_stops_a_cluster_batch_and_leaves_no_model_running(tmp_path):
    proc, child, out = _cluster_batch_running_the_grid(tmp_path, ("grid_4x4",), workers=1)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines()[-1] == "terminated" and "Traceback" not in stderr
    child.wait(timeout=30)  # gone with its worker
    assert _statuses(out) == {"grid_4x4": "interrupted"} and _summary(out)["stopped_by"] == "SIGTERM"
    assert not (out / "grid_4x4").exists()


def test_progress_shows_done_running_failed_and_time_left():
    import io

    from shipcad.batch import ModelResult
    from shipcad.batch_progress import BatchProgress, time_left

    assert time_left(10, 4, 4, 40.0) == 60.0 and time_left(10, 0, 0, 5.0) is None
    clock = iter([0.0, 0.0, 10.0, 10.0, 20.0, 20.0, 20.0])
    plain = io.StringIO()
    progress = BatchProgress(plain, live=False, clock=lambda: next(clock))
    progress.start(4, 0)
    progress.update(0, 2, 0)
    progress.update(0, 2, 0)  # no change, no line
    progress.model_ended(ModelResult("a", "a.json", "o/a", status="ok", time_s=9.5))
    progress.update(1, 2, 0)
    assert plain.getvalue().splitlines() == ["batch: 0/4 done, 2 running, 0 failed, time left -", "  a: ok (9.5 s)",
                                             "batch: 1/4 done, 2 running, 0 failed, time left 1m00s"]  # 3 more at 20 s each
    live = io.StringIO()
    progress = BatchProgress(live, live=True, clock=lambda: 0.0)
    progress.start(2, 0)
    progress.update(0, 1, 0)
    progress.model_ended(ModelResult("b", "b.json", "o/b", status="crashed", time_s=1.0))
    progress.close()
    text = live.getvalue()
    assert "\r\x1b[2Kbatch: 0/2 done, 1 running, 0 failed" in text and "  b: crashed (1.0 s)\n" in text
    assert text.endswith("\n")


def test_a_hanging_model_times_out_and_its_worker_goes_on(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    shutil.copy(FIXTURES / "deck_panel.json", inputs / "a_hangs.json")
    _bad_model(inputs / "b_bad.json")  # on the same (only) worker, after the hang
    out = tmp_path / "results"
    result = _batch(inputs, "-o", out, "--cluster", "local:1", "--timeout", "5", "-q",
                    env=_env(SHIPCAD_TEST_HANG="a_hangs"))
    assert result.returncode == 4, result.stderr  # a timeout, nothing worse
    models = {m["model"]: m for m in _summary(out)["models"]}
    assert models["a_hangs"]["status"] == "timeout" and models["a_hangs"]["time_s"] >= 5
    assert models["b_bad"]["status"] == "bad-input"
    assert models["a_hangs"]["worker"] == models["b_bad"]["worker"]  # the same worker, still up
    assert not (out / "a_hangs").exists()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_batch_report_sorts_in_a_real_browser(on_local, tmp_path):
    import re

    _, out = on_local
    page = out / REPORT_NAME

    def rows_when_sorted(column: str) -> list[str]:
        result = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
                                 f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
                                 f"{page.as_uri()}#sort={column}"], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr[-2000:]
        assert "Uncaught" not in result.stderr, result.stderr[-2000:]  # no script error in the console
        body = result.stdout[result.stdout.index("<tbody>"):result.stdout.index("</tbody>")]
        return re.findall(r'<tr class="[^"]*"><td class="text" data-v="([^"]*)"', body)

    taus = {m["model"]: m["tau"] for m in _summary(out)["models"]}
    by_tau = rows_when_sorted("-tau")
    good = [name for name in by_tau if taus[name] is not None]
    assert good == sorted(good, key=lambda n: -taus[n]) and len(by_tau) == 4
    assert by_tau[-2:] and all(taus[n] is None for n in by_tau[len(good):])  # empty cells last
    assert rows_when_sorted("model") == sorted(taus, key=str.lower)


def test_a_stopped_batch_stops_its_models_on_a_remote_worker(scheduler_and_worker, tmp_path):
    address, _ = scheduler_and_worker
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    shutil.copy(FIXTURES / "grid_4x4.json", inputs / "grid_4x4.json")
    out = tmp_path / "results"
    # the address from the Dask configuration, here its environment variable
    proc = subprocess.Popen([sys.executable, "-m", "shipcad", "batch", inputs, "-o", out, "-q", "--scheduler"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=_env(DASK_SCHEDULER_ADDRESS=address))
    everything = psutil.Process(os.getpid())  # the hand-started worker is this test's child
    end = time.monotonic() + 300
    child = None
    while child is None:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the grid's child never started"
        child = _child_running(everything, "grid_4x4.json")
        time.sleep(0.05)
    assert not any(p.pid == proc.pid for p in child.parents())  # it runs on the worker, not under the batch
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    try:
        child.wait(timeout=30)  # the worker saw its task released and stopped the child
    except psutil.TimeoutExpired:
        pytest.fail("the model kept running on the worker after its batch was stopped")
    assert _statuses(out) == {"grid_4x4": "interrupted"} and _summary(out)["engine"] == f"dask {address}"
