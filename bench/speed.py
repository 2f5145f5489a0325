"""Speed and memory of the whole pipeline, run the way a user runs it (issue 10).

    python bench/speed.py [--only G1,deck_panel,grid_15x15] [--grids 15,30|none]
                          [--repeat N] [--jobs 1,2] [--dirty] [--timeout S]
                          [--json bench/speed.json] [-- EXTRA shipcad run OPTIONS]

Each model goes through `python -m shipcad run IN -o OUT --force -q` in a subprocess:
G1, G2, W1 from ../shared/reference/ (skipped when absent), fixtures/*.json (the
*_dirty twins with --dirty) and generated grids `grid_structure(n, n)`. Per run:

- wall time, around the subprocess;
- CPU time: user + sys of the subprocess and every descendant it reaped (the mesher
  worker `python -m mesher.worker` included), from `os.wait4` on the child;
- peak memory: the largest sum of RSS over the live process tree (sampled every
  50 ms from /proc; shared pages count once per process, as `ps` shows them; the
  table's "peak MiB"), the same sum with PSS (shared pages split; every 200 ms), and
  the largest single process's max RSS (`ru_maxrss` from `os.wait4`: max over the
  child and its reaped descendants, not a sum, as /usr/bin/time -v reports it; the
  table's "proc MiB"; Linux counts in it the RSS of the forking parent at fork time, a
  few tens of MB for this script); the sampled peak RSS of each process kind too
  (shipcad, mesher.worker). Memory is in MiB (2**20 bytes, as the kernel counts it):
  1 GB (10**9 bytes) is 953.7 MiB;
- stage times from the outputs: repair-report.json `timings_s` (repair, fuse, ...),
  report.json `timings_s` (mesh, score, fullquad, export) and its `backend_stats`
  time_* keys; plates, faces and elements (|T| = quads + trias).

- the cost of each stage in the process that ran it, from the reports' `resources`
  (seconds and peak RSS: loading OCP for the repair, the repair, writing its files, the
  mesher worker's loading, BREP check and meshing, scoring, exports): a second table.

Also the import cost: `python -c "import shipcad.cli"`, `python -m shipcad --help` and
`shipcad validate` on deck_panel. Our modules are compiled to bytecode first, as an
installed copy has them (`compile_bytecode`; --no-bytecode leaves them as they are).
Medians over --repeat runs. Prints a table and the scaling ratios of the grids
(time, CPU and memory of the larger grid over the smaller, beside the plate ratio:
the goal is <= 4.5x for a 4x model) with the fastest-growing stages, by their wall
time and by the CPU of their steps in the timeline (a step's wall time counts the
processes beside it on the two cores, and so grows with how much of the run overlaps
it; its CPU is its own work), and writes --json (bench/*.json is gitignored).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fixtures.generators import grid_structure  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference"
REFERENCE_MODELS = ("G1", "G2", "W1")
DEFAULT_GRIDS = "15,30"
SAMPLE_INTERVAL_S = 0.05  # the sampler costs ~3% of a core at this rate
PSS_EVERY = 4  # smaps_rollup costs ~15 ms per GB mapped: every 200 ms only
PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")
MB = 1024 * 1024
OK_EXIT_CODES = (0, 3)  # 3: quality flag raised, every output still written


class BenchError(Exception):
    """A bad option or an unusable environment: one line, exit code 2."""


# --------------------------------------------------------------------------- cases
def reference_cases():
    for name in REFERENCE_MODELS:
        path = REFERENCE / f"{name}.json"
        if path.exists():
            yield name, path


def fixture_cases(dirty: bool):
    for path in sorted((ROOT / "fixtures").glob("*.json")):
        if path.stem.endswith("_dirty") and not dirty:
            continue
        yield path.stem, path


def parse_grids(text: str) -> list[int]:
    if text.strip().lower() in ("", "none", "0"):
        return []
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise BenchError(f"--grids {text!r}: expected sizes like 15,30 or 'none'") from None
    if any(n < 1 for n in sizes):
        raise BenchError(f"--grids {text!r}: sizes must be >= 1")
    return sorted(set(sizes))


def grid_cases(sizes: list[int], folder: Path):
    for n in sizes:
        path = folder / f"grid_{n}x{n}.json"
        path.write_text(json.dumps(grid_structure(n, n)))
        yield f"grid_{n}x{n}", path


def select(cases, only: set[str] | None):
    chosen = [(name, path) for name, path in cases if only is None or name in only]
    if only is not None:
        missing = only - {name for name, _ in chosen}
        if missing:
            raise BenchError(f"--only: no model named {', '.join(sorted(missing))} "
                             f"(reference models need ../shared/reference/; grids need --grids)")
    return chosen


# --------------------------------------------------------------------------- measuring
def process_table() -> dict[int, tuple[int, int, str]]:
    """pid -> (parent pid, RSS bytes, short command) for every process /proc shows."""
    table = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as fh:
                stat = fh.read().decode(errors="replace")
            # the command may hold spaces and parentheses: the fields follow the last ')'
            fields = stat[stat.rindex(")") + 2:].split()
            table[int(entry.name)] = (int(fields[1]), int(fields[21]) * PAGE_BYTES, "")
        except (OSError, ValueError, IndexError):
            continue  # the process ended while we looked
    return table


def command_kind(pid: int) -> str:
    """'shipcad', 'mesher.worker', ...: the module a python process runs, else its name."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = [a.decode(errors="replace") for a in fh.read().split(b"\0") if a]
    except OSError:
        return "?"
    if "-m" in argv[:-1]:
        return argv[argv.index("-m") + 1]
    if "-c" in argv[:-1]:
        return "python -c"
    return Path(argv[0]).name if argv else "?"


