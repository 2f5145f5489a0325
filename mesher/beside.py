"""Python work in a thread beside the calling one (`Beside`), for the steps of the meshing
process that hold no GIL: gmsh's C library, called through ctypes, lets go of it while
it reads a BREP or meshes the curves, so pure Python and numpy work can use the second
core meanwhile. Only one side may be Python-heavy: two would take turns at the GIL.

The thread's span goes to the timeline with the thread's own CPU, and `cpu` says how much
it has used so far, so that the calling thread's spans can leave it out (`Marks` in the
gmsh engine)."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

from .timeline import clock


class Beside:
    """`work()` started now in a thread of its own; `result()` waits for it and gives its
    value or raises its exception, in the calling thread."""

    def __init__(self, work: Callable[[], Any], step: str, spans: list, process: str):
        self._work, self._step, self._spans, self._process = work, step, spans, process
        self._value: Any = None
        self._error: BaseException | None = None
        self._cpu_at_end: float | None = None
        self._thread = threading.Thread(target=self._run, name=step, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        start, cpu = clock(), time.thread_time()
        try:
            self._value = self._work()
        except BaseException as exc:  # noqa: BLE001 - raised again in the thread that waits for it
            self._error = exc
        finally:
            end_cpu = time.thread_time()
            self._spans.append((self._step, self._process, start, clock(), end_cpu - cpu))
            self._cpu_at_end = end_cpu

    def result(self) -> Any:
        self.wait()
        if self._error is not None:
            raise self._error
        return self._value

    def take(self) -> Any:
        """`result()`, handed over: this object keeps no reference to it (the meshing
        process's timeline keeps its `Beside` objects to the end)."""
        try:
            return self.result()
        finally:
            self._value = None

    def wait(self) -> None:
        self._thread.join()

    def cpu(self) -> float:
        """CPU seconds the thread has used so far (all of it once it has ended)."""
        if self._cpu_at_end is not None:
            return self._cpu_at_end
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(self._thread.ident))
        except (AttributeError, OSError, TypeError):  # not POSIX, or ending right now
            self._thread.join()
            return self._cpu_at_end or 0.0
