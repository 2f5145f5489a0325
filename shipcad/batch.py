"""Many models through the whole pipeline, each in its own worker process.

    shipcad batch a.json b.json models/ -o results/ --jobs 2 --timeout 600

Every model runs `shipcad run` (repair + mesh) into results/<model>/, in a fresh
Python process (`python -m shipcad.batch INPUT OUTPUT ...`), so that a model that
crashes the geometry kernel (abort, segfault), hangs or exhausts memory takes only
its own run down. The batch ends with a summary table on stdout and
results/batch-summary.json (written atomically; a folder that already holds one is
refused unless --force is given). Every argument is checked before any worker starts.

Folder names: a model's folder is its input's stem when that is a safe folder name,
else a safe name made from it (see `safe_name`: no separators, no leading dot or dash,
never `.` or `..`, bounded length), unique among the batch ignoring case; the summary
gives every model's input and output, and says why a folder was renamed.

Statuses of a model: ok (run exit 0), flagged (exit 3: the quality flag, full-quad mesh
written too), bad-input (exit 2), failed (exit 1, or any other code), crashed (killed by
a signal), timeout (still running at --timeout: stopped as below), interrupted (the
batch was stopped while it ran, or its worker was stopped by SIGINT/SIGTERM from
outside), not-run (the batch was stopped before it started).

Exit code of the batch: that of its most severe model, on the codes of `shipcad run`:

    1  some model failed, crashed or was interrupted    (most severe)
    4  some model timed out, none worse
    2  some model had bad input, none worse
    3  some model raised the quality flag, none worse
    0  every model ok

and 2 without running anything when an argument is bad (--jobs, --timeout, an input
that is missing or not a file or folder, an output that is a file, an earlier summary).

Stopping: SIGTERM (or SIGINT) to the batch is forwarded to the process group of every
running worker; `shipcad run` then removes its temporary files and exits 143 (130).
Workers still alive GRACE_S seconds later (or at once, on a second signal) are
SIGKILLed, and what they may have left in their model folder (temporary `.*.tmp` files,
`.shipcad-staging-*` folders) is removed. The summary is written with those models
interrupted and the ones not started not-run; the batch prints "terminated"
("interrupted") and exits 143 (130). A model at its timeout is stopped the same way.

Test hooks (for the tests of this module only; no effect unless set):
SHIPCAD_TEST_CRASH=<stem>[,<stem>...] makes the worker of those models call
os.abort() before any work; SHIPCAD_TEST_HANG=<stem>[,...] makes it sleep forever;
SHIPCAD_TEST_STUBBORN=<stem>[,...] makes it leave a temporary file and a staging folder
in its output folder, then ignore SIGTERM and SIGINT and sleep forever;
SHIPCAD_TEST_GRACE=<seconds> replaces GRACE_S (slow test machines).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import unicodedata
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .errors import InputError
from .outputs import LOCK_NAME, STAGING_PREFIX, remove_leftovers, write_json

INPUT_SUFFIXES = (".json", ".yaml", ".yml")
SUMMARY_NAME = "batch-summary.json"
DEFAULT_TIMEOUT = 3600.0
GRACE_S = 5.0  # from the forwarded SIGTERM to the SIGKILL
GOOD = ("ok", "flagged")
STATUSES = ("ok", "flagged", "bad-input", "failed", "crashed", "timeout", "interrupted", "not-run")
# most severe first: the batch exits with the code of the first status any model has
EXIT_TIMEOUT = 4
EXIT_BY_SEVERITY = (("failed", 1), ("crashed", 1), ("interrupted", 1), ("not-run", 1), ("timeout", EXIT_TIMEOUT),
                    ("bad-input", 2), ("flagged", 3), ("ok", 0))
def paper_measures():
    """The paper's measures (metrics.measures.PAPER), loaded when a summary is made, not
    with the batch (its workers start with this module)."""
    from metrics.measures import PAPER

    return PAPER
"""The measures read from each model's report (the paper's, declared in metrics.measures)."""

CRASH_HOOK = "SHIPCAD_TEST_CRASH"
HANG_HOOK = "SHIPCAD_TEST_HANG"
STUBBORN_HOOK = "SHIPCAD_TEST_STUBBORN"
GRACE_HOOK = "SHIPCAD_TEST_GRACE"


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))


@dataclass
class ModelResult:
    model: str
    input: str
    output: str
    status: str = "failed"
    exit_code: int | None = None
    time_s: float = 0.0
    measures: dict = field(default_factory=dict)
    """Measure key (`paper_measures`) -> value from the model's report.json."""
    message: str = ""
    folder_note: str = ""  # why the folder is not named after the input's stem
    extra: dict = field(default_factory=dict)


