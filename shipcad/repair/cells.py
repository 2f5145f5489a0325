"""The cells of a fuse by regions (`regions.py`), fused in forked child processes.

Each cell's fuse is independent of the others, so `jobs` children fuse them at once,
one cell each, with OCCT's own threads off (a child forked from a process whose OCCT
thread pool has started would wait for those threads forever; see
`shipcad/repair_process.py`). A child sends back its result in OCCT's binary BREP
(`BinTools`: every number exact) and its history as index maps: for every sub-shape
of its arguments (`TopExp::MapShapes` order, the same in both processes), the indices
of its images in the result's own `MapShapes` order and their orientations. This
process reads the result and answers images from those maps (`CellHistory`).

With one job the cells are fused here and go through the same binary text and maps,
so that the last fuse gets the same shapes whatever the number of processes: a
result read back shares no sub-shape with another cell's or with the longer pieces
(a web's edge between its faces in two cells is two edges, one in each cell's
result, until the last fuse merges them), and the output must not depend on that.
"""
from __future__ import annotations

import io
import os
import pickle
import signal
import sys
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait

import numpy as np
from OCP.BinTools import BinTools
from OCP.TopAbs import TopAbs_Orientation
from OCP.TopExp import TopExp
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape

from ..errors import GeometryError
from .fuse import FuseOutput, compound, general_fuse_shapes

KEPT = -1
"""`counts` entry: the shape is in the result as it is (answered in the orientation asked)."""
ELSEWHERE = -2
"""`counts` entry: a shape no image stands for in the result (a wire): answered as itself."""
_ORIENTATIONS = list(TopAbs_Orientation.__members__.values())


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def can_fork() -> bool:
    return hasattr(os, "fork") and sys.platform.startswith("linux")


@dataclass
class CellHistory:
    """What became of the sub-shapes of one cell's arguments, in the result read back."""

    arguments: TopTools_IndexedMapOfShape
    result: TopTools_IndexedMapOfShape
    first: np.ndarray
    counts: np.ndarray
    images_at: np.ndarray
    orientations: np.ndarray

    def images(self, shape: TopoDS_Shape) -> list[TopoDS_Shape]:
        i = self.arguments.FindIndex(shape)
        if i == 0:
            return [shape]
        count, first = int(self.counts[i]), int(self.first[i])
        if count == ELSEWHERE:
            return [shape]
        if count == KEPT:
            return [self.result.FindKey(first).Oriented(shape.Orientation())]
        return [self.result.FindKey(int(self.images_at[k])).Oriented(_ORIENTATIONS[int(self.orientations[k])])
                for k in range(first, first + count)]


def encoded(arguments: list[TopoDS_Shape], fused: FuseOutput) -> dict:
    """A cell's fuse as plain data: the result's binary BREP and its history as index maps."""
    inputs = _map_of(arguments)
    result = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(fused.result, result)
    n = inputs.Extent() + 1
    first, counts = np.zeros(n, np.int64), np.zeros(n, np.int64)
    images_at: list[int] = []
    orientations: list[int] = []
    for i in range(1, n):
        shape = inputs.FindKey(i)
        images = fused.images(shape)
        if len(images) == 1 and images[0].IsEqual(shape):
            j = result.FindIndex(shape)
            first[i], counts[i] = (j, KEPT) if j else (0, ELSEWHERE)
            continue
        first[i], counts[i] = len(images_at), len(images)
        for image in images:
            j = result.FindIndex(image)
            if j == 0:
                raise GeometryError("internal: a cell's fuse gave an image outside its result")
            images_at.append(j)
            orientations.append(_ORIENTATIONS.index(image.Orientation()))
    stream = io.BytesIO()
    BinTools.Write_s(fused.result, stream)
    return {"brep": stream.getvalue(), "first": first, "counts": counts,
            "images_at": np.array(images_at, np.int64), "orientations": np.array(orientations, np.int8),
            "warnings": list(fused.warnings)}


def decoded(arguments: list[TopoDS_Shape], data: dict) -> FuseOutput:
    shape = TopoDS_Shape()
    BinTools.Read_s(shape, io.BytesIO(data["brep"]))
    result = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, result)
    history = CellHistory(_map_of(arguments), result, data["first"], data["counts"], data["images_at"],
                          data["orientations"])
    return FuseOutput(history, shape, data["warnings"])


def _map_of(arguments: list[TopoDS_Shape]) -> TopTools_IndexedMapOfShape:
    found = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(compound(arguments), found)
    return found


def fuse_cells(cells: list[list[TopoDS_Shape]], fuzzy: float, jobs: int = 1) -> list[FuseOutput]:
    """Each cell's arguments fused on their own, in order; `jobs` children at once (one
    job: here). The same results either way (see the module's note)."""
    if jobs <= 1 or len(cells) < 2 or not can_fork():
        return [decoded(arguments, encoded(arguments, general_fuse_shapes(arguments, fuzzy, parallel=False)))
                for arguments in cells]
    return _in_children(cells, fuzzy, jobs)


def _in_children(cells: list[list[TopoDS_Shape]], fuzzy: float, jobs: int) -> list[FuseOutput]:
    results: list[FuseOutput | None] = [None] * len(cells)
    running: dict[Connection, tuple[int, int]] = {}  # channel -> (cell, pid)
    waiting = list(range(len(cells)))
    try:
        while waiting or running:
            while waiting and len(running) < jobs:
                k = waiting.pop(0)
                read_end, write_end = os.pipe()
                pid = os.fork()
                if pid == 0:
                    os.close(read_end)
                    _child(cells[k], fuzzy, Connection(write_end))
                os.close(write_end)
                running[Connection(read_end)] = (k, pid)
            for channel in wait(list(running)):
                k, pid = running.pop(channel)
                try:
                    kind, payload = pickle.loads(channel.recv_bytes())
                except EOFError:
                    kind, payload = "error", None
                finally:
                    channel.close()
                _, status = os.waitpid(pid, 0)
                if kind == "error":
                    raise GeometryError(payload or f"the fuse of region cell {k + 1} ended without a result "
                                                   f"(status {status})")
                results[k] = decoded(cells[k], payload)
    finally:
        for channel, (_, pid) in running.items():  # interrupted or failed: the others go too
            channel.close()
            try:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
            except OSError:
                pass
    return results  # type: ignore[return-value]


def _child(arguments: list[TopoDS_Shape], fuzzy: float, channel: Connection) -> None:
    code = 0
    try:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler raises for the parent's own cleanup
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        message = ("done", encoded(arguments, general_fuse_shapes(arguments, fuzzy, parallel=False)))
    except GeometryError as exc:
        message = ("error", str(exc))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to be raised there
        message = ("error", f"the fuse of a region cell failed: {type(exc).__name__}: {exc}")
    try:
        channel.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))
    except OSError:
        code = 1
    finally:
        os._exit(code)
