"""The fuse's result checked valid (`fuse.is_valid`) in a child process while this one
describes it (`check_meanwhile`).

The check reads the shape and changes nothing, and its verdict is only needed once the
description is made: on the 30 x 30 grid it took 16.5 s of CPU, about 9 s of the
repair's wall time on OCCT's threads, while the description (18 s) ran on one core. A
child forked after the fuse holds the same shape (copy-on-write) and checks it on the
other core; this process describes meanwhile and asks for the verdict after
(`Verdict.__call__`). Where the check says no, the repair does what it did before from
that fuse on, and describes again.

The child checks on one thread: OCCT's thread pool, started by the parallel fuse, lives
in this process's threads, which a forked child does not have. Small shapes are checked
here at once (a fork and a second core are worth it only from `APART_FROM_FACES`
faces), and so is any shape when the system has less memory available than this
process holds (the child may come to copy as much of it) or where fork is missing.

A fuse by regions (`regions.region_fuse`) leaves the second core partly idle while it
fuses all its cells' results at once (the 30 x 30 grid: 1.2 of two cores for 15 s;
the cells themselves are fused on both cores, `regions_apart`). Its cells' results are
checked there (`CellChecks`), in children forked once the cells are fused, one batch
of results at a time, at the lowest priority; a
face that comes out of the last fuse as it came out of its cell (`IsSame`: the same
wires, edges and vertices, so the same checks) and that a child found valid is not
checked again after the fuse: on the 30 x 30 grid 30,700 of its 54,700 faces, the
check beside the description 5 s of CPU instead of 11.5 s. The faces of a batch
found invalid, of a child that died unheard or had not ended with the fuse are
checked after it, with the others: the verdict is the whole shape's.
"""
from __future__ import annotations

import os
import select

from OCP.TopAbs import TopAbs_FACE
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape

from mesher.resources import die_with_parent, kill_child, reap_child, room_to_fork

from .fuse import is_valid, shape_map

APART_FROM_FACES = 200
"""Shapes of at least this many faces are checked in a child. The check costs about
0.14 ms of CPU a face on one thread (G1's 960 faces: 0.137 s, or 0.103 s here on OCCT's
threads), a fork of the repair's process 5-6 ms: from 200 faces the child is worth it.
On G1 and G2 (993 faces) the repair then takes 0.76-0.77 s instead of 0.90 s (six
alternated runs each), the check beside the description on the second core, which
nothing else uses then. (At 5,000 before, G1's and G2's checks stayed on the repair's
path.)"""


CELL_BATCH_FACES = 10000
"""A child checks the results of the cells fused since the last one began once they hold
at least this many faces (the 30 x 30 grid's cells hold about 1,300 each)."""


class CellChecks:
    """The results of a fuse by regions' cells, checked in children while the fuse goes
    on (`add` for each cell's result, once all the cells are fused; `flush` before the
    last fuse): one child at a time on a batch of the results met since the last one
    began, the rest at the end. The
    children run at the lowest priority (nice 19): the fuse's own threads keep the
    cores they use, the children take what they leave idle.

    `settle()`, once the fuse is done: the faces of the batches a child has found valid
    (`checked`); a child still at work is stopped, and the faces of its batch, of a
    batch found invalid or of a child that died unheard are left to the check after the
    fuse, which finds an invalid face that came unchanged into the result."""

    def __init__(self, batch_faces: int | None = None):
        self.batch_faces = CELL_BATCH_FACES if batch_faces is None else batch_faces
        self.checked = TopTools_IndexedMapOfShape()
        self._waiting: list[TopoDS_Shape] = []
        self._waiting_faces = 0
        self._running: list[tuple[int, int, list[TopoDS_Shape]]] = []  # (pid, reader, its batch)
        self._valid: list[TopoDS_Shape] = []  # the results of the batches found valid

    def add(self, result: TopoDS_Shape) -> None:
        self._waiting.append(result)
        self._waiting_faces += shape_map(result, TopAbs_FACE).Extent()
        self._hear()
        if not self._running and self._waiting_faces >= self.batch_faces:
            self._start()

    def flush(self) -> None:
        if self._waiting:
            self._start()

    def settle(self) -> TopTools_IndexedMapOfShape:
        self._hear()
        self.abandon()
        for shape in self._valid:
            faces = shape_map(shape, TopAbs_FACE)
            for i in range(1, faces.Extent() + 1):
                self.checked.Add(faces.FindKey(i))
        self._valid = []
        return self.checked

    def _start(self) -> None:
        shapes, self._waiting, self._waiting_faces = self._waiting, [], 0
        if not room_to_fork():  # these faces are left to the check after the fuse
            return
        pid, reader = _checking_child(lambda: all(is_valid(shape, parallel=False) for shape in shapes), lowest=True)
        self._running.append((pid, reader, shapes))

    def _hear(self) -> None:
        """The children that have ended, heard (without waiting)."""
        for child in list(self._running):
            pid, reader, shapes = child
            ended = select.poll()  # not select.select, which refuses descriptors past 1023
            ended.register(reader, select.POLLIN | select.POLLHUP)
            if not ended.poll(0):
                continue
            self._running.remove(child)
            if _answer(reader, pid) is True:
                self._valid.extend(shapes)

    def abandon(self) -> None:
        for pid, reader, _ in self._running:
            kill_child(pid)
            os.close(reader)
            reap_child(pid)
        self._running = []