def pss_bytes(pid: int) -> int:
    """Proportional set size: shared pages split between the processes that map them."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return 0


class TreeSampler(threading.Thread):
    """Samples the RSS of `root` and all its descendants until stopped."""

    def __init__(self, root: int):
        super().__init__(daemon=True)
        self.root = root
        self.peak_tree_bytes = 0
        self.peak_tree_pss_bytes = 0
        self.peak_by_pid: dict[int, int] = {}
        self.kind_by_pid: dict[int, str] = {}
        self.samples = 0
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.is_set():
            self.sample()
            self._stop_event.wait(SAMPLE_INTERVAL_S)

    def sample(self) -> None:
        table = process_table()
        children: dict[int, list[int]] = {}
        for pid, (ppid, _, _) in table.items():
            children.setdefault(ppid, []).append(pid)
        tree, todo = [], [self.root]
        while todo:
            pid = todo.pop()
            if pid in table:
                tree.append(pid)
                todo.extend(children.get(pid, ()))
        total = 0
        for pid in tree:
            rss = table[pid][1]
            total += rss
            # read every time: a child seen between fork and exec still shows its parent's command
            kind = command_kind(pid)
            if kind != "?" or pid not in self.kind_by_pid:
                self.kind_by_pid[pid] = kind
            self.peak_by_pid[pid] = max(self.peak_by_pid.get(pid, 0), rss)
        self.peak_tree_bytes = max(self.peak_tree_bytes, total)
        if self.samples % PSS_EVERY == 0:
            self.peak_tree_pss_bytes = max(self.peak_tree_pss_bytes, sum(pss_bytes(pid) for pid in tree))
        self.samples += 1

    def stop(self) -> None:
        self._stop_event.set()
        self.join()

    def peak_by_kind_mb(self) -> dict[str, float]:
        peaks: dict[str, float] = {}
        for pid, rss in self.peak_by_pid.items():
            kind = self.kind_by_pid.get(pid, "?")
            peaks[kind] = max(peaks.get(kind, 0.0), round(rss / MB, 1))
        return dict(sorted(peaks.items()))


def kill_tree(pid: int) -> None:
    try:
        os.killpg(pid, 9)
    except ProcessLookupError:
        pass  # it ended just in time


def measure(argv: list[str], log: Path, timeout: float | None = None, cwd: Path = ROOT) -> dict:
    """Run `argv` in `cwd` (stdout and stderr to `log`); wall, CPU and memory of its process tree."""
    with open(log, "wb") as out:
        t0 = time.perf_counter()
        # its own session, so a timeout can end the whole tree (the mesher worker too)
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, cwd=cwd, start_new_session=True)
        sampler = TreeSampler(proc.pid)
        sampler.start()
        timer = threading.Timer(timeout, kill_tree, (proc.pid,)) if timeout else None
        if timer:
            timer.start()
        try:
            # wait4, not Popen.wait: it gives this child's rusage (its reaped descendants
            # included), where RUSAGE_CHILDREN's ru_maxrss is the max over every child so far
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            if timer:
                timer.cancel()
        wall = time.perf_counter() - t0
        sampler.stop()
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "exit_code": proc.returncode,
        "wall_s": round(wall, 3),
        "cpu_s": round(usage.ru_utime + usage.ru_stime, 3),
        "user_s": round(usage.ru_utime, 3),
        "sys_s": round(usage.ru_stime, 3),
        "peak_tree_mb": round(sampler.peak_tree_bytes / MB, 1),
        "peak_tree_pss_mb": round(sampler.peak_tree_pss_bytes / MB, 1),
        "max_process_rss_mb": round(usage.ru_maxrss * 1024 / MB, 1),  # ru_maxrss is in KiB on Linux
        "peak_by_process_mb": sampler.peak_by_kind_mb(),
        "memory_samples": sampler.samples,
        "timed_out": bool(timeout) and proc.returncode == -9,
    }


def last_line(log: Path) -> str:
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1] if lines else ""


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def outputs_figures(folder: Path) -> dict:
    """Counts and stage times from repair-report.json and report.json in `folder`."""
    repair = read_json(folder / "repair-report.json")
    mesh = read_json(folder / "report.json")
    counts = mesh.get("counts", {})
    backend_times = {k: v for k, v in (mesh.get("backend_stats") or {}).items()
                     if k.startswith("time_") and isinstance(v, (int, float))}
    return {
        "plates": repair.get("counts", {}).get("input", {}).get("plates"),
        "faces": repair.get("counts", {}).get("output", {}).get("faces"),
        "elements": counts["quads"] + counts["trias"] if counts else None,
        "quads": counts.get("quads"), "trias": counts.get("trias"), "beams": counts.get("beams"),
        "nodes": counts.get("nodes"),
        "backend": mesh.get("backend"),
        "quality_flag": (mesh.get("quality_flag") or {}).get("raised"),
        "repair_timings_s": repair.get("timings_s", {}),
        "mesh_timings_s": mesh.get("timings_s", {}),
        "backend_times_s": backend_times,
        "resources": {**repair.get("resources", {}), **mesh.get("resources", {})},
        "timeline": mesh.get("timeline") or [],
    }


def run_once(name: str, path: Path, jobs: int | None, extra: list[str], work: Path,
             timeout: float | None) -> dict:
    out = work / f"{name}-out"
    argv = [sys.executable, "-m", "shipcad", "run", str(path), "-o", str(out), "--force", "-q", *extra]
    if jobs is not None:
        argv += ["--jobs", str(jobs)]
    log = work / f"{name}.log"
    run = measure(argv, log, timeout)
    run.update(outputs_figures(out) if run["exit_code"] in OK_EXIT_CODES else {})
    if run.get("timeline"):  # numbers, so that --repeat gives their medians
        run["timeline_split"] = {title: {"wall_s": round(v[0], 3), "cpu_s": round(v[1], 3)}
                                 for title, v in timeline_split(run).items() if v is not None}
        run["timeline_end_s"] = max(span["end_s"] for span in run["timeline"])
    if run["exit_code"] not in OK_EXIT_CODES:
        run["error"] = "timed out" if run["timed_out"] else last_line(log)
    return run


def import_cost(repeat: int, work: Path) -> dict:
    probes = {
        "import shipcad.cli": [sys.executable, "-c", "import shipcad.cli"],
        "shipcad --help": [sys.executable, "-m", "shipcad", "--help"],
        "shipcad validate": [sys.executable, "-m", "shipcad", "validate", str(ROOT / "fixtures" / "deck_panel.json"),
                             "-q"],
    }
    return {label: median_of([measure(argv, work / "import.log") for _ in range(repeat)])
            for label, argv in probes.items()}


# --------------------------------------------------------------------------- summarising
def median_of(runs: list[dict]) -> dict:
    """Medians of every number (nested dicts too) over runs; other values from the last run."""
    if len(runs) == 1:
        return dict(runs[0], runs=1)
    merged: dict = {}
    for key in runs[-1]:
        values = [r[key] for r in runs if key in r]
        if key == "exit_code":
            merged[key] = max(values)  # 3 (quality flag) if any run raised it
        elif isinstance(values[-1], bool):
            merged[key] = values[-1]
        elif isinstance(values[-1], (int, float)) and all(isinstance(v, (int, float)) for v in values):
            merged[key] = round(statistics.median(values), 4)
        elif isinstance(values[-1], dict):
            merged[key] = median_of([v for v in values if isinstance(v, dict)])
            merged[key].pop("runs", None)
        else:
            merged[key] = values[-1]
    merged["runs"] = len(runs)
    return merged


COLUMNS = (  # header, width, value
    ("model", 16, lambda r: r["model"]),
    ("jobs", 5, lambda r: "-" if r["jobs"] is None else r["jobs"]),
    ("plates", 7, lambda r: r.get("plates")),
    ("faces", 7, lambda r: r.get("faces")),
    ("|T|", 8, lambda r: r.get("elements")),
    ("wall s", 8, lambda r: r.get("wall_s")),
    ("CPU s", 8, lambda r: r.get("cpu_s")),
    ("peak MiB", 9, lambda r: r.get("peak_tree_mb")),
    ("proc MiB", 9, lambda r: r.get("max_process_rss_mb")),
    ("repair s", 9, lambda r: r.get("repair_timings_s", {}).get("total")),
    ("fuse s", 7, lambda r: r.get("repair_timings_s", {}).get("fuse")),
    ("mesh s", 7, lambda r: r.get("mesh_timings_s", {}).get("mesh")),
    ("score s", 8, lambda r: r.get("mesh_timings_s", {}).get("score")),
    ("export s", 9, lambda r: r.get("mesh_timings_s", {}).get("export")),
)


def cell(value, width: int) -> str:
    if value is None:
        text = "-"
    elif isinstance(value, float):
        text = f"{value:.2f}" if value < 100 else f"{value:.0f}"
    else:
        text = str(value)
    return text.rjust(width) if width != COLUMNS[0][1] else text.ljust(width)


def header() -> str:
    return "".join(cell(title, width) for title, width, _ in COLUMNS)


def row_line(row: dict) -> str:
    line = "".join(cell(value(row), width) for _, width, value in COLUMNS)
    if row.get("error"):
        line += f"   exit {row['exit_code']}: {row['error'][:120]}"
    elif row.get("quality_flag"):
        line += "   (quality flag)"
    return line


RESOURCE_STAGES = (  # header, the reports' `resources` keys summed
    ("load OCP", ("repair.load",)),
    ("repair", ("repair",)),
    ("write", ("write.geometry.brep", "write.geometry.step", "write.manifest.json")),
    ("mesher load", ("mesh.load",)),
    ("check", ("mesh.check",)),
    ("mesh", ("mesh.mesh",)),
    ("score", ("score",)),
    ("export", ("export.mesh.msh", "export.mesh.vtu", "export.mesh.bdf", "export.mesh.inp")),
)
"""The stages of the cost table: seconds, and the peak RSS (MiB) of the process that ran
the stage when it ended (shipcad, or the mesher worker for its load, check and mesh)."""


def stage_costs(row: dict) -> dict[str, tuple[float, float] | None]:
    costs = row.get("resources") or {}
    out = {}
    for title, keys in RESOURCE_STAGES:
        found = [costs[k] for k in keys if isinstance(costs.get(k), dict)]
        out[title] = (sum(c.get("seconds", 0.0) for c in found), max(c.get("peak_rss_mb", 0.0) for c in found)) \
            if found else None
    return out


def resources_lines(rows: list[dict]) -> list[str]:
    """Per model and stage: seconds / peak RSS MiB of the process running it."""
    width = 15
    lines = ["stage costs: seconds / peak RSS MiB of the process running the stage",
             "".join(cell(t, w) for t, w in (("model", 16), ("jobs", 5))) + "".join(
                 title.rjust(width) for title, _ in RESOURCE_STAGES)]
    for row in rows:
        line = cell(row["model"], 16) + cell("-" if row["jobs"] is None else row["jobs"], 5)
        for title, _ in RESOURCE_STAGES:
            value = stage_costs(row)[title]
            line += ("-" if value is None else f"{value[0]:.2f}/{value[1]:.0f}").rjust(width)
        lines.append(line)
    return lines


TIMELINE_STEPS = (  # header, the timeline's steps summed (report.json `timeline`), in the order they run
    ("startup", ("startup",)),
    ("read", ("read",)),
    ("OCP", ("repair.load",)),
    ("repair", ("repair",)),
    ("geometry", ("write.geometry.brep", "write.geometry.step", "write.manifest.json", "write.repair-report.json")),
    ("w.start", ("mesh.start", "mesh.preload")),
    ("w.check", ("mesh.check",)),
    ("w.import", ("mesh.import",)),
    ("w.plan+1d", ("mesh.constraints", "mesh.1d")),
    ("w.2d", ("mesh.2d", "mesh.1d_2d")),
    ("w.extract", ("mesh.extract",)),
    ("score", ("score", "quality")),
    ("exports", ("export.mesh.msh", "export.mesh.vtu", "export.mesh.bdf", "export.mesh.inp")),
    ("html", ("write.report.html",)),
)
"""The steps of the timeline table: wall seconds / CPU seconds of each (w.*: the meshing
worker; "exports": whichever process wrote them); the CPU of the face groups (w.2d) is
their children's, summed."""


