"""Meshing in a child process, so that the native libraries cannot take the caller down.

gmsh and OpenCASCADE run native code that may crash (a segmentation fault), loop
forever (some truncated BREP files), exhaust the memory, or keep the process from
running Python's signal handlers (once gmsh is initialised a SIGTERM kills the
process by the signal itself). `mesh_isolated` therefore runs the BREP check and the
backend in a fresh interpreter (`python -m mesher.worker`: never a fork of a process
that has OCP or gmsh loaded, and nothing of the caller's main script re-run) and waits
for it in a loop that signal handlers can interrupt:

- the child checks the BREP against the manifest (`geometry_check`), meshes, and
  sends the `MeshResult` back through a pipe (pickled: the same arrays, byte for byte);
  its progress reaches the caller's `progress` callback;
- the job (BREP path, manifest, options) goes to the child's stdin, pickled; a worker
  started ahead may first be asked to read the BREP before its manifest is known
  (`Worker.read_ahead`), which its check then takes if the manifest vouches for it;
- the child's stdout (fd 1) goes to /dev/null: OpenCASCADE and gmsh print there, and
  stdout is the caller's, for results;
- a watchdog stops the child after `timeout` seconds (and after `check_time_limit` s
  of reading a BREP, which should take a second or two: the check's phase, which with a
  gmsh backend holds gmsh's reading of the file too, beside the check's text walk), and
  `memory_limit_mb` caps its address space (RLIMIT_AS);
- a child that dies by a signal, runs out of memory or out of time gives a
  `MesherCrashError` / `MeshMemoryError` / `MeshTimeoutError` with a one-line message;
- whatever ends the wait (an exception in the child or the caller, KeyboardInterrupt,
  a SIGTERM handler's exception) the child is killed and reaped before it propagates.
"""
from __future__ import annotations

import importlib
import os
import pickle
import signal
import subprocess
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path

from .backends import (
    BACKENDS,
    MesherCrashError,
    MeshingError,
    MeshMemoryError,
    MeshOptions,
    MeshResult,
    MeshTimeoutError,
)
from . import handover
from .manifest import Manifest, for_job
from .progress import send
from .resources import collector_paused
from .worker import EXIT_OUT_OF_MEMORY, READ_AHEAD, near_cap, vm_peak_kb

DEFAULT_MEMORY_LIMIT_MB = 20_000
"""The child's address-space cap: what a 24 GB machine can give one mesher and live."""
POLL = 0.1
EXIT_WAIT = 10.0
"""Seconds a child that has sent its last message may take to end before it is killed."""


def check_time_limit(brep: Path) -> float:
    """Seconds the child may spend reading and checking the BREP: a 2 MB BREP takes 2 s,
    so this is generous; a damaged BREP that makes OpenCASCADE loop stops here."""
    try:
        megabytes = brep.stat().st_size / 1e6
    except OSError:
        megabytes = 0.0
    return 120.0 + 60.0 * megabytes


def meshes_with_gmsh(name: str) -> bool:
    """Whether the backend is one of ours that meshes with gmsh in the calling process
    (then the geometry check leaves it the gmsh model it read)."""
    return name in BACKENDS and name.startswith("gmsh-")


def resolve_backend(name: str):
    """A registered backend, or "package.module:function" (imported in the child)."""
    if name in BACKENDS:
        return BACKENDS[name]
    module, _, function = name.partition(":")
    if module and function:
        try:
            return getattr(importlib.import_module(module), function)
        except (ImportError, AttributeError) as exc:
            raise MeshingError(f"backend {name!r} cannot be loaded: {exc}") from None
    raise MeshingError(f"unknown backend {name!r} (known: {', '.join(sorted(BACKENDS))})")


def check_backend_name(name: str) -> None:
    """Refuse an unknown backend before starting a process for it."""
    module, _, function = name.partition(":")
    if name not in BACKENDS and not (module and function):
        raise MeshingError(f"unknown backend {name!r} (known: {', '.join(sorted(BACKENDS))})")


def mesh_checked(brep: Path, manifest: Manifest, backend: str, options: MeshOptions) -> MeshResult:
    """Check the BREP against its manifest, then mesh it (in whichever process calls this)."""
    from .geometry_check import check_brep

    check_brep(brep, manifest, keep_gmsh_model=meshes_with_gmsh(backend))
    return resolve_backend(backend)(brep, manifest, options)


# --- the parent --------------------------------------------------------------------------

