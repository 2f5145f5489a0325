"""What a stage costs its process: seconds, resident memory now and at its peak (Linux /proc).

    costs = {}
    with measured("score", costs):
        ...
    costs  # {"score": {"seconds": 1.2, "rss_mb": 310.0, "peak_rss_mb": 402.5}}

`peak_rss_mb` is the process's high-water mark when the stage ended (VmHWM): the
largest resident memory of the process so far, so a stage that did not raise it
shows the peak of an earlier one. (Resetting the mark per stage would also reset
what `wait4` reports for the process, which bench/speed.py reads.)
"""
from __future__ import annotations

import functools
import os
import time
from contextlib import contextmanager


def _status_mb(field: bytes, pid="self") -> float:
    try:
        with open(f"/proc/{pid}/status", "rb") as status:
            for line in status:
                if line.startswith(field):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def rss_mb(pid="self") -> float:
    """Resident memory now, MB (0 where unknown)."""
    return _status_mb(b"VmRSS:", pid)


def peak_rss_mb(pid="self") -> float:
    """Peak resident memory so far, MB (0 where unknown)."""
    return _status_mb(b"VmHWM:", pid)


def available_mb() -> float | None:
    """The memory the system can give without swapping (MemAvailable), MB; None where unknown."""
    try:
        with open("/proc/meminfo", "rb") as info:
            for line in info:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def room_to_fork() -> bool:
    """Whether a child can be forked here (Linux) and the system has the memory for it
    to come to copy all of this process (MemAvailable at least this process's RSS)."""
    import os
    import sys

    if not (hasattr(os, "fork") and sys.platform.startswith("linux")):
        return False
    available = available_mb()
    return available is None or available >= rss_mb()


def snapshot(seconds: float) -> dict:
    return {"seconds": round(seconds, 4), "rss_mb": round(rss_mb(), 1), "peak_rss_mb": round(peak_rss_mb(), 1)}


@contextmanager
def measured(name: str, into: dict):
    """Time the block and record `snapshot` under `into[name]` (also when it raises)."""
    started = time.perf_counter()
    try:
        yield
    finally:
        into[name] = snapshot(time.perf_counter() - started)


def freeze_long_lived() -> None:
    """For a process that ends after its stages (a command, a batch worker): the objects
    alive now (a repaired model, a manifest: millions on a large model) are kept out of
    the garbage collector's later full scans, which otherwise rescan them whenever a
    stage's temporaries pile up (an export of a 30 x 30 grid took up to twice as long).
    They are never collected: not for a long-running caller."""
    import gc

    gc.collect()
    gc.freeze()


@contextmanager
def collector_paused():
    """Python's cycle collector held off while a step builds many objects and no cycles.
    The collector runs a pass for every 700 containers made, and now and then a full pass
    over every object alive: on the 30 x 30 grid the model, the pieces and the manifest,
    millions of them, walked again and again while the repair's description makes its
    entries (3.0 s of the repair's CPU; 0.5 s under this), while manifest.json is read
    (2.9 -> 1.4 s) or a manifest unpickled (1.5-2.5 -> 0.23 s). Steps that make lists,
    dicts and entries referring only to what exists already leave it nothing to find; it
    resumes after them (and the objects made meanwhile are looked at once, in its next
    pass)."""
    import gc

    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


COMMAND_GC_THRESHOLDS = (20_000, 20, 20)
"""The garbage collector's thresholds in a command's own processes (`collect_rarely`):
Python's (700, 10, 10) made `shipcad run` G1's main process spend 0.33 s of its 3.7 s
CPU in five full scans of every object alive (the model, the repair's shapes, the
manifest, the modules), none of which found much: the stages' objects hold no cycles
to speak of, and what they free goes by reference counting."""


def collect_rarely() -> None:
    """For a command's process (the CLI, a batch worker; the repair child forked from it
    inherits it): collect cyclic garbage after 20,000 net allocations rather than 700,
    and scan the older generations rarely (`COMMAND_GC_THRESHOLDS`). Not for a library
    caller: its process is its own. Nor for the meshing worker: its face-group children,
    forked from it, would inherit up to 20,000 young objects each and, scanning them,
    copy the pages they sit on (G2: 0.15 s more CPU in the children than the worker's
    own 0.035 s saved)."""
    import gc

    gc.set_threshold(*COMMAND_GC_THRESHOLDS)