def timeline_split(row: dict) -> dict[str, tuple[float, float] | None]:
    spans = row.get("timeline") or []
    out = {}
    for title, steps in TIMELINE_STEPS:
        found = [s for s in spans if s["step"] in steps]
        if not found:
            out[title] = None
            continue
        cpu = sum(s["cpu_s"] for s in found)
        if title == "w.2d":
            cpu += sum(s["cpu_s"] for s in spans if s["step"].startswith("mesh.2d.group "))
        out[title] = (sum(s["wall_s"] for s in found), cpu)
    return out


def timeline_lines(rows: list[dict]) -> list[str]:
    """Per model and jobs: wall / CPU s of each step of the run's timeline, and when the
    last one ended (the run's span as the timeline sees it; the rest of the wall time is
    the interpreter's exit and the folder's swap); medians over the runs."""
    width = 11
    lines = ["timeline: wall / CPU s per step (report.json `timeline`; w.* the meshing worker, w.2d CPU with its "
             "face groups' children)",
             "".join(cell(t, w) for t, w in (("model", 16), ("jobs", 5))) + "".join(
                 title.rjust(width) for title, _ in TIMELINE_STEPS) + "end s".rjust(8)]
    for row in rows:
        line = cell(row["model"], 16) + cell("-" if row["jobs"] is None else row["jobs"], 5)
        split = row.get("timeline_split") or {}
        for title, _ in TIMELINE_STEPS:
            value = split.get(title)
            line += ("-" if value is None else f"{value['wall_s']:.2f}/{value['cpu_s']:.2f}").rjust(width)
        line += cell(row.get("timeline_end_s"), 8)
        lines.append(line)
    return lines