def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class Worker:
    """A meshing process (`python -m mesher.worker`) started before its job is known
    (`start_worker`), so that it loads its libraries while the caller still works; it
    waits for its job on stdin. `close` kills it if it is still running."""

    def __init__(self, process: subprocess.Popen, receiver: Connection, backend: str):
        self.process, self.receiver, self.backend = process, receiver, backend
        self.after_job = None
        """Called (no arguments) once the job is sent: the caller's work that can run while it meshes."""
        self.asked_ahead = False
        self.busy_beside = None
        """A process that works beside this one's job on the same cores (a
        `mesher.resources.BusyBeside`, `MeshOptions.busy_beside`), set by the caller
        before the job is sent."""

    def read_ahead(self, brep: Path, memory_limit_mb: int | None = DEFAULT_MEMORY_LIMIT_MB,
                   tolerance: float | None = None) -> bool:
        """Ask the worker to read `brep` now, before its job (and manifest) is known: its
        text, its numbering and gmsh's reading (`geometry_check.read_ahead`), under
        `memory_limit_mb`, and with the model's `tolerance` (the manifest's to be) the
        text's measures too; the job's check takes that reading where the job's manifest
        vouches for the very bytes read (`ReadAhead.usable`), and reads the file again
        otherwise. Once per worker, for a gmsh engine only (the one that reads the file
        this way); returns whether it was asked."""
        if self.asked_ahead or PRELOADED.get(self.backend) != "gmsh" or self.process.poll() is not None:
            return False
        request = pickle.dumps({"brep": str(brep), "memory_limit_mb": memory_limit_mb, "tolerance": tolerance},
                               protocol=pickle.HIGHEST_PROTOCOL)
        self.asked_ahead = True
        try:
            self.process.stdin.write(READ_AHEAD + len(request).to_bytes(8, "little") + request)
            self.process.stdin.flush()
        except OSError:  # it died: its job's sending and exit code say so
            return False
        return True

    def exported(self, file: str) -> dict:
        """What the worker says of the files it writes after its result (the job's
        "export", `mesher.worker.export_files`), once it has written them; a worker that
        ends without saying gives an error naming `file`, the first of them."""
        while True:
            if self.receiver.poll(POLL):
                try:
                    message = self.receiver.recv()
                except EOFError:
                    break
                if message[0] == "exported":
                    self.close()
                    return message[1]
                if message[0] == "error":  # the writing failed otherwise than on the disk
                    self.close()
                    return {"costs": {}, "spans": [], "error": (file, file.rsplit(".", 1)[-1], str(message[1]))}
            elif self.process.poll() is not None and not self.receiver.poll(0):
                break
        code = self.process.wait()
        self.close()
        return {"costs": {}, "spans": [], "error": (file, file.rsplit(".", 1)[-1],
                                                     f"the meshing process ended (exit code {code}) before writing it")}

    def close(self) -> None:
        process = self.process
        if process.poll() is None:
            process.kill()
            process.wait()
        try:
            process.stdin.close()
        except OSError:  # the child never read it all
            pass
        self.receiver.close()


PRELOADED = {"gmsh-pp": "gmsh", "gmsh-qqs": "gmsh"}
"""Backend -> what a worker started ahead of its job loads while it waits (`mesher.worker.preload`);
other backends (netgen brings its own OpenCASCADE) load nothing ahead."""


def start_worker(backend: str) -> Worker:
    """A meshing process for `backend`, started now, its job sent later by `mesh_isolated`."""
    check_backend_name(backend)
    read_fd, write_fd = os.pipe()
    receiver = Connection(read_fd, writable=False)
    preload = [PRELOADED[backend]] if backend in PRELOADED else []
    try:
        process = subprocess.Popen([sys.executable, "-m", "mesher.worker", str(write_fd), *preload],
                                   stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, pass_fds=(write_fd,),
                                   env=_child_environment(), close_fds=True)
    except BaseException:
        receiver.close()
        raise
    finally:
        os.close(write_fd)
    return Worker(process, receiver, backend)


