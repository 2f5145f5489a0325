"""The cells of a fuse by regions shared with a forked child, on the second core.

A fuse by regions (`regions.region_fuse`) fuses its cells one after the other, each on
its own, before the last fuse joins them: on the 30 x 30 grid 35 cells, 15 s on
OCCT's threads (1.3 cores), the rest of the second core left to the cells' checks. Where a child can be forked (`two_processes.can_fork`),
it fuses cells from the back of the list while this process fuses them from the front
(`CellQueue`), and every cell comes back as bytes (`PackedCell`):

- the result as OCCT's binary format writes it (`BinTools`: every coordinate,
  tolerance and curve, the shapes it shares still shared; two cells' copies of a web's
  shared edge are two edges until the last fuse makes them one, and each cell holds its
  own copy of a surface or curve several cells use, as geometry.brep then does);
- its history as index tables: every sub-shape of the cell's arguments that the
  repair may ask about (vertices, edges, faces) by its place in the arguments' map of
  sub-shapes, kept (its place in the result's map), modified (its images' places and
  orientations) or removed. The arguments are this process's own shapes (the child
  holds them as they were at the fork), so that their places are the same here.

Reading a shape back can move the last bit of a direction, so every cell is packed and
unpacked, by whichever process fused it and whether or not a child could be forked:
the repair's bytes never depend on which process fused a cell
(`tests/test_regions_apart.py`). Both fuse on one thread: a forked child has none of
OCCT's thread pool (`validity`), and a cell fused on threads must not come out other
than one fused on one. A child that dies unheard leaves the cells it took to this
process; a cell whose fuse fails fails the repair as it did, the first in the cells'
order.
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from functools import partial

import numpy as np
from OCP.BinTools import BinTools
from OCP.TopAbs import TopAbs_Orientation
from OCP.TopoDS import TopoDS_Shape

from ..errors import GeometryError
from .fuse import WITH_HISTORY, all_sub_shapes, general_fuse_shapes
from .two_processes import ForkedWork, TwoEndQueue, can_fork


@dataclass(frozen=True)
class PackedCell:
    """One cell's fuse as bytes and index tables (places are 1-based, as OCCT's maps')."""

    result: bytes
    kept: tuple[list[int], list[int]]
    """The places of the arguments' sub-shapes the fuse kept, and theirs in the result."""
    modified: list[tuple[int, tuple[tuple[int, int], ...]]]
    """(an argument's sub-shape, its images as (place in the result, orientation))."""
    removed: list[int]
    warnings: list[str]
    failure: str | None = None
    """The message of a fuse that failed (then nothing else is set)."""
    sub_shapes: int = 0
    """How many sub-shapes the arguments' map holds (the last place)."""


class CellHistory:
    """What became of a cell's arguments and their sub-shapes in its unpacked result,
    answered as `fuse.FuseHistory` answers it: a shape kept is answered as asked, a
    modified shape by its images as they were turned, a shape the cell never met as
    itself."""

    def __init__(self, packed: PackedCell, arguments: list[TopoDS_Shape], result: TopoDS_Shape):
        self._arguments, self._result = arguments, result
        self._met = self._places = None
        # per place in the arguments' map: 0 itself (a kind without history), > 0 kept (its
        # place in the result), -1 removed, <= -2 modified (its images are rows -2 - fate of
        # `_first` on): one array, not a map bound entry by entry (the 30 x 30 grid's cells:
        # 578,000 sub-shapes). The images are kept as their places in the result and
        # orientations, made shapes when asked for: as shapes, a Python object each, they
        # were 35 MB of the repair's peak, the last fuse
        fates = np.zeros(packed.sub_shapes + 1, dtype=np.int64)
        kept_met, kept_places = packed.kept
        fates[np.asarray(kept_met, dtype=np.int64)] = kept_places
        fates[np.asarray(packed.removed, dtype=np.int64)] = -1
        first, rows = [0], []
        for place, images in packed.modified:
            fates[place] = -1 - len(first)
            rows += images
            first.append(len(rows))
        self._first = np.array(first, dtype=np.int64)
        self._image_rows = np.array(rows, dtype=np.int64).reshape(-1, 2)
        """(place in the result, orientation) of every modified shape's images, in turn."""
        self._fates = fates

    def let_go_of_maps(self) -> None:
        """Free the maps of the arguments' and the result's sub-shapes until the next
        question, which maps them again: the same places, as the same shapes are walked
        in the same order. Held by every cell through the last fuse, they were about 70
        bytes an entry of the repair's peak (the 30 x 30 grid's 35 cells: 579,000 entries in
        the two maps, 40 MB, for 0.35 s of mapping them again)."""
        self._met = self._places = None

    def images(self, shape: TopoDS_Shape) -> list[TopoDS_Shape]:
        if self._met is None:
            self._met, self._places = all_sub_shapes(self._arguments), all_sub_shapes([self._result])
        fate = int(self._fates[self._met.FindIndex(shape)])  # place 0: never met by this cell
        if fate == 0:
            return [shape]
        if fate > 0:
            return [self._places.FindKey(fate).Oriented(shape.Orientation())]
        if fate == -1:
            return []
        row = -2 - fate
        find_key = self._places.FindKey
        return [find_key(place).Oriented(_ORIENTATIONS[turned])
                for place, turned in self._image_rows[self._first[row]:self._first[row + 1]].tolist()]