def expand_inputs(inputs) -> list[Path]:
    """Files as given; a folder stands for the model files directly in it (sorted; an
    earlier batch summary is not a model)."""
    out: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in INPUT_SUFFIXES
                           and p.name != SUMMARY_NAME)
            if not found:
                raise InputError("holds no .json or .yaml model", f"input {_shown(str(path))}")
            out += found
        elif path.is_file():
            out.append(path)
        elif path.exists():
            raise InputError("is not a file or folder", f"input {_shown(str(path))}")
        else:
            raise InputError("does not exist", f"input {_shown(str(path))}")
    if not out:
        raise InputError("no input given", "batch")
    return out


MAX_NAME_BYTES = 100  # well under the 255 bytes of common file systems, room for "-2" and the files
FALLBACK_NAME = "model"
_WINDOWS_DEVICES = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(1, 10)),
                    *(f"lpt{i}" for i in range(1, 10))}


def safe_name(stem: str) -> str:
    """A folder name made from a model's stem that stays inside the results folder on any
    file system: letters, digits, marks and ``-_.`` kept, anything else (separators, spaces,
    control and format characters, undecodable bytes) an underscore; no leading dot or
    dash, no trailing dot; not a device name; at most MAX_NAME_BYTES bytes of UTF-8."""
    text = unicodedata.normalize("NFC", stem)
    text = "".join(ch if ch in "-_." or unicodedata.category(ch)[0] in "LNM" else "_" for ch in text)
    text = text.lstrip(".-").rstrip(".")
    text = text or FALLBACK_NAME
    if text.split(".")[0].casefold() in _WINDOWS_DEVICES:
        text = "_" + text
    if len(text.encode("utf-8")) > MAX_NAME_BYTES:
        # a short digest of the whole stem keeps long names that share a beginning apart
        digest = hashlib.sha1(stem.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        text = _cut(text, MAX_NAME_BYTES - len(digest) - 1).rstrip(".") + "-" + digest
    return text


def _cut(text: str, max_bytes: int) -> str:
    while len(text.encode("utf-8")) > max_bytes:
        text = text[:-1]
    return text


def output_names(paths: list[Path]) -> list[tuple[str, str]]:
    """One folder name per model, with the reason when it is not the model's stem.

    Safe (see `safe_name`), and unique among the batch ignoring case (a second "Deck" or
    "deck" becomes "deck-2"), so that no two models share a folder on a case-insensitive
    file system; decided by the input list alone, in its order."""
    taken = {SUMMARY_NAME.casefold()}
    names = []
    for path in paths:
        stem = path.stem
        base = safe_name(stem)
        name, k = base, 1
        while name.casefold() in taken:
            k += 1
            name = _cut(base, MAX_NAME_BYTES - len(f"-{k}")) + f"-{k}"
        taken.add(name.casefold())
        notes = []
        if base != stem:
            why = "is too long for" if len(stem.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES else "is not"
            notes.append(f"the stem '{_shown(stem)}' {why} a safe folder name")
        if name != base:
            notes.append(f"'{SUMMARY_NAME}' is the summary's name" if base.casefold() == SUMMARY_NAME.casefold()
                         else f"an earlier model of the batch has the folder '{base}' (ignoring case)")
        note = "; ".join(notes)
        names.append((name, note))
    return names


def _json_text(path: str) -> str:
    """A path as text any JSON reader takes: bytes of a name that are not UTF-8 as \\xNN."""
    return path.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def _shown(text: str) -> str:
    """Printable on any terminal: undecodable bytes and control characters escaped."""
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape", "backslashreplace").decode("ascii")
                   for ch in text)


def check_batch(inputs, folder, jobs: int, timeout: float | None, force: bool) -> list[Path]:
    """Every batch argument, before any worker starts; returns the model files."""
    if jobs < 1:
        raise InputError(f"--jobs {jobs} must be at least 1", "batch")
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise InputError(f"--timeout {timeout:g} must be a positive number of seconds", "batch")
    paths = expand_inputs(inputs)
    folder = Path(folder)
    where = f"output {_shown(str(folder))}"
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", where)
    summary = folder / SUMMARY_NAME
    if summary.is_dir():
        raise InputError(f"{SUMMARY_NAME} is a folder", where)
    if (summary.exists() or summary.is_symlink()) and not force:
        raise InputError(f"already holds {SUMMARY_NAME} from an earlier batch; use --force to replace it", where)
    return paths


class BatchStopped(Exception):
    """The batch was stopped by SIGTERM or SIGINT; its summary is written."""

    def __init__(self, signum: int, results: list[ModelResult]):
        self.signum, self.results = signum, results
        self.exit_code = 128 + signum
        self.word = "interrupted" if signum == signal.SIGINT else "terminated"
        super().__init__(self.word)


def batch_exit_code(results: list[ModelResult]) -> int:
    statuses = {r.status for r in results}
    return next((code for status, code in EXIT_BY_SEVERITY if status in statuses), 0)


class _Running:
    def __init__(self, result: ModelResult, proc: subprocess.Popen, out, err, folder_existed: bool):
        self.result, self.proc, self.out, self.err = result, proc, out, err
        self.start = time.monotonic()
        self.folder_existed = folder_existed


class _StopSignals:
    """While the batch runs, SIGTERM and SIGINT only take note: the loop then stops the
    workers itself and writes the summary (an exception raised at a random point could
    leave a just-started worker unknown, or interrupt the summary). A SIGINT that was
    ignored when the batch started (a background job) stays ignored."""

    def __init__(self):
        self.signum: int | None = None
        self.count = 0
        self._previous: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                if sig == signal.SIGINT and signal.getsignal(sig) == signal.SIG_IGN:
                    continue
                self._previous[sig] = signal.signal(sig, self._note)
        return self

    def _note(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        self.count += 1

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def run_batch(inputs, folder, jobs: int | None = None, timeout: float | None = DEFAULT_TIMEOUT,
              options=None, progress=None, force: bool = False) -> list[ModelResult]:
    """Run every model; returns the results in input order and writes batch-summary.json.
    `options` (`shipcad.api.RunOptions`) go to every model's `run`.
    Raises BatchStopped (after writing the summary) when stopped by SIGTERM or SIGINT."""
    from .api import RunOptions

    options = (options or RunOptions()).check()
    jobs = default_jobs() if jobs is None else jobs
    paths = check_batch(inputs, folder, jobs, timeout, force)
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot be created: {exc.strerror}", f"output {_shown(str(folder))}") from None
    results = [ModelResult(model=name, input=str(p), output=str(folder / name), folder_note=note)
               for p, (name, note) in zip(paths, output_names(paths))]
    pending = list(results)
    running: list[_Running] = []
    t0 = time.monotonic()
    with _StopSignals() as stop:
        try:
            while (pending or running) and stop.signum is None:
                while pending and len(running) < jobs:
                    running.append(_launch(pending.pop(0), options))
                time.sleep(0.05)
                for job in list(running):
                    if not _ended(job, timeout, stop):
                        continue
                    running.remove(job)
                    if progress:
                        progress(f"{job.result.model}: {job.result.status} ({job.result.time_s:.1f} s)")
            stopped_by = stop.signum  # a signal after this point only waits for the summary
            if stopped_by is not None:
                _stop_all(running, pending, stop)
                running = []
        finally:
            for job in running:  # an internal failure of the batch itself: take the workers down
                _kill(job.proc)
                job.proc.wait()
                job.out.close()
                job.err.close()
        write_summary(results, folder, jobs, timeout, time.monotonic() - t0, stopped_by)
    if stopped_by is not None:
        raise BatchStopped(stopped_by, results)
    return results


def _ended(job: _Running, timeout: float | None, stop: _StopSignals) -> bool:
    """Whether the job has ended (its result then filled in); one at its timeout is stopped."""
    elapsed = time.monotonic() - job.start
    code = job.proc.poll()
    if code is None and timeout is not None and elapsed > timeout:
        killed, waited = _stop_workers([job], signal.SIGTERM, stop)
        _finish(job, None, elapsed)
        if killed:
            job.result.message += f"; killed (SIGKILL), still running {waited:.1f} s after its SIGTERM"
        _clean_up_after(job)
        return True
    if code is None:
        return False
    _finish(job, code, elapsed)
    if code < 0:  # a crash skips the worker's own clean-up
        _clean_up_after(job)
    return True


def _stop_all(running: list[_Running], pending: list[ModelResult], stop: _StopSignals) -> None:
    name = signal.Signals(stop.signum).name
    killed, waited = _stop_workers(running, stop.signum, stop)
    for job in running:
        elapsed = time.monotonic() - job.start
        code = job.proc.poll()
        _finish(job, code, elapsed)
        if job.result.status not in ("ok", "flagged", "bad-input"):  # finished its own way meanwhile
            job.result.status = "interrupted"
            job.result.message = (f"killed (SIGKILL), still running {waited:.1f} s after the batch's {name}"
                                  if job in killed
                                  else f"stopped by the batch's {name} (exit {code})")
        _clean_up_after(job)
    for result in pending:
        result.status, result.message = "not-run", f"the batch was stopped by {name} before it started"


def _stop_workers(jobs: list[_Running], signum: int, stop: _StopSignals) -> tuple[set, float]:
    """Send `signum` to the workers' process groups; SIGKILL the groups of those still
    alive GRACE_S later (or at a further signal). Returns the jobs that were SIGKILLed
    and the seconds waited for them."""
    for job in jobs:
        _signal_group(job.proc, signum)
    start = time.monotonic()
    deadline = start + _grace_s()
    count = stop.count
    while any(job.proc.poll() is None for job in jobs) and time.monotonic() < deadline and stop.count <= count:
        time.sleep(0.05)
    killed = {job for job in jobs if job.proc.poll() is None}
    for job in killed:
        _kill(job.proc)
    for job in killed:
        job.proc.wait()
    return killed, time.monotonic() - start


def _grace_s() -> float:
    try:
        return float(os.environ.get(GRACE_HOOK, GRACE_S))
    except ValueError:
        return GRACE_S


def _clean_up_after(job: _Running) -> None:
    """After a worker that may not have cleaned up (stopped, timed out, crashed): its
    temporary files, and its folder when it created it and left it empty."""
    folder = Path(job.result.output)
    removed = remove_litter(folder)
    if not job.folder_existed and folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
        folder.rmdir()
    if removed:
        job.result.extra["removed"] = removed
        note = f"removed {len(removed)} temporary file(s) it left ({', '.join(removed)})"
        job.result.message = f"{job.result.message}; {note}" if job.result.message else note


def remove_litter(folder: Path) -> list[str]:
    """What a killed `shipcad run` may leave in its output folder (`outputs.remove_leftovers`,
    its lock file too: the worker is gone)."""
    return remove_leftovers(folder, stale_lock=True)


def _launch(result: ModelResult, options) -> _Running:
    existed = Path(result.output).exists()
    out = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    err = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    cmd = [sys.executable, "-m", "shipcad.batch", result.input, result.output, options.to_json()]
    proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True)
    return _Running(result, proc, out, err, existed)


def _signal_group(proc: subprocess.Popen, signum: int) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signum)
    except (ProcessLookupError, PermissionError):
        try:
            proc.send_signal(signum)
        except ProcessLookupError:
            pass