TRIM_FROM_MB = 400.0
"""`return_free_memory_if_large` trims only a process this large: below, handing the
memory back costs more than it frees (the pages are faulted in again at once; G1's
import after a trim of the check took 0.12 s longer)."""


def return_free_memory_if_large() -> None:
    """`return_free_memory` where this process holds more than `TRIM_FROM_MB`."""
    if rss_mb() > TRIM_FROM_MB:
        return_free_memory()


def return_free_memory() -> None:
    """Hand the memory freed so far back to the system (glibc's malloc_trim; nothing
    elsewhere). glibc keeps what the repair's fuse freed for reuse: 260 of a 15 x 15
    grid's 700 MB, resident while the meshing child, started next, takes its own."""
    import ctypes
    import ctypes.util

    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass



def die_with_parent() -> None:
    """For a forked child: the kernel kills it when the process that forked it dies,
    however that dies (Linux's PR_SET_PDEATHSIG; nothing elsewhere)."""
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def in_fresh_heap(work, arenas: int | None = None):
    """`work()` on a new thread of this process, joined at once: what it returns, or
    what it raises. For a child just forked from a large process (its only thread): the
    forking thread's malloc arena is the parent's, scattered with the chunks the parent
    freed and still shared with it page by page, so that nearly every allocation writes
    to a shared page, which the kernel then copies; glibc gives a new thread an arena of
    its own, fresh memory. The arenas of the parent's other threads are free in the
    child, and a new thread would take one of them: threads that hold them wait
    meanwhile (`_holding_free_arenas`). 30 x 30 grid, a face group's child (the same
    work): 15,600 -> 5,200 page faults, and a group's CPU, in alternated runs, median
    0.65-0.69 -> 0.53-0.58 s. bench/fresh_heap.py shows the same on plain allocations.
    `arenas`: how many arenas the process has (`malloc_arenas`, which walks every free
    chunk: 25 ms in a child of the 30 x 30 grid's meshing process), counted by the
    parent once for all its children; counted here where None."""
    import threading

    outcome: list = []

    def run() -> None:
        try:
            outcome.append((True, work()))
        except BaseException as exc:  # noqa: BLE001 - raised again in the calling thread
            outcome.append((False, exc))

    release = _holding_free_arenas((malloc_arenas() if arenas is None else arenas) - 1)
    try:
        thread = threading.Thread(target=run, name="fresh heap", daemon=True)
        thread.start()
        thread.join()
    finally:
        release.set()
    ok, value = outcome[0]
    if not ok:
        raise value
    return value


@functools.cache
def _glibc():
    """The C library's allocator functions, their types declared; None where it is not
    glibc (no `malloc_info`)."""
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        libc.malloc.restype = ctypes.c_void_p
        libc.malloc.argtypes = [ctypes.c_size_t]
        libc.free.argtypes = [ctypes.c_void_p]
        libc.open_memstream.restype = ctypes.c_void_p
        libc.open_memstream.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_size_t)]
        libc.malloc_info.argtypes = [ctypes.c_int, ctypes.c_void_p]
        libc.fclose.argtypes = [ctypes.c_void_p]
    except (OSError, AttributeError):
        return None
    return libc


def malloc_arenas() -> int:
    """How many arenas glibc's malloc has in this process (`malloc_info`), 1 elsewhere."""
    import ctypes
    import re

    libc = _glibc()
    if libc is None:
        return 1
    text, size = ctypes.c_void_p(), ctypes.c_size_t()
    stream = libc.open_memstream(ctypes.byref(text), ctypes.byref(size))
    if not stream:
        return 1
    try:
        libc.malloc_info(0, stream)
    finally:
        libc.fclose(stream)
    try:
        return max(1, len(re.findall(rb"<heap nr=", ctypes.string_at(text.value, size.value))))
    finally:
        libc.free(text.value)


def _holding_free_arenas(count: int):
    """`count` threads started one after the other, each taking a malloc arena (a thread
    takes one at its first allocation: a free one where there is, else a new one) and
    waiting until the event returned is set."""
    import threading

    release = threading.Event()
    libc = _glibc()
    if count <= 0 or libc is None:
        return release

    def hold(ready: threading.Event) -> None:
        libc.free(libc.malloc(64))
        ready.set()
        release.wait()

    for _ in range(count):
        ready = threading.Event()
        threading.Thread(target=hold, args=(ready,), name="arena held", daemon=True).start()
        ready.wait()
    return release