def ratio(big, small):
    if not isinstance(big, (int, float)) or not isinstance(small, (int, float)) or small <= 0:
        return None
    return round(big / small, 2)


def stage_times(row: dict) -> dict[str, float]:
    times = {f"repair.{k}": v for k, v in row.get("repair_timings_s", {}).items()}
    times.update({f"mesh.{k}": v for k, v in row.get("mesh_timings_s", {}).items()})
    times.update({f"backend.{k}": v for k, v in row.get("backend_times_s", {}).items()})
    return times


HOLDING_STEPS = {"repair", "mesh", "mesh.mesh", "mesh.wait_for_job"}
"""Timeline steps that hold others of their process ("repair" holds "repair.fuse",
"mesh.mesh" the meshing's steps) or wait on another process."""


def stage_cpu(row: dict) -> dict[str, float]:
    """CPU seconds of each step of the run's timeline, summed over its spans (the face
    groups' spans as one step, "mesh.2d.groups"), the steps holding others left out
    (`HOLDING_STEPS`). A step's wall time also counts the processes it shared the two
    cores with, and so grows with how much of the run overlapped it; its CPU time is
    its own work."""
    out: dict[str, float] = {}
    for span in row.get("timeline") or []:
        if span["step"] in HOLDING_STEPS:
            continue
        name = "mesh.2d.groups" if span["step"].startswith("mesh.2d.group ") else span["step"]
        out[name] = out.get(name, 0.0) + span["cpu_s"]
    return out