def _kill(proc: subprocess.Popen) -> None:
    _signal_group(proc, signal.SIGKILL)


def _finish(job: _Running, code: int | None, elapsed: float) -> None:
    r = job.result
    r.time_s = round(elapsed, 2)
    r.exit_code = code
    job.err.seek(0)
    stderr = job.err.read()
    job.out.close()
    job.err.close()
    lines = [line for line in stderr.splitlines() if line.strip()]
    if code is None:
        r.status, r.message = "timeout", f"timed out: stopped after {elapsed:.0f} s"
    elif code == 0:
        r.status = "ok"
    elif code == 3:
        r.status = "flagged"
    elif code == 2:
        r.status = "bad-input"
    elif code in (130, 143):  # `shipcad run` stopped by SIGINT/SIGTERM from outside the batch
        r.status = "interrupted"
        r.message = f"stopped by {'SIGINT' if code == 130 else 'SIGTERM'} (exit {code})"
    elif code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        r.status = "crashed"
        r.message = f"killed by {name}"
    else:
        r.status = "failed"
    if not r.message:
        errors = [line for line in lines if line.startswith(("error:", "internal error:"))]
        r.message = (errors or lines or [""])[-1][:300]
    if r.status in GOOD:
        _read_scores(r)


def _read_scores(r: ModelResult) -> None:
    try:
        report = json.loads((Path(r.output) / "report.json").read_text())
        quality = report["scores"]["quality"]
    except (OSError, ValueError, KeyError, TypeError):
        r.message = r.message or "no readable report.json"
        return
    r.measures = {m.key: quality.get(m.key) for m in paper_measures()}


