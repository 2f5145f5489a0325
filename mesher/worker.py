"""The meshing child process: ``python -m mesher.worker FD [gmsh]`` (started by `mesher.isolated`).

Loads what it is told to ahead of its job (`preload`: a worker started while the caller
still repairs), reads its job (pickled) from stdin, checks the BREP against the manifest, meshes, and
sends ``("progress", stage, fraction)``, ``("step", mesher.progress.Step)`` (a counted
step, such as the face groups done), ``("phase", name)`` and finally
``("result", MeshResult)`` (its arrays apart, `handover`) or ``("error", exception)`` through the pipe FD; then, when
the job names a folder and formats (``job["export"]``), it writes those mesh files
there and sends ``("exported", {...})`` (`export_files`). Its stdout
is /dev/null (the parent's doing): OpenCASCADE and gmsh print there.
"""
from __future__ import annotations

import os
import pickle
import signal
import sys
from multiprocessing.connection import Connection
from pathlib import Path

from .resources import die_with_parent, small_numpy_pages

PROCESS = "mesher.worker"
"""The process's name in the run's timeline (`mesher.timeline`)."""
ends_after_job = False
"""True in the meshing process itself (set by `main`): its heap may be kept out of the
garbage collector's scans for good (`read_job`, `engines.gmsh.run.keep_out_of_collections`)."""
EXIT_OUT_OF_MEMORY = 86
"""The exit code when an allocation failed (sending a message might fail too)."""
READ_AHEAD = b"A"
"""The first byte of a request on stdin to read the BREP before the job comes
(`mesher.isolated.Worker.read_ahead`): then an 8-byte little-endian length and the
request's pickle, {"brep": path, "memory_limit_mb": cap, "tolerance": the model's or
None}, and the job after it. A job's
own pickle starts otherwise (0x80, pickle's protocol 2 and later)."""