def scaling(rows: list[dict]) -> list[dict]:
    """Each larger grid against the smallest one, per jobs value."""
    results = []
    for jobs in sorted({r["jobs"] for r in rows}, key=lambda j: -1 if j is None else j):
        grids = [r for r in rows if r["jobs"] == jobs and r.get("grid") and not r.get("error")]
        grids.sort(key=lambda r: r["grid"])
        for big in grids[1:]:
            small = grids[0]
            small_stages, small_cpu = stage_times(small), stage_cpu(small)
            results.append({
                "big": big["model"], "small": small["model"], "jobs": jobs,
                "plates": ratio(big.get("plates"), small.get("plates")),
                "elements": ratio(big.get("elements"), small.get("elements")),
                "wall": ratio(big["wall_s"], small["wall_s"]),
                "cpu": ratio(big["cpu_s"], small["cpu_s"]),
                "peak_memory": ratio(big["peak_tree_mb"], small["peak_tree_mb"]),
                "stages": {k: ratio(v, small_stages.get(k)) for k, v in stage_times(big).items()
                           if ratio(v, small_stages.get(k)) is not None},
                "stages_over_half_a_second": sorted(k for k, v in stage_times(big).items() if v >= 0.5),
                "stages_cpu": {k: ratio(v, small_cpu.get(k)) for k, v in stage_cpu(big).items()
                               if v >= 0.5 and ratio(v, small_cpu.get(k)) is not None},
            })
    return results


