"""Writing the repair's outputs: every file to a temporary name first, then renamed."""
from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from mesher.export import atomic_path as mesher_atomic_path

from .errors import GeometryError, InputError, ShipcadError


@contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to `path`; rename it into place only on success
    (the exporters' own mechanism, `mesher.export.atomic_path`, as a Path)."""
    with mesher_atomic_path(path) as tmp:
        yield Path(tmp)


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_manifest(path: Path, manifest) -> None:
    """manifest.json, atomically, a chunk of entities at a time (`Manifest.dump`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as out:
            manifest.dump(out)


def write_json(path: Path, data) -> None:
    write_text(path, json.dumps(data, indent=1, sort_keys=False) + "\n")


class InBackground:
    """`work()` in a thread of its own, started at once; `wait()` joins it and raises what
    it raised (`quietly`: joins only, for a caller already failing)."""

    def __init__(self, work, name: str):
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(work,), name=name, daemon=True)
        self._thread.start()

    def _run(self, work) -> None:
        try:
            work()
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            self._error = exc

    def wait(self, quietly: bool = False) -> None:
        self._thread.join()
        error, self._error = self._error, None
        if error is not None and not quietly:
            raise error


STAGING_PREFIX = ".shipcad-staging-"
LOCK_NAME = ".shipcad.lock"


class OutputError(ShipcadError):
    """An output could not be written (disk full, no permission): names the file; exit 1."""

    def __init__(self, message: str, entity: str | None = None):
        self.entity = entity
        self.detail = message
        super().__init__(f"{entity}: {message}" if entity else message)


class OutputFolder:
    """The outputs of one command, built beside the earlier ones and swapped in whole.

        with OutputFolder(out, owned=("mesh.msh", ...), force=True) as staging:
            write_everything(staging.path)       # a fresh hidden folder inside `out`
        # here `out` holds the new set; on any exception it still holds the old one

    - Locked: `out/.shipcad.lock` is held (flock) from the start to the end; a second
      command on the same folder is refused at once (exit 2) instead of mixing files.
    - Checked before any work: a folder holding earlier results (`owned` or
      `replaces`) is refused unless `force`.
    - Swapped only when complete: the new files are renamed over the old ones with
      SIGINT/SIGTERM held back, then the `replaces` files the new set lacks (results
      of an earlier run that the new one makes stale) are removed.
    - Clean: staging folders and temporary files left by a killed run are removed
      (the lock says nobody is writing them); a folder this command created is
      removed again when the command fails.
    """

    def __init__(self, folder, owned: tuple[str, ...], force: bool = False, replaces: tuple[str, ...] = ()):
        self.folder = Path(folder)
        self.owned = tuple(owned)
        self.replaces = tuple(dict.fromkeys(self.owned + tuple(replaces)))
        self.force = force
        self.path: Path | None = None
        self._lock = None
        self._created: Path | None = None

    # -- entering: check, lock, clean, stage
    def __enter__(self) -> "OutputFolder":
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise InputError("exists and is not a folder", f"output {folder}")
        self._created = _first_missing(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with signals_held():  # a signal between creating the lock file and holding it would leave it behind
                self._take_lock()
            present = [name for name in self.replaces if (folder / name).exists()]
            if present and not self.force:
                raise InputError(f"already holds {present[0]} from an earlier run; use --force to replace it",
                                 f"output {folder}")
            remove_leftovers(folder)
            self.path = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=folder))
        except OSError as exc:
            self._undo()
            raise OutputError(f"cannot prepare: {exc.strerror or exc}", f"output {folder}") from None
        except BaseException:
            self._undo()
            raise
        return self

    def _take_lock(self) -> None:
        import fcntl

        path = self.folder / LOCK_NAME
        for _ in range(10):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot write {LOCK_NAME}: {exc.strerror}", f"output {self.folder}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 64).decode("ascii", "replace").strip()
                os.close(fd)
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise InputError(f"another shipcad command{who} is writing here; wait for it or use another folder",
                                 f"output {self.folder}") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:  # not a lock file its last holder removed while we opened it
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
                self._lock = fd
                return
            os.close(fd)
        raise OutputError(f"cannot take {LOCK_NAME}: it keeps being replaced", f"output {self.folder}")

    # -- leaving: swap in on success, throw away on failure
    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                self._swap_in()
        except BaseException:
            self._undo()
            raise
        if exc_type is not None:
            self._undo()
            if issubclass(exc_type, OSError):
                raise _named(exc, self.folder) from None
            if issubclass(exc_type, OutputError) and exc.entity is None:
                raise OutputError(exc.detail, f"output {self.folder}") from None
            return False
        self._release()
        return False

    def _swap_in(self) -> None:
        new = sorted(os.listdir(self.path))
        with signals_held():
            for name in new:
                os.replace(self.path / name, self.folder / name)
            for name in self.replaces:
                if name not in new:
                    try:
                        (self.folder / name).unlink()
                    except FileNotFoundError:
                        pass
            os.rmdir(self.path)
            self.path = None
            _sync_folder(self.folder)

    def _undo(self) -> None:
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path = None
        if self._created is not None and self._lock is not None:
            # the folder is ours alone (we made it and hold its lock): leave nothing behind
            shutil.rmtree(self._created, ignore_errors=True)
        self._created = None
        self._release()

    def _release(self) -> None:
        if self._lock is not None:
            try:  # removed while still held: a newcomer's open then finds the new file or none
                (self.folder / LOCK_NAME).unlink()
            except FileNotFoundError:
                pass
            os.close(self._lock)  # closing drops the flock
            self._lock = None


def _first_missing(folder: Path) -> Path | None:
    """The outermost folder on the way to `folder` that does not exist yet."""
    missing = None
    for p in (folder, *folder.parents):
        if p.exists():
            break
        missing = p
    return missing


def remove_leftovers(folder: Path, stale_lock: bool = False) -> list[str]:
    """What a killed command left in `folder`: staging folders (`.shipcad-staging-*`) and
    temporary files (`.NAME.tmp`); with `stale_lock`, a lock file no process holds.
    Returns their names. Call it only where no other command can be writing (holding
    the folder's lock, or after the command's process has ended)."""
    folder = Path(folder)
    if not folder.is_dir() or folder.is_symlink():
        return []
    removed = []
    for entry in sorted(folder.iterdir()):
        name = entry.name
        if name.startswith(STAGING_PREFIX) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        elif name.startswith(".") and name.endswith(".tmp") and not entry.is_dir():
            entry.unlink(missing_ok=True)
        elif stale_lock and name == LOCK_NAME and _nobody_holds(entry):
            entry.unlink(missing_ok=True)
        else:
            continue
        removed.append(name)
    return removed


def _nobody_holds(lock: Path) -> bool:
    import fcntl

    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


@contextmanager
def signals_held():
    """SIGINT and SIGTERM wait until the block is done (a swap is not left half-way)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _sync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def writing(name: str, folder: Path | None = None):
    """Name the file in an OS error raised while writing it (disk full, ...)."""
    from mesher.export import WriteError

    try:
        yield
    except OutputError:
        raise
    except WriteError as exc:
        where = f"output {folder}" if folder is not None else None
        raise OutputError(f"cannot write {name} ({exc.format}): {exc.reason}", where) from None
    except OSError as exc:
        where = f"output {folder}" if folder is not None else None
        raise OutputError(f"cannot write {name}: {exc.strerror or exc}", where) from None


def _named(exc: OSError, folder: Path) -> OutputError:
    name = Path(exc.filename).name if getattr(exc, "filename", None) else None
    if name and name.startswith(".") and name.endswith(".tmp"):  # an atomic writer's temporary name
        name = name[1:].rsplit(".", 2)[0]
    what = f"cannot write {name}" if name else "cannot write the outputs"
    return OutputError(f"{what}: {exc.strerror or exc}", f"output {folder}")


def write_brep(path: Path, shape) -> None:
    from OCP.BRepTools import BRepTools

    with atomic_path(path) as tmp:
        if not BRepTools.Write_s(shape, str(tmp)):
            raise GeometryError(f"cannot write {path}")


def write_repaired_brep(path: Path, shape) -> float:
    """geometry.brep: the repaired shape without the curves on planes the repair stored
    on its edges (`shipcad.repair.pcurves`), which the shape keeps for the steps after:
    a forked child takes them off its copy of the shape and writes it (where a process
    cannot fork, they are taken off the shape itself). Returns the CPU seconds the
    child took (0 where there is none)."""
    return start_repaired_brep(path, shape).wait()


def start_repaired_brep(path: Path, shape) -> "BrepWriting":
    """`write_repaired_brep` without waiting for the file: the forked child writes it
    while this process goes on (`BrepWriting.wait`; 3.5 s for the 30 x 30 grid, half of
    it taking the curves on planes off 130,450 edges). Where a process cannot fork, the
    file is written here before this returns."""
    from .repair.pcurves import drop_on_planes

    if not hasattr(os, "fork"):
        drop_on_planes(shape)
        write_brep(path, shape)
        return BrepWriting(path, None)
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 1
        try:
            from mesher.resources import die_with_parent

            die_with_parent()
            drop_on_planes(shape)
            write_brep(path, shape)
            code = 0
        finally:
            os._exit(code)
    return BrepWriting(path, pid)


class BrepWriting:
    """geometry.brep being written by a child (`start_repaired_brep`); `pid` None where
    it was written already. One thread waits for it (`wait`); another may end it (`kill`)."""

    def __init__(self, path: Path, pid: int | None):
        self.path, self.pid = path, pid
        self._reaping = threading.Lock()  # a pid is never signalled once reaped: it may be another's by then

    def wait(self) -> float:
        """Once the file is in place: the CPU seconds the child took (0 where none
        wrote it). Raises GeometryError where the child failed."""
        if self.pid is None:
            return 0.0
        os.waitid(os.P_PID, self.pid, os.WEXITED | os.WNOWAIT)  # ended, not reaped yet
        with self._reaping:
            pid, self.pid = self.pid, None
            _, status, usage = os.wait4(pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise GeometryError(f"cannot write {self.path}")
        return usage.ru_utime + usage.ru_stime

    def kill(self) -> None:
        """End a child still writing (the file is then not put in place; its temporary
        may remain, in the folder the caller removes)."""
        with self._reaping:
            if self.pid is not None:
                os.kill(self.pid, signal.SIGKILL)


def _quiet_kernel_messages() -> None:
    """OCCT's STEP writer prints transfer statistics on stdout; results go there."""
    from OCP.Message import Message, Message_Gravity

    printers = Message.DefaultMessenger_s().Printers()
    for i in range(1, printers.Size() + 1):
        printers.Value(i).SetTraceLevel(Message_Gravity.Message_Fail)


def write_step(path: Path, shape, manifest, tolerance: float):
    """STEP AP214 of the shape split for exchange, every face named and coloured
    (`cad_export.prepare_step`, then `StepToWrite.write`); returns the `StepFaces` the
    manifest lists."""
    from .cad_export import prepare_step

    return prepare_step(shape, manifest, tolerance).write(path)


def _loosest_tolerance(shape) -> float:
    """The largest OCCT tolerance of any vertex, edge or face, rounded up to 2 digits."""
    import math

    from OCP.ShapeAnalysis import ShapeAnalysis_ShapeTolerance

    value = max(ShapeAnalysis_ShapeTolerance().Tolerance(shape, 1), 1e-7)
    scale = 10 ** (math.floor(math.log10(value)) - 1)
    return math.ceil(value / scale - 1e-9) * scale


def _strip_timestamp(path: Path) -> None:
    """STEP headers carry the write time; fix it so the same input gives the same bytes.
    The stamp is overwritten in place where it has the fixed one's length (always, from
    OCCT's writer): a large model's file is not read whole (30 x 30 grid: 180 MB, twice)."""
    import re

    fixed = b"1970-01-01T00:00:00"
    with open(path, "r+b") as file:
        found = re.search(rb"FILE_NAME\('[^']*','([^']*)'", file.read(1 << 16))
        if found is None:
            return
        if len(found.group(1)) == len(fixed):
            file.seek(found.start(1))
            file.write(fixed)
            return
    text = path.read_text(encoding="latin-1")
    text = re.sub(r"(FILE_NAME\('[^']*',)'[^']*'", r"\1'1970-01-01T00:00:00'", text, count=1)
    path.write_text(text, encoding="latin-1")
