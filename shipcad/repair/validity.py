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
here at once (a fork and a second core are worth it only beyond `APART_FROM_FACES`
faces), and so is any shape when the system has less memory available than this
process holds (the child may come to copy as much of it) or where fork is missing.
"""
from __future__ import annotations

import os

from OCP.TopAbs import TopAbs_FACE
from OCP.TopoDS import TopoDS_Shape

from mesher.resources import die_with_parent, kill_child, reap_child, room_to_fork

from .fuse import is_valid, shape_map

APART_FROM_FACES = 5000
"""Shapes of at least this many faces are checked in a child (15 x 15 grid: 14,088 faces,
the check 3.5 s of CPU; G1: 948 faces, 0.2 s)."""


class Verdict:
    """`verdict()`: whether the shape is valid (waiting for the child, where one checks
    it); `abandon()`: the child ended unheard (the caller failing)."""

    def __init__(self, shape: TopoDS_Shape, parallel: bool, known: bool | None = None, pid: int = 0,
                 reader: int = -1):
        self.shape, self.parallel = shape, parallel
        self.known, self.pid, self.reader = known, pid, reader
        self.apart = pid != 0
        """Whether a child checks (or checked) the shape."""

    def __call__(self) -> bool:
        if self.known is None:
            answer = self._hear()
            # a child that died without a word (its memory, a signal): the check here, the same verdict
            self.known = answer if answer is not None else is_valid(self.shape, self.parallel)
        return self.known

    def _hear(self) -> bool | None:
        try:
            data = os.read(self.reader, 1)
        except OSError:
            data = b""
        finally:
            os.close(self.reader)
            self.reader = -1
            self._reap()
        return {b"1": True, b"0": False}.get(data)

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


def check_meanwhile(shape: TopoDS_Shape, parallel: bool = True) -> Verdict:
    """The shape's check started: in a child on a large shape (see the module), else done now."""
    if not _worth_a_child(shape):
        return Verdict(shape, parallel, known=is_valid(shape, parallel))
    reader, writer = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        try:
            os.close(reader)
            die_with_parent()
            os.write(writer, b"1" if is_valid(shape, parallel=False) else b"0")
        finally:
            os._exit(0)  # not the parent's exit handlers, buffers or locks
    os.close(writer)
    return Verdict(shape, parallel, pid=pid, reader=reader)


def _worth_a_child(shape: TopoDS_Shape) -> bool:
    return shape_map(shape, TopAbs_FACE).Extent() >= APART_FROM_FACES and room_to_fork()


__all__ = ["APART_FROM_FACES", "Verdict", "check_meanwhile"]