def kill_child(pid: int) -> None:
    """SIGKILL to a child of this process that may have ended already (reap it after)."""
    import os
    import signal

    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def reap_child(pid: int) -> None:
    """Wait for a child of this process to end (one reaped already is let be)."""
    import os

    try:
        os.waitpid(pid, 0)
    except ChildProcessError:
        pass



NUMPY_HUGE_PAGES = "NUMPY_MADVISE_HUGEPAGE"
"""numpy's switch for asking the kernel for transparent huge pages (`madvise`) for its
arrays of 4 MB and more, on by default on Linux."""


def small_numpy_pages() -> None:
    """Have numpy stop asking for transparent huge pages for its large arrays, in this
    process and the processes it starts, unless the user set `NUMPY_HUGE_PAGES` themselves
    (the kernel's "madvise" mode, the usual one, then keeps them in 4 kB pages; its
    "always" mode gives large mappings huge pages anyway). On the virtual machines
    measured, the first touch of memory in huge pages costs about 9 ms per MB (a fresh
    200 MB array: 1.9 s; in small pages 0.07 s), and a large model's steps keep making
    fresh arrays: the 30 x 30 grid's extraction of the mesh took 4.9 s, 2.3 s in small
    pages. Called by the processes that are ours alone (the command's, the meshing process,
    the repair's child), not on import: a library's caller keeps numpy as they set it."""
    if NUMPY_HUGE_PAGES in os.environ:
        return
    os.environ[NUMPY_HUGE_PAGES] = "0"  # read at numpy's import: here, if not yet loaded, and in processes started
    import sys

    numpy = sys.modules.get("numpy")  # not imported for this (a command's start stays light)
    setter = getattr(getattr(getattr(numpy, "_core", None), "multiarray", None), "_set_madvise_hugepage", None)
    if setter is not None:  # numpy is loaded already: its own switch, private but stable
        setter(False)


class BusyBeside:
    """A process that works beside this one on the same cores while it lives (`shipcad
    run`'s repair child writing the STEP while the mesher meshes), known by its pid and
    its start time, read when it is given (by its parent, which has not reaped it yet),
    so that a pid used again later is not taken for it; it pickles, for the meshing
    process. Three CPU-bound processes on two cores cost more than their share: on the
    30 x 30 grid the face groups' CPU went from 42-54 s to 58-75 s when two of them ran
    beside the STEP's writer. `cores_left(jobs)` is what the caller should run at once."""

    def __init__(self, pid: int | None):
        self.pid = int(pid) if pid else None
        self.started = _start_time(self.pid) if self.pid else None
        self._end_signal: int | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_end_signal": None}  # a descriptor is this process's own

    def alive(self) -> bool:
        if not self.pid or self.started is None:
            return False
        return _start_time(self.pid) == self.started

    def cores_left(self, jobs: int) -> int:
        """`jobs` less one while the process lives (at least one)."""
        return max(1, jobs - 1) if jobs > 1 and self.alive() else jobs

    def end_signal(self) -> int | None:
        """A descriptor that becomes readable when the process ends (a Linux pidfd,
        opened in this process on the first call), for a caller that waits on its own
        children to wake up as soon as the core is free, not when a child is done (G1's
        face groups waited 0.55 s on a free core, a third of the 2D). None where there is
        none: the process is gone, or the system has no pidfd."""
        if self._end_signal is None and self.alive() and hasattr(os, "pidfd_open"):
            try:
                pidfd = os.pidfd_open(self.pid)
            except OSError:
                return None
            if not self.alive():  # ended, or the pid another process's, before it was opened
                os.close(pidfd)
                return None
            self._end_signal = pidfd
        return self._end_signal

    def close(self) -> None:
        """Close the descriptor of `end_signal`, if open."""
        if self._end_signal is not None:
            os.close(self._end_signal)
            self._end_signal = None


def _start_time(pid: int) -> int | None:
    """The process's start time (Linux /proc, in clock ticks); None where it is gone, a
    zombie, or unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as status:
            fields = status.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
    if fields[0] in (b"Z", b"X"):
        return None
    return int(fields[19])


__all__ = ["COMMAND_GC_THRESHOLDS", "NUMPY_HUGE_PAGES", "BusyBeside", "available_mb", "room_to_fork", "collector_paused", "collect_rarely", "die_with_parent", "kill_child", "reap_child", "freeze_long_lived", "measured", "peak_rss_mb", "return_free_memory",
           "return_free_memory_if_large", "rss_mb", "small_numpy_pages", "snapshot"]