def scaling_lines(result: dict) -> list[str]:
    jobs = "" if result["jobs"] is None else f" (--jobs {result['jobs']})"
    lines = [f"scaling {result['big']} / {result['small']}{jobs}: plates x{result['plates']}, "
             f"elements x{result['elements']} -> wall x{result['wall']}, CPU x{result['cpu']}, "
             f"peak memory x{result['peak_memory']} (goal: <= 4.5x for a 4x model)"]
    worst = sorted(((k, v) for k, v in result["stages"].items() if k in result["stages_over_half_a_second"]),
                   key=lambda kv: -kv[1])[:6]
    if worst:
        lines.append("  fastest-growing stages (wall): " + ", ".join(f"{k} x{v}" for k, v in worst))
    by_cpu = sorted(result.get("stages_cpu", {}).items(), key=lambda kv: (-kv[1], kv[0]))[:6]
    if by_cpu:
        lines.append("  fastest-growing steps by CPU (their own work; wall counts the processes beside them): "
                     + ", ".join(f"{k} x{v}" for k, v in by_cpu))
    return lines


# --------------------------------------------------------------------------- main
def run_accepts_jobs() -> bool:
    help_text = subprocess.run([sys.executable, "-m", "shipcad", "run", "--help"], cwd=ROOT,
                               capture_output=True, text=True).stdout
    return "--jobs" in help_text


def parse_jobs(text: str | None) -> list[int | None]:
    if text is None:
        return [None]
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise BenchError(f"--jobs {text!r}: expected numbers like 1,2") from None
    if not values or any(v < 1 for v in values):
        raise BenchError(f"--jobs {text!r}: expected numbers >= 1 like 1,2")
    if not run_accepts_jobs():
        raise BenchError("--jobs: `shipcad run` has no --jobs option yet (parallel meshing, "
                         "issue 10 item 1); run without --jobs")
    return values


def environment() -> dict:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "commit": commit.stdout.strip() or None,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average_start": [round(x, 2) for x in os.getloadavg()],
        "memory_method": "peak_tree_mb ('peak MiB', 2**20 bytes, as every *_mb here): max over 50 ms samples of the summed RSS (/proc/PID/stat) "
                         "of the shipcad process and its descendants; peak_tree_pss_mb: the same with PSS "
                         "(/proc/PID/smaps_rollup, every 200 ms); max_process_rss_mb ('proc MiB'): ru_maxrss "
                         "from os.wait4, the largest single process (what /usr/bin/time -v reports)",
        "cpu_method": "user + sys from os.wait4 on the shipcad process (its reaped descendants included)",
    }


PACKAGES = ("shipcad", "mesher", "metrics")


