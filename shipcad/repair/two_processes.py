"""Work shared between this process and one forked child, on the second core.

The repair's independent jobs (the webs' local splits, `build_apart`; the cells of a
fuse by regions, `regions_apart`) are taken from the two ends of one list
(`TwoEndQueue`): this process from the front, a child forked for it (`ForkedWork`)
from the back, until they meet, so that neither waits for the other beyond one job.
The child's answer comes back pickled through a pipe once it has taken the last job.
"""
from __future__ import annotations

import os
import pickle

from mesher.resources import die_with_parent, kill_child, reap_child, room_to_fork


def can_fork() -> bool:
    """Where a child can be forked with room to copy this process (`room_to_fork`) and
    this process may run on two cores or more (a batch job given one core gains nothing
    from it)."""
    return room_to_fork() and len(os.sched_getaffinity(0)) >= 2


class TwoEndQueue:
    """Jobs in order: this process takes them from the front (`take_front`), the child
    from the back (`take_back`), until they meet (`shared`: the two ends live in memory
    both processes see, else only this process takes)."""

    def __init__(self, items: list, shared: bool):
        self.items = list(items)
        self.shared = shared
        if shared:
            import multiprocessing

            context = multiprocessing.get_context("fork")
            self._lock = context.Lock()
            self._ends = context.RawArray("q", [0, len(self.items) - 1])
        else:
            self._lock, self._ends = None, [0, len(self.items) - 1]

    def take_front(self):
        return self._take(0, 1)

    def take_back(self):
        return self._take(1, -1)

    def taken(self) -> int:
        return self._ends[0] + len(self.items) - 1 - self._ends[1]

    def taken_from_back(self) -> list:
        """The jobs taken from the back (all of them once the child has ended)."""
        return self.items[self._ends[1] + 1:]

    def _take(self, end: int, step: int):
        if self._lock is None:
            return self._next(end, step)
        with self._lock:
            return self._next(end, step)

    def _next(self, end: int, step: int):
        if self._ends[0] > self._ends[1]:
            return None
        place = self._ends[end]
        self._ends[end] = place + step
        return self.items[place]


class ForkedWork:
    """A child forked now runs `work()`; `results()` is what it returned, or None where
    the child ended unheard (its memory, a signal, an exception)."""

    def __init__(self, work):
        reader, writer = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:  # the child: never returns
            try:
                os.close(reader)
                die_with_parent()
                answer = work()
                with os.fdopen(writer, "wb") as out:  # once all is done: a full pipe must not hold up the taking
                    pickle.dump(answer, out, protocol=pickle.HIGHEST_PROTOCOL)
            finally:
                os._exit(0)  # not the parent's exit handlers, buffers or locks
        os.close(writer)
        self._reader = reader

    def results(self):
        try:
            with os.fdopen(self._reader, "rb") as source:
                return pickle.load(source)
        except (EOFError, OSError, pickle.UnpicklingError):
            return None
        finally:
            self._reader = -1
            reap_child(self.pid)

    def abandon(self) -> None:
        kill_child(self.pid)
        if self._reader >= 0:
            os.close(self._reader)
            self._reader = -1
        reap_child(self.pid)


__all__ = ["ForkedWork", "TwoEndQueue", "can_fork"]