def _answer(reader: int, pid: int) -> bool | None:
    """A child's one-byte verdict (None: it ended without one), its pipe closed, it reaped."""
    try:
        data = os.read(reader, 1)
    except OSError:
        data = b""
    finally:
        os.close(reader)
        reap_child(pid)
    return {b"1": True, b"0": False}.get(data)


class Verdict:
    """`verdict()`: whether the shape is valid (waiting for the child, where one checks
    it); `abandon()`: the child ended unheard (the caller failing). `skip`: the faces
    found valid already (`CellChecks.checked`), which the check leaves out."""

    def __init__(self, shape: TopoDS_Shape, parallel: bool, known: bool | None = None, pid: int = 0,
                 reader: int = -1, skip: TopTools_IndexedMapOfShape | None = None):
        self.shape, self.parallel = shape, parallel
        self.known, self.pid, self.reader = known, pid, reader
        self.skip = skip
        self.apart = pid != 0
        """Whether a child checks (or checked) the shape."""

    def found_valid_before(self) -> int:
        """How many of the shape's faces the check left out, found valid already."""
        if self.skip is None:
            return 0
        faces = shape_map(self.shape, TopAbs_FACE)
        return sum(1 for i in range(1, faces.Extent() + 1) if self.skip.Contains(faces.FindKey(i)))

    def __call__(self) -> bool:
        if self.known is None:
            answer = self._hear()
            # a child that died without a word (its memory, a signal): the check here, the same verdict
            self.known = answer if answer is not None else is_valid(self.shape, self.parallel, skip=self.skip)
        return self.known

    def settled(self) -> bool | None:
        """The verdict where it is known without waiting (the shape checked here, or the
        child's answer on its pipe already); else None, the child still checking."""
        if self.known is None and self.reader >= 0:
            import select

            if select.select([self.reader], [], [], 0)[0]:
                return self()
        return self.known

    def _hear(self) -> bool | None:
        reader, pid, self.reader, self.pid = self.reader, self.pid, -1, 0
        return _answer(reader, pid)

    def abandon(self) -> None:
        if self.pid:
            kill_child(self.pid)
        if self.reader >= 0:
            os.close(self.reader)
            self.reader = -1
        self._reap()

    def _reap(self) -> None:
        if self.pid:
            reap_child(self.pid)
            self.pid = 0


def check_meanwhile(shape: TopoDS_Shape, parallel: bool = True, cells: CellChecks | None = None) -> Verdict:
    """The shape's check started: in a child on a large shape (see the module), else done
    now. `cells`: the checks of the fuse's cells (`CellChecks`), settled here; the faces
    they found valid are left out."""
    skip = cells.settle() if cells is not None else None
    skip = skip if skip is not None and skip.Extent() else None
    if not _worth_a_child(shape):
        return Verdict(shape, parallel, known=is_valid(shape, parallel, skip=skip), skip=skip)
    pid, reader = _checking_child(lambda: is_valid(shape, False, skip=skip))
    return Verdict(shape, parallel, pid=pid, reader=reader, skip=skip)


def _checking_child(check, lowest: bool = False) -> tuple[int, int]:
    """A child forked to answer `check()` in one byte on a pipe (`_answer` reads it):
    its pid and the pipe's end to read. `lowest`: at the lowest priority (nice 19)."""
    reader, writer = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        try:
            os.close(reader)
            die_with_parent()
            if lowest:
                os.nice(19)
            os.write(writer, b"1" if check() else b"0")
        finally:
            os._exit(0)  # not the parent's exit handlers, buffers or locks
    os.close(writer)
    return pid, reader


def _worth_a_child(shape: TopoDS_Shape) -> bool:
    return shape_map(shape, TopAbs_FACE).Extent() >= APART_FROM_FACES and room_to_fork()


__all__ = ["APART_FROM_FACES", "CELL_BATCH_FACES", "CellChecks", "Verdict", "check_meanwhile"]
