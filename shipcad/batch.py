"""Many models through the whole pipeline, each in its own worker process.

    shipcad batch a.json b.json models/ -o results/ --jobs 2 --timeout 600

Every model runs `shipcad run` (repair + mesh) into results/<model stem>/, in a fresh
Python process (`python -m shipcad.batch INPUT OUTPUT ...`), so that a model that
crashes the geometry kernel (abort, segfault), hangs or exhausts memory takes only
its own run down. A model that takes longer than the timeout is killed (with its
process group). The batch ends with a summary table on stdout and
results/batch-summary.json; it exits 0 when every model is ok or flagged, else 1.

Statuses: ok (exit 0), flagged (exit 3: the quality flag, full-quad mesh written too),
bad-input (exit 2), failed (exit 1, or any other code), crashed (killed by a signal),
timeout.

Test hooks (for the tests of this module only; no effect unless set):
SHIPCAD_TEST_CRASH=<stem>[,<stem>...] makes the worker of those models call
os.abort() before any work; SHIPCAD_TEST_HANG=<stem>[,...] makes it sleep forever.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .errors import InputError
from .outputs import write_json

INPUT_SUFFIXES = (".json", ".yaml", ".yml")
SUMMARY_NAME = "batch-summary.json"
DEFAULT_TIMEOUT = 3600.0
GOOD = ("ok", "flagged")
STATUSES = ("ok", "flagged", "bad-input", "failed", "crashed", "timeout")
METRICS = ("n_elements", "eta_bar", "xi", "tau", "delta")

CRASH_HOOK = "SHIPCAD_TEST_CRASH"
HANG_HOOK = "SHIPCAD_TEST_HANG"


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
    n_elements: int | None = None
    eta_bar: float | None = None
    xi: float | None = None
    tau: float | None = None
    delta: float | None = None
    message: str = ""
    extra: dict = field(default_factory=dict)


def expand_inputs(inputs) -> list[Path]:
    """Files as given; a folder stands for the model files directly in it (sorted)."""
    out: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in INPUT_SUFFIXES)
            if not found:
                raise InputError("holds no .json or .yaml model", f"input {path}")
            out += found
        else:
            out.append(path)  # a missing file is the worker's bad input, reported in the summary
    if not out:
        raise InputError("no input given", "batch")
    return out


def _output_names(paths: list[Path]) -> list[str]:
    """One folder name per model: its stem, made unique with -2, -3... when stems repeat."""
    names, seen = [], {}
    for p in paths:
        stem = p.stem or "model"
        k = seen.get(stem, 0) + 1
        seen[stem] = k
        names.append(stem if k == 1 else f"{stem}-{k}")
    return names


class _Running:
    def __init__(self, result: ModelResult, proc: subprocess.Popen, out, err):
        self.result, self.proc, self.out, self.err = result, proc, out, err
        self.start = time.monotonic()


def run_batch(inputs, folder, jobs: int | None = None, timeout: float | None = DEFAULT_TIMEOUT,
              run_args: tuple[str, ...] = (), progress=None) -> list[ModelResult]:
    """Run every model; returns the results in input order and writes batch-summary.json."""
    jobs = default_jobs() if jobs is None else jobs
    if jobs < 1:
        raise InputError(f"--jobs {jobs} must be at least 1", "batch")
    if timeout is not None and not timeout > 0:
        raise InputError(f"--timeout {timeout:g} must be positive", "batch")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", f"output {folder}")
    paths = expand_inputs(inputs)
    folder.mkdir(parents=True, exist_ok=True)
    results = [ModelResult(model=name, input=str(p), output=str(folder / name))
               for p, name in zip(paths, _output_names(paths))]
    pending = list(results)
    running: list[_Running] = []
    t0 = time.monotonic()
    try:
        while pending or running:
            while pending and len(running) < jobs:
                running.append(_launch(pending.pop(0), run_args))
            time.sleep(0.05)
            for job in list(running):
                elapsed = time.monotonic() - job.start
                code = job.proc.poll()
                if code is None and timeout is not None and elapsed > timeout:
                    _kill(job.proc)
                    job.proc.wait()
                    _finish(job, None, elapsed)
                elif code is not None:
                    _finish(job, code, elapsed)
                else:
                    continue
                running.remove(job)
                if progress:
                    progress(f"{job.result.model}: {job.result.status} ({job.result.time_s:.1f} s)")
    finally:
        for job in running:  # interrupted: take the workers down with us
            _kill(job.proc)
            job.proc.wait()
            job.out.close()
            job.err.close()
    write_summary(results, folder, jobs, timeout, time.monotonic() - t0)
    return results


def _launch(result: ModelResult, run_args) -> _Running:
    out = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    err = tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="replace")
    cmd = [sys.executable, "-m", "shipcad.batch", result.input, result.output, *run_args]
    proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True)
    return _Running(result, proc, out, err)


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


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
        r.status, r.message = "timeout", f"killed after {elapsed:.0f} s"
    elif code == 0:
        r.status = "ok"
    elif code == 3:
        r.status = "flagged"
    elif code == 2:
        r.status = "bad-input"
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
    for key in METRICS:
        setattr(r, key, quality.get(key))


def write_summary(results: list[ModelResult], folder: Path, jobs: int, timeout, total: float) -> Path:
    counts = {s: sum(1 for r in results if r.status == s) for s in STATUSES}
    data = {
        "models": [{k: v for k, v in asdict(r).items() if k != "extra"} for r in results],
        "counts": counts,
        "all_ok": all(r.status in GOOD for r in results),
        "jobs": jobs,
        "timeout_s": timeout,
        "total_time_s": round(total, 2),
    }
    path = Path(folder) / SUMMARY_NAME
    write_json(path, data)
    return path


def summary_table(results: list[ModelResult]) -> str:
    head = ("model", "status", "time s", "|T|", "eta_bar", "xi", "tau", "delta")
    rows = [head]
    for r in results:
        rows.append((r.model, r.status, f"{r.time_s:.1f}", _fmt(r.n_elements, 0), _fmt(r.eta_bar, 1),
                     _fmt(r.xi, 1), _fmt(r.tau, 1), _fmt(r.delta, 2)))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
             for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    counts = {s: sum(1 for r in results if r.status == s) for s in STATUSES}
    lines.append(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "no models")
    for r in results:
        if r.status not in GOOD and r.message:
            lines.append(f"{r.model}: {r.status}: {r.message}")
    return "\n".join(lines)


def _fmt(value, digits: int) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}f}"


# --------------------------------------------------------------------------- the worker
def _hooked(name: str, stem: str) -> bool:
    return stem in {s.strip() for s in os.environ.get(name, "").split(",") if s.strip()}


def worker(argv: list[str]) -> int:
    """One model: `python -m shipcad.batch INPUT OUTPUT [run options...]`."""
    if len(argv) < 2:
        print("usage: python -m shipcad.batch INPUT OUTPUT [shipcad run options]", file=sys.stderr)
        return 2
    stem = Path(argv[0]).stem
    if _hooked(CRASH_HOOK, stem):  # test hook: a crash as the geometry kernel would cause
        os.abort()
    if _hooked(HANG_HOOK, stem):  # test hook: a model that never finishes
        while True:
            time.sleep(3600)
    from .cli import main

    return main(["run", argv[0], "-o", argv[1], "-q", *argv[2:]])


if __name__ == "__main__":
    sys.exit(worker(sys.argv[1:]))