def _cap_memory(limit_mb) -> None:
    if not limit_mb:
        return
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return
    limit = int(limit_mb) * 1024 * 1024
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def vm_peak_kb(pid="self") -> int:
    """The process's peak address space (Linux; 0 where unknown)."""
    try:
        with open(f"/proc/{pid}/status", "rb") as status:
            for line in status:
                if line.startswith(b"VmPeak:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def near_cap(peak_kb: int, limit_mb) -> bool:
    return bool(limit_mb) and peak_kb >= 0.9 * int(limit_mb) * 1024


def _out_of_memory(exc: BaseException, limit_mb) -> bool:
    """An allocation failed: Python's MemoryError, OCCT's or C++'s by name, or any exception
    at the cap (gmsh turns a failed allocation into a plain Exception with an empty message)."""
    if isinstance(exc, MemoryError):
        return True
    text = f"{type(exc).__name__} {exc}"
    if any(word in text for word in ("bad_alloc", "OutOfMemory", "out of memory", "Cannot allocate memory")):
        return True
    return near_cap(vm_peak_kb(), limit_mb)


def _portable(exc: BaseException) -> BaseException:
    """The exception as the parent should see it: ours as they are, anything else
    (gmsh's plain Exception, OCCT's Standard_Failure) as a one-line MeshingError."""
    from .backends import MeshingError
    from .manifest import ManifestError

    if isinstance(exc, (MeshingError, ManifestError)):
        return exc
    return MeshingError(f"{type(exc).__name__}: {' '.join(str(exc).split())}")


class PipeProgress:
    """The engine's progress callback in the worker: ``(stage, fraction)`` and whole
    counted steps (`mesher.progress.Step`) go through the pipe to the parent."""

    def __init__(self, conn: Connection):
        self.conn = conn

    def __call__(self, stage: str, fraction: float) -> None:
        self.conn.send(("progress", stage, fraction))

    def step(self, step) -> None:
        self.conn.send(("step", step))


def run(conn: Connection, job: dict, spans: list | None = None, ahead=None, check_announced: bool = False) -> None:
    """Check, mesh, and send the result with what each step cost this process
    (`result.stats["worker"]`: seconds and memory of loading, checking, meshing, and
    what became of a reading ahead, "read_ahead": "taken", "let go" or None).
    `ahead`: the BREP read before the job came (`geometry_check.ReadAhead`), taken by
    the check where the manifest vouches for the very file read, else let go;
    `check_announced`: the parent was told already that the check's phase began."""
    from . import handover
    from .isolated import meshes_with_gmsh, resolve_backend
    from .resources import measured, return_free_memory_if_large
    from .timeline import span

    costs: dict = {}
    spans = list(spans or [])
    brep = Path(job["brep"])
    read_ahead = None if ahead is None else "taken"
    with measured("load", costs), span("mesh.load", spans, PROCESS):
        import gmsh  # noqa: F401  (mapped before the cap: loading the libraries is not meshing)

        from .geometry_check import check_brep, needs_occ, readable_text

        if ahead is not None and not (meshes_with_gmsh(job["backend"]) and ahead.usable(brep, job["manifest"])):
            ahead.discard()  # written again since it was read, or not what its writer checked
            ahead, read_ahead = None, "let go"
        # read once, for this and for the check (None: the check says why)
        text = ahead.text if ahead is not None else readable_text(brep)
        occ = needs_occ(brep, job["manifest"], text)
        if occ:  # a BREP its writer did not check: BRepCheck_Analyzer, through OCP
            import OCP.BRepTools  # noqa: F401
    _cap_memory(job["memory_limit_mb"])
    options = job["options"]
    if job["progress"]:
        options.progress = PipeProgress(conn)
    if not check_announced:
        conn.send(("phase", "check"))
    with measured("check", costs):  # its spans: the check's, and gmsh's reading beside it for a gmsh engine
        validity = check_brep(brep, job["manifest"], keep_gmsh_model=meshes_with_gmsh(job["backend"]),
                              spans=spans, text=text, ahead=ahead)
    if ahead is not None:
        ahead.discard()  # its text, records and measures: held by the caller's frame too, let go as the text is
    del ahead
    del text
    return_free_memory_if_large()  # what the check's text walk held (0.9 GB on the 30 x 30 grid once), before meshing
    conn.send(("phase", "mesh"))
    with measured("mesh", costs), span("mesh.mesh", spans, PROCESS):
        result = resolve_backend(job["backend"])(brep, job["manifest"], options)
    return_free_memory_if_large()  # the engine's model, freed: not resident while this process exports
    result.stats["worker"] = {**costs, "occ_loaded": occ, "validity": validity, "read_ahead": read_ahead,
                              "modules": len(sys.modules)}
    result.stats["timeline"] = spans + list(result.stats.get("timeline") or [])
    handover.send(conn, "result", result)
    if job.get("export"):  # the files the caller left to this process, written while it scores
        folder, formats = job["export"]
        conn.send(("exported", export_files(result.mesh, Path(folder), formats)))


def export_files(mesh, folder: Path, formats) -> dict:
    """mesh.<format> for each format into `folder`: {"costs": name -> seconds and memory,
    "spans": timeline spans, "error": None, or (file, format, reason) of the first file
    that could not be written (the files after it are not tried)}."""
    from . import export
    from .resources import measured
    from .timeline import span

    costs: dict = {}
    spans: list = []
    with export.numbers_shared(mesh.nodes):  # the node coordinates' texts, for every file that prints them
        for fmt in formats:
            name = f"mesh.{fmt}"
            try:
                with measured(f"export.{name}", costs), span(f"export.{name}", spans, PROCESS):
                    export.write(mesh, folder / name, fmt=fmt)
            except export.WriteError as exc:
                return {"costs": costs, "spans": spans, "error": (name, exc.format, exc.reason)}
            except MemoryError:
                raise
            except Exception as exc:  # noqa: BLE001 - a writer's refusal (ids too large for Nastran), named
                return {"costs": costs, "spans": spans, "error": (name, fmt, f"{type(exc).__name__}: {exc}")}
            costs[f"export.{name}"]["process"] = PROCESS
    return {"costs": costs, "spans": spans, "error": None}


def preload(names: list[str]) -> None:
    """Load what the job will need while it has not come yet (a worker started ahead of
    its job, `mesher.isolated.start_worker`): "gmsh", the gmsh engines' libraries."""
    if "gmsh" in names:
        import gmsh  # noqa: F401

        from . import geometry_check  # noqa: F401
        from .engines import gmsh as gmsh_engines  # noqa: F401


def started_spans(*marks: tuple[float, float], ahead: tuple | None = None) -> list:
    """The worker's start (interpreter and imports, from the process's start to `main`),
    its preloading and its wait for the job, as timeline spans: `marks` are (clock, CPU)
    at `main`, after the preloading and once the job is read. `ahead`: where the BREP was
    read before the job came (`read_ahead_then_job`), (clock, CPU) when the request came
    and when the reading ended, and the reading's own spans: the wait is then the time
    before the request, and any after the reading until the job."""
    from .timeline import process_started

    began = process_started()
    (entered, entered_cpu), (loaded, loaded_cpu), (job_read, job_read_cpu) = marks
    spans = [("mesh.start", PROCESS, began, entered, entered_cpu)] if began is not None else []
    spans.append(("mesh.preload", PROCESS, entered, loaded, loaded_cpu - entered_cpu))
    if ahead is None:
        return spans + [("mesh.wait_for_job", PROCESS, loaded, job_read, job_read_cpu - loaded_cpu)]
    (asked, asked_cpu), (read, read_cpu), reading = ahead
    spans.append(("mesh.wait_for_job", PROCESS, loaded, asked, asked_cpu - loaded_cpu))
    spans += reading
    if job_read > read:
        spans.append(("mesh.wait_for_job", PROCESS, read, job_read, max(0.0, job_read_cpu - read_cpu)))
    return spans


def read_job(stream, first: bytes = b"") -> dict:
    """The pickled job, unpickled with the garbage collector off and its objects kept
    out of later full scans (gc.freeze): a large manifest is millions of objects, and
    each quarter more of them made a full scan of all (15 x 15 grid: 0.36 -> 0.12 s
    CPU to unpickle its manifest). This process ends after its job. `first`: the
    stream's first byte, read already."""
    import gc

    data = first + stream.read()
    gc.disable()
    try:
        return pickle.loads(data)
    finally:
        gc.freeze()
        gc.enable()


def read_ahead_then_job(stream, conn: Connection) -> tuple:
    """After a read-ahead request (`READ_AHEAD`, its first byte read already): the BREP
    read (`geometry_check.read_ahead`, under the request's memory cap) while a thread
    reads the job as it comes, and tells the parent the check's phase has begun once it
    has it, so that the parent's watchdog times a reading still going on. Returns the
    job, the `ReadAhead`, and the marks and spans for `started_spans(ahead=)`."""
    import threading

    from .geometry_check import read_ahead
    from .timeline import clock, process_cpu

    asked = clock(), process_cpu()
    size = int.from_bytes(stream.read(8), "little")
    request = pickle.loads(stream.read(size))
    _cap_memory(request.get("memory_limit_mb"))
    got: dict = {}

    def take_job() -> None:
        try:
            got["job"] = read_job(stream)
            got["read"] = clock(), process_cpu()
            conn.send(("phase", "check"))
        except BaseException as exc:  # noqa: BLE001 - raised in the main thread
            got["error"] = exc

    reader = threading.Thread(target=take_job, name="job", daemon=True)
    reader.start()
    reading: list = []
    try:
        ahead = read_ahead(Path(request["brep"]), reading, request.get("tolerance"))
        read = clock(), process_cpu()
    finally:
        reader.join()  # its message to the parent sent before this thread sends any
    if "error" in got:
        ahead.discard()
        raise got["error"]
    return got["job"], ahead, got["read"], (asked, read, reading)


def main(argv: list[str]) -> int:
    from .timeline import clock, process_cpu

    global ends_after_job
    entered = clock(), process_cpu()
    ends_after_job = True
    die_with_parent()
    small_numpy_pages()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides, and kills this process
    conn = Connection(int(argv[0]), readable=False)
    job = {}
    try:
        preload(argv[1:])
        loaded = clock(), process_cpu()
        stream = sys.stdin.buffer
        first = stream.read(1)
        if first == READ_AHEAD:
            job, ahead, job_read, marks = read_ahead_then_job(stream, conn)
            spans = started_spans(entered, loaded, job_read, ahead=marks)
        else:
            job, ahead = read_job(stream, first), None
            spans = started_spans(entered, loaded, (clock(), process_cpu()))
        sys.path[:] = job["sys_path"]
        run(conn, job, spans, ahead, check_announced=ahead is not None)
    except BaseException as exc:  # noqa: BLE001 - everything goes to the parent
        if _out_of_memory(exc, job.get("memory_limit_mb")):
            os._exit(EXIT_OUT_OF_MEMORY)
        try:
            conn.send(("error", _portable(exc)))
        except BaseException:  # noqa: BLE001
            os._exit(1)
    finally:
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