def compile_bytecode() -> str:
    """Our packages' modules compiled to bytecode (their __pycache__, as pip compiles an
    installed wheel and as Python caches an editable install on its first run), so that
    the runs time what a user's installed copy does rather than compiling every module
    in every process: where PYTHONDONTWRITEBYTECODE is set (this bench's machines), no
    run writes it, and G1 took 0.3 s longer (4.15 s against 3.84 s, medians of six
    alternated runs). Returns how the runs found them ("compiled", or "not compiled"
    where a package's folder is not writable)."""
    import compileall

    try:
        done = all(compileall.compile_dir(str(ROOT / name), quiet=1) for name in PACKAGES)
    except OSError:  # a folder it cannot write to
        done = False
    return "compiled" if done else "not compiled"


def write_json(path: Path, document: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=1) + "\n")
    tmp.replace(path)


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     epilog="options after `--` go to every `shipcad run`")
    parser.add_argument("--only", default=None, help="comma-separated model names (G1, deck_panel, grid_15x15)")
    parser.add_argument("--grids", default=DEFAULT_GRIDS, help="grid sizes n for n x n grids, or 'none'")
    parser.add_argument("--repeat", type=int, default=1, help="runs per model; medians are reported")
    parser.add_argument("--jobs", default=None, help="comma-separated --jobs values for `shipcad run`")
    parser.add_argument("--dirty", action="store_true", help="the fixtures' *_dirty twins too")
    parser.add_argument("--timeout", type=float, default=None, help="seconds per run before it is killed")
    parser.add_argument("--no-imports", action="store_true", help="skip the import-cost probes")
    parser.add_argument("--no-bytecode", action="store_true",
                        help="do not compile our modules first (where PYTHONDONTWRITEBYTECODE is set, every "
                             "process then compiles them: not what an installed copy does)")
    parser.add_argument("--json", default=str(ROOT / "bench" / "speed.json"), help="where to write the results")
    if "--" in argv:
        cut = argv.index("--")
        args, extra = parser.parse_args(argv[:cut]), argv[cut + 1:]
    else:
        args, extra = parser.parse_args(argv), []
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    return args, extra


def main(argv=None) -> int:
    args, extra = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        jobs_values = parse_jobs(args.jobs)
        grids = parse_grids(args.grids)
        only = {name.strip() for name in args.only.split(",") if name.strip()} if args.only else None
    except BenchError as exc:
        print(f"bench/speed.py: {exc}", file=sys.stderr)
        return 2
    document = {"environment": environment(), "shipcad_run_extra": extra}
    document["environment"]["bytecode"] = "not compiled first" if args.no_bytecode else compile_bytecode()
    print(f"our modules' bytecode: {document['environment']['bytecode']}", flush=True)
    with tempfile.TemporaryDirectory(prefix="shipcad-speed-") as tmp:
        work = Path(tmp)
        if only is not None:  # generate only the grids asked for
            grids = [n for n in grids if f"grid_{n}x{n}" in only]
        generated = {f"grid_{n}x{n}": n for n in grids}
        try:
            cases = select([*reference_cases(), *fixture_cases(args.dirty), *grid_cases(grids, work)], only)
        except BenchError as exc:
            print(f"bench/speed.py: {exc}", file=sys.stderr)
            return 2
        if not args.no_imports:
            document["imports"] = import_cost(args.repeat, work)
            for label, figures in document["imports"].items():
                print(f"{label:<20} wall {figures['wall_s']:.2f} s, CPU {figures['cpu_s']:.2f} s, "
                      f"peak {figures['peak_tree_mb']:.0f} MiB", flush=True)
        print(header())
        print("-" * len(header()), flush=True)
        rows = []
        for name, path in cases:
            for jobs in jobs_values:
                runs = [run_once(name, path, jobs, extra, work, args.timeout) for _ in range(args.repeat)]
                good = [r for r in runs if r["exit_code"] in OK_EXIT_CODES]
                row = {"model": name, "jobs": jobs, "input": str(path), **median_of(good or runs[-1:])}
                if name in generated:  # not the grid_4x4 fixture: scaling compares generated grids only
                    row["grid"] = generated[name]
                rows.append(row)
                print(row_line(row), flush=True)
                document["models"] = rows
                write_json(Path(args.json), document)  # partial results survive an interrupted run
    for line in resources_lines(rows):
        print(line)
    for line in timeline_lines(rows):
        print(line)
    document["scaling"] = scaling(rows)
    for result in document["scaling"]:
        for line in scaling_lines(result):
            print(line)
    document["environment"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    document["models"] = rows
    write_json(Path(args.json), document)
    print(f"-> {args.json}")
    return 1 if any(r.get("error") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
