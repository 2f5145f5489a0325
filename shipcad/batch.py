"""Many models through the whole pipeline, each in its own worker process.

    shipcad batch a.json b.json models/ -o results/ --jobs 2 --timeout 600

Every model runs `shipcad run` (repair + mesh) into results/<model>/, in a fresh
Python process (`python -m shipcad.batch INPUT OUTPUT ...`), so that a model that
crashes the geometry kernel (abort, segfault), hangs or exhausts memory takes only
its own run down. The batch ends with a summary table on stdout and
results/batch-summary.json (written atomically; a folder that already holds one is
refused unless --force is given). Every argument is checked before any worker starts.

Beside the summary: results/batch-report.html (one offline page, a row per model, see
`shipcad.batch_report`) and, in each good model's folder, batch-record.json (what its
outputs were made from and each file's SHA-256) for `--resume`, which runs only the models
whose outputs are not complete from the same input, options and shipcad version. The same
models run on a Dask cluster with `shipcad.cluster` (`--scheduler`, `--cluster local:N`).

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
REPORT_NAME = "batch-report.html"
RECORD_NAME = "batch-record.json"
"""In each good model's folder: what its outputs were made from and their SHA-256 (`--resume` reads it)."""
RECORD_FORMAT = "shipcad-batch-record"
MODEL_REPORT_HTML = "report.html"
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
    web_exact: int | None = None
    """Lines across the webs (outside the openings' bands) crossing exactly elements_across_web elements."""
    web_lines: int | None = None
    quality_flag: bool | None = None
    peak_rss_mb: float | None = None
    """MB: the sum over the model's processes (the run, its mesher child) of the largest peak RSS
    any of their stages reported (report.json `resources`)."""
    source_sha256: str = ""
    """`source_hash`: what the outputs were made from (input, options, shipcad version)."""
    resumed: bool = False
    """--resume found this model's outputs complete from an earlier batch and did not run it."""
    worker: str = ""
    """Where it ran: "local", or the Dask worker's address."""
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


def check_batch(inputs, folder, jobs: int, timeout: float | None, force: bool, resume: bool = False) -> list[Path]:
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
    if (summary.exists() or summary.is_symlink()) and not (force or resume):
        raise InputError(f"already holds {SUMMARY_NAME} from an earlier batch; use --force to replace it "
                         "(or --resume to go on with it)", where)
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
              options=None, progress=None, force: bool = False, resume: bool = False) -> list[ModelResult]:
    """Run every model; returns the results in input order and writes batch-summary.json
    and batch-report.html. `options` (`shipcad.api.RunOptions`) go to every model's `run`;
    `progress` is a `shipcad.batch_progress.BatchProgress` (or None). With `resume`, models
    whose outputs are complete from the same source (`source_hash`) are not run again.
    Raises BatchStopped (after writing the summary) when stopped by SIGTERM or SIGINT."""
    jobs = default_jobs() if jobs is None else jobs
    options, paths, folder, results = prepare_batch(inputs, folder, jobs, timeout, options, force, resume)
    worker_options = replace_force(options, options.force or resume)
    pending = [r for r in results if not r.resumed]
    running: list[_Running] = []
    t0 = time.monotonic()
    tally = Tally(results, progress)
    with _StopSignals() as stop:
        try:
            while (pending or running) and stop.signum is None:
                while pending and len(running) < jobs:
                    running.append(_launch(pending.pop(0), worker_options))
                time.sleep(0.05)
                for job in list(running):
                    if not _ended(job, timeout, stop):
                        continue
                    running.remove(job)
                    job.result.worker = "local"
                    if job.result.status in GOOD:
                        write_record(Path(job.result.output), job.result, present_outputs(Path(job.result.output)))
                    tally.ended(job.result)
                tally.show(len(running))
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
            tally.close()
        write_summary(results, folder, jobs, timeout, time.monotonic() - t0, stopped_by)
    if stopped_by is not None:
        raise BatchStopped(stopped_by, results)
    return results