_ORIENTATIONS = tuple(TopAbs_Orientation(k) for k in range(4))
"""`TopAbs_Orientation` by its value (FORWARD, REVERSED, INTERNAL, EXTERNAL)."""


def pack(arguments: list[TopoDS_Shape], fuzzy: float) -> PackedCell:
    """The fuse of one cell's arguments, packed."""
    try:
        fused = general_fuse_shapes(arguments, fuzzy, parallel=False, store=False)
    except GeometryError as exc:
        return PackedCell(b"", ([], []), [], [], [], failure=str(exc))
    met, places, history = all_sub_shapes(arguments), all_sub_shapes([fused.result]), fused.history
    kept_met, kept_places, modified, removed = [], [], [], []
    for place in range(1, met.Extent() + 1):
        shape = met.FindKey(place)
        if shape.ShapeType() not in WITH_HISTORY:
            continue
        images = None if history is None else history.modified(shape)
        if images is not None:
            modified.append((place, tuple((places.FindIndex(i), int(i.Orientation())) for i in images)))
        elif history is not None and history.removed(shape):
            removed.append(place)
        else:  # kept: the result holds it
            kept_met.append(place)
            kept_places.append(places.FindIndex(shape))
    data = io.BytesIO()
    BinTools.Write_s(fused.result, data)
    return PackedCell(data.getvalue(), (kept_met, kept_places), modified, removed, list(fused.warnings),
                      sub_shapes=met.Extent())


def unpack(packed: PackedCell, arguments: list[TopoDS_Shape]) -> tuple[TopoDS_Shape, CellHistory]:
    result = TopoDS_Shape()
    BinTools.Read_s(result, io.BytesIO(packed.result))
    return result, CellHistory(packed, arguments, result)


class CellQueue(TwoEndQueue):
    """The cells to fuse, by their place in the cells' order (`TwoEndQueue`)."""


class CellsApart(ForkedWork):
    """A child forked now fuses cells from the back of `queue` until it is empty;
    `results()` -> place -> `PackedCell` of the cells it took, or None where it ended
    unheard (`CellQueue.taken_from_back` then says which cells it had taken)."""

    def __init__(self, queue: CellQueue, cells: list[list[TopoDS_Shape]], fuzzy: float):
        super().__init__(partial(fuse_taken, queue.take_back, cells, fuzzy))


def fuse_taken(take, cells: list[list[TopoDS_Shape]], fuzzy: float, then=None) -> dict:
    """The cells fused and packed as `take()` gives their places, until it gives None:
    place -> the `PackedCell`, or what `then(place, packed)` makes of it."""
    done = {}
    while (place := take()) is not None:
        packed = pack(cells[place], fuzzy)
        done[place] = packed if then is None else then(place, packed)
    return done


def fuse_cells(cells: list[list[TopoDS_Shape]], fuzzy: float) -> list[tuple[TopoDS_Shape, CellHistory, list[str]]]:
    """Each cell's arguments fused (with a child where one can be forked), packed and
    unpacked: (result, history, warnings) in the cells' order. This process unpacks the
    cells it fused as it goes (the child takes more cells meanwhile), the child's once
    it has ended."""
    def unpacked(place: int, cell: PackedCell):
        if cell.failure is not None:
            return cell
        return (*unpack(cell, cells[place]), cell.warnings)

    try:
        queue = CellQueue(list(range(len(cells))), shared=len(cells) >= 2 and can_fork())
    except OSError:  # no shared semaphore here (a system without /dev/shm): no child either
        queue = CellQueue(list(range(len(cells))), shared=False)
    child = CellsApart(queue, cells, fuzzy) if queue.shared else None
    try:
        done = fuse_taken(queue.take_front, cells, fuzzy, unpacked)
        if child is not None:
            answer = child.results()
            if answer is None:  # the child ended unheard: the cells it took are fused here
                answer = fuse_taken(partial(next, iter(queue.taken_from_back()), None), cells, fuzzy)
            child = None
            done.update(answer)
    finally:
        if child is not None:
            child.abandon()
    out = []
    for place in range(len(cells)):
        cell = done[place]
        if isinstance(cell, PackedCell):
            if cell.failure is not None:
                raise GeometryError(cell.failure)
            cell = unpacked(place, cell)
        out.append(cell)
    return out


__all__ = ["CellHistory", "CellQueue", "CellsApart", "PackedCell", "fuse_cells", "fuse_taken", "pack", "unpack"]