def write_summary(results: list[ModelResult], folder: Path, jobs: int, timeout, total: float,
                  stopped_by: int | None = None) -> Path:
    counts = {s: sum(1 for r in results if r.status == s) for s in STATUSES}
    data = {
        "models": [_summary_entry(r) for r in results],
        "counts": counts,
        "all_ok": all(r.status in GOOD for r in results),
        "jobs": jobs,
        "timeout_s": timeout,
        "total_time_s": round(total, 2),
        "stopped_by": signal.Signals(stopped_by).name if stopped_by else None,
        "exit_code": 128 + stopped_by if stopped_by else batch_exit_code(results),
    }
    path = Path(folder) / SUMMARY_NAME
    write_json(path, data)
    return path


def _summary_entry(r: ModelResult) -> dict:
    entry = {k: v for k, v in asdict(r).items() if k not in ("extra", "measures")}
    entry["input"], entry["output"] = _json_text(r.input), _json_text(r.output)
    at = list(entry).index("time_s") + 1  # the measures flat, after the time, as the table shows them
    items = list(entry.items())
    return dict(items[:at] + [(m.key, r.measures.get(m.key)) for m in paper_measures()] + items[at:])


def summary_table(results: list[ModelResult]) -> str:
    shown = paper_measures()
    head = ("model", "status", "time s", *(m.label for m in shown))
    rows = [head]
    for r in results:
        rows.append((r.model, r.status, f"{r.time_s:.1f}", *(m.format(r.measures.get(m.key)) for m in shown)))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
             for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    counts = {s: sum(1 for r in results if r.status == s) for s in STATUSES}
    lines.append(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "no models")
    for r in results:
        if r.folder_note:
            lines.append(f"{_shown(r.input)} -> {r.model}/: {r.folder_note}")
    for r in results:
        if r.status not in GOOD and r.message:
            lines.append(f"{r.model}: {r.status}: {_shown(r.message)}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the worker
def _hooked(name: str, stem: str) -> bool:
    return stem in {s.strip() for s in os.environ.get(name, "").split(",") if s.strip()}


def worker(argv: list[str]) -> int:
    """One model: `python -m shipcad.batch INPUT OUTPUT [RUN_OPTIONS_JSON]`, what `shipcad run`
    does (`api.run_model`), with the options the batch checked once (`api.RunOptions`)."""
    if len(argv) < 2:
        print("usage: python -m shipcad.batch INPUT OUTPUT [RUN_OPTIONS_JSON]", file=sys.stderr)
        return 2
    stem = Path(argv[0]).stem
    if _hooked(CRASH_HOOK, stem):  # test hook: a crash as the geometry kernel would cause
        os.abort()
    if _hooked(HANG_HOOK, stem):  # test hook: a model that never finishes
        while True:
            time.sleep(3600)
    if _hooked(STUBBORN_HOOK, stem):  # test hook: a worker only SIGKILL stops, with files to clean up
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _leave_litter(Path(argv[1]))
        while True:
            time.sleep(3600)
    from .api import RunOptions, run_model
    from .exits import OK, QUALITY_FLAG, guarded

    def run_one() -> int:
        options = RunOptions.from_json(argv[2]) if len(argv) > 2 else RunOptions()
        _, stage = run_model(argv[0], argv[1], options, freeze_heap=True)
        return QUALITY_FLAG if stage.flagged else OK

    return guarded(run_one)


def _leave_litter(folder: Path) -> None:
    staging = folder / f"{STAGING_PREFIX}test"
    staging.mkdir(parents=True, exist_ok=True)
    (staging / "geometry.brep").write_text("partial")
    (folder / ".mesh.msh.test.tmp").write_text("partial")
    (folder / LOCK_NAME).write_text(str(os.getpid()))  # as a SIGKILLed run leaves it: nobody holds it


if __name__ == "__main__":
    sys.exit(worker(sys.argv[1:]))