def prepare_batch(inputs, folder, jobs: int, timeout, options, force: bool, resume: bool):
    """What the local and the cluster batch share before any model runs: the arguments
    checked, the output folder made, one result per model with its source hash, and
    with `resume` the models already complete filled in from their records."""
    from .api import RunOptions

    options = (options or RunOptions()).check()
    paths = check_batch(inputs, folder, jobs, timeout, force, resume)
    folder = Path(folder)
    sources = [source_hash(_input_bytes(p), options) for p in paths]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot be created: {exc.strerror}", f"output {_shown(str(folder))}") from None
    results = [ModelResult(model=name, input=str(p), output=str(folder / name), folder_note=note, source_sha256=h)
               for p, (name, note), h in zip(paths, output_names(paths), sources)]
    if resume:
        for r in results:
            resume_from_record(r)
    return options, paths, folder, results


def replace_force(options, force: bool):
    from dataclasses import replace

    return replace(options, force=force)


class Tally:
    """Counts of the models as they end, for the progress display."""

    def __init__(self, results: list[ModelResult], progress):
        self.total = len(results)
        self.done = sum(1 for r in results if r.resumed)
        self.failed = 0
        self.progress = progress
        if progress:
            progress.start(self.total, self.done)

    def ended(self, r: ModelResult) -> None:
        self.done += 1
        self.failed += r.status not in GOOD
        if self.progress:
            self.progress.model_ended(r)

    def show(self, running: int) -> None:
        if self.progress:
            self.progress.update(self.done, min(running, self.total - self.done), self.failed)

    def close(self) -> None:
        if self.progress:
            self.progress.close()


def _input_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror}", f"input {_shown(str(path))}") from None


# --------------------------------------------------------------------------- records and --resume
def shipcad_version() -> str:
    from . import __version__

    return __version__


def source_hash(input_bytes: bytes, options) -> str:
    """SHA-256 of what a model's outputs are made from: the shipcad version, the options
    that shape them (not --jobs, which changes no byte, nor --force) and the input's bytes."""
    settings = json.loads(options.to_json())
    settings.pop("force", None)
    settings.get("mesh", {}).pop("jobs", None)
    digest = hashlib.sha256()
    digest.update(f"shipcad {shipcad_version()}\n".encode())
    digest.update(json.dumps(settings, sort_keys=True).encode() + b"\n")
    digest.update(input_bytes)
    return digest.hexdigest()


def run_output_names() -> tuple[str, ...]:
    """Every file a model's `run` may write."""
    from .api import REPAIR_OUTPUTS
    from .meshing import mesh_outputs

    return tuple(dict.fromkeys(REPAIR_OUTPUTS + mesh_outputs() + (MODEL_REPORT_HTML,)))


def present_outputs(model_folder: Path) -> list[str]:
    return [name for name in run_output_names() if (model_folder / name).is_file()]


def file_sha256(path: Path) -> str | None:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def write_record(model_folder: Path, r: ModelResult, names) -> None:
    """batch-record.json beside a good model's outputs: its source hash and each file's SHA-256.
    One that cannot be written is said in the model's message (--resume then runs it again)."""
    data = {"format": RECORD_FORMAT, "version": 1, "model": r.model, "source_sha256": r.source_sha256,
            "shipcad": shipcad_version(), "status": r.status, "exit_code": r.exit_code, "time_s": r.time_s,
            "files": {name: file_sha256(model_folder / name) for name in sorted(names)}}
    try:
        write_json(model_folder / RECORD_NAME, data)
    except OSError as exc:
        note = f"cannot write {RECORD_NAME}: {exc.strerror or exc}"
        r.message = f"{r.message}; {note}" if r.message else note


def resume_from_record(r: ModelResult) -> bool:
    """Fill `r` from its folder's record when the outputs there are complete and were made
    from the same source; False (and `r` untouched) when the model must run."""
    folder = Path(r.output)
    try:
        record = json.loads((folder / RECORD_NAME).read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        return False
    files = record.get("files")
    if (record.get("source_sha256") != r.source_sha256 or record.get("status") not in GOOD
            or not isinstance(files, dict) or "report.json" not in files):
        return False
    for name, digest in files.items():
        if not isinstance(name, str) or "/" in name or name.startswith(".") or file_sha256(folder / name) != digest:
            return False
    r.status, r.exit_code, r.resumed = record["status"], record.get("exit_code"), True
    r.time_s = float(record.get("time_s") or 0.0)
    r.message = "resumed: its outputs are complete, from the same input, options and shipcad version"
    _read_scores(r)
    return True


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


def _launch(result: ModelResult, options, die_with_parent: bool = False) -> _Running:
    existed = Path(result.output).exists()
    out = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    err = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    cmd = [sys.executable, "-m", "shipcad.batch", result.input, result.output, options.to_json()]
    proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=_death_signal() if die_with_parent else None)
    return _Running(result, proc, out, err, existed)