def mesh_isolated(brep: Path, manifest: Manifest, backend: str, options: MeshOptions,
                  timeout: float | None = None, memory_limit_mb: int | None = DEFAULT_MEMORY_LIMIT_MB,
                  worker: Worker | None = None, export: tuple[str, tuple[str, ...]] | None = None) -> MeshResult:
    """`mesh_checked` in a child process under a watchdog (see the module's docstring):
    `worker`, one started ahead (`start_worker`, for this backend), or a new one. The
    child is ended and reaped however this returns, except that with `export` (a
    folder and mesh formats, only with a `worker`) it goes on to write those files
    after its result: the caller then waits for them (`Worker.exported`) and closes it."""
    if export is not None and worker is None:
        raise ValueError("export needs a worker started ahead (start_worker), which the caller closes")
    check_backend_name(backend)
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout {timeout!r} must be positive (or None: no limit)")
    if memory_limit_mb is not None and not memory_limit_mb >= 0:
        raise ValueError(f"memory_limit_mb {memory_limit_mb!r} must be >= 0 (0 or None: no cap)")
    if worker is not None and worker.backend != backend:
        worker.close()
        raise ValueError(f"a worker started for {worker.backend!r} cannot mesh with {backend!r}")
    job = {
        "brep": str(brep), "manifest": for_job(manifest), "backend": backend, "memory_limit_mb": memory_limit_mb,
        "options": MeshOptions(size=options.size, threads=options.threads, jobs=options.jobs,
                               busy_beside=worker.busy_beside if worker is not None else options.busy_beside,
                               extra=dict(options.extra)),
        "progress": options.progress is not None, "sys_path": list(sys.path),
        "export": (str(export[0]), tuple(export[1])) if export else None,
    }
    outcome, code, peak_kb = None, None, 0
    writes_on = False
    try:
        with collector_paused():  # a tuple per manifest entity: the collector's passes were a third of it
            payload = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)
        worker = worker or start_worker(backend)
        process = worker.process
        try:
            process.stdin.write(payload)
            process.stdin.close()
        except BrokenPipeError:  # the child died at once: its exit code says why
            pass
        if worker.after_job is not None:
            worker.after_job()
        outcome, peak_kb = _wait(process, worker.receiver, brep, options, timeout, check_time_limit(brep))
        writes_on = export is not None and outcome is not None and outcome[0] == "result"
        if not writes_on:
            try:
                code = process.wait(timeout=EXIT_WAIT)
            except subprocess.TimeoutExpired:  # stuck on its way out: killed below
                pass
    finally:
        if worker is not None and not writes_on:
            worker.close()
    if outcome is not None:
        if outcome[0] == "error":
            raise outcome[1]
        return outcome[1]
    raise _death(code, backend, brep, memory_limit_mb, peak_kb)


def _child_environment() -> dict:
    """This process's environment, with this very `mesher` package first on the path."""
    env = dict(os.environ)
    here = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([here] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _wait(process, receiver: Connection, brep: Path, options: MeshOptions, timeout, check_limit: float):
    """The child's messages until its result or error, or its end; the watchdog meanwhile."""
    started = time.monotonic()
    phase, phase_started, peak_kb = "start", started, 0
    while True:
        if receiver.poll(POLL):
            try:
                message = receiver.recv()
            except EOFError:  # the child is gone without a word
                return None, peak_kb
            if handover.is_announcement(message):
                return handover.receive(receiver, message), peak_kb
            kind = message[0]
            if kind == "progress" and options.progress is not None:
                options.progress(message[1], message[2])
            elif kind == "step" and options.progress is not None:
                send(options.progress, message[1])
            elif kind == "phase":
                phase, phase_started = message[1], time.monotonic()
            elif kind in ("result", "error"):
                return message, peak_kb
        elif process.poll() is not None:
            return None, peak_kb
        now = time.monotonic()
        if timeout is not None and now - started > timeout:
            raise MeshTimeoutError(f"meshing exceeded {timeout:g} s and was stopped")
        if phase == "check" and now - phase_started > check_limit:
            raise MeshTimeoutError(f"reading {brep.name} took more than {check_limit:.0f} s and was stopped "
                                   f"(a damaged BREP?)")
        peak_kb = max(peak_kb, vm_peak_kb(process.pid))


def _death(code: int | None, backend: str, brep: Path, memory_limit_mb, peak_kb: int) -> MeshingError:
    """Why a child ended without a result, in one line."""
    if code == EXIT_OUT_OF_MEMORY or (code is not None and code < 0 and near_cap(peak_kb, memory_limit_mb)):
        cap = f" (limit {int(memory_limit_mb)} MB)" if memory_limit_mb else ""
        return MeshMemoryError(f"{backend}: meshing ran out of memory{cap} on {brep.name} and was stopped")
    if code is not None and code < 0:
        name = _signal_name(-code)
        if -code in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            return MesherCrashError(f"{backend}: the mesher was stopped from outside ({name}) on {brep.name}")
        if -code == signal.SIGKILL:
            return MesherCrashError(f"{backend}: the mesher was killed (SIGKILL) on {brep.name}, "
                                    f"perhaps by the system running out of memory")
        return MesherCrashError(f"{backend}: the mesher crashed ({name}) on {brep.name}")
    return MesherCrashError(f"{backend}: the mesher process ended (exit code {code}) without a result "
                            f"on {brep.name}")