def _death_signal():
    """A function for the child to run before it starts: SIGKILL it when its parent dies
    (Linux prctl PR_SET_PDEATHSIG), so that a killed Dask worker leaves no model running."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def arm() -> None:
        prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before the signal was armed
            os._exit(137)

    return arm


class _NoStop:
    """A stop that never comes: `_stop_workers` for one child outside the batch's loop."""

    signum = None
    count = 0


def run_in_child(result: ModelResult, options, timeout: float | None, die_with_parent: bool = False,
                 cancelled=None) -> ModelResult:
    """One model in its own process (`python -m shipcad.batch`), under `timeout`, as the
    batch runs each of its models; returns `result` filled in (a Dask worker's task).
    `cancelled()` true (its batch let it go) stops the child as a stopped batch does."""
    job = _launch(result, options, die_with_parent)
    while not _ended(job, timeout, _NoStop()):
        if cancelled is not None and cancelled():
            killed, waited = _stop_workers([job], signal.SIGTERM, _NoStop())
            _finish(job, job.proc.poll(), time.monotonic() - job.start)
            result.status = "interrupted"
            result.message = "cancelled by its batch" + (f"; killed (SIGKILL) {waited:.1f} s after its SIGTERM"
                                                         if killed else "")
            _clean_up_after(job)
            break
        time.sleep(0.05)
    return job.result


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
    read_key_figures(r, report)


def read_key_figures(r: ModelResult, report: dict) -> None:
    """The web cross-sections the quality flag reads, the flag, and the peak RSS, from report.json."""
    scores = report.get("scores") or {}
    sections = scores.get("web_cross_sections_outside_openings") or scores.get("web_cross_sections") or {}
    r.web_exact, r.web_lines = _int_or_none(sections.get("exact")), _int_or_none(sections.get("cross_sections"))
    flag = report.get("quality_flag") or {}
    r.quality_flag = bool(flag["raised"]) if isinstance(flag.get("raised"), bool) else None
    # the run's process and its mesher child are alive at once: the sum of their peaks bounds the model's memory
    by_process: dict = {}
    for source in (report.get("resources") or {}, (report.get("repair") or {}).get("resources") or {}):
        for value in source.values():
            if isinstance(value, dict) and isinstance(value.get("peak_rss_mb"), (int, float)):
                who = str(value.get("process"))
                by_process[who] = max(by_process.get(who, 0.0), float(value["peak_rss_mb"]))
    r.peak_rss_mb = round(sum(by_process.values()), 1) if by_process else None


def _int_or_none(value):
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else None


def write_summary(results: list[ModelResult], folder: Path, jobs: int, timeout, total: float,
                  stopped_by: int | None = None, engine: str = "local", error: str | None = None) -> Path:
    """batch-summary.json and batch-report.html (the same form for the local and the cluster batch)."""
    from .batch_report import write_batch_report

    counts = {s: sum(1 for r in results if r.status == s) for s in STATUSES}
    data = {
        "models": [_summary_entry(r) for r in results],
        "counts": counts,
        "resumed": sum(1 for r in results if r.resumed),
        "all_ok": all(r.status in GOOD for r in results),
        "engine": engine,
        "jobs": jobs,
        "timeout_s": timeout,
        "total_time_s": round(total, 2),
        "stopped_by": signal.Signals(stopped_by).name if stopped_by else None,
        "error": error,
        "exit_code": 128 + stopped_by if stopped_by else (1 if error else batch_exit_code(results)),
        "shipcad": shipcad_version(),
    }
    path = Path(folder) / SUMMARY_NAME
    write_json(path, data)
    write_batch_report(data, Path(folder) / REPORT_NAME)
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
    resumed = [r.model for r in results if r.resumed]
    if resumed:
        lines.append(f"resumed (outputs complete from an earlier batch, not run again): {', '.join(resumed)}")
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
    from mesher.resources import collect_rarely

    from .api import RunOptions, run_model
    from .exits import OK, QUALITY_FLAG, guarded

    collect_rarely()  # a command's own process, as `shipcad run`'s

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
