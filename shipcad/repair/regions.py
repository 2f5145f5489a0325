"""The general fuse by regions: the same result as one fuse, in bounded memory.

One `BOPAlgo_Builder` over a whole large model holds every interference and split of
every face at once (a 15 x 15 grid: 450 MB over the shapes themselves). By regions:

1. the model's bounding box is cut into a grid of cells over its two longest sides;
   every face of a piece (a plate; each strip face of a web) and every rod, line and
   point whose bounding box lies in one cell (give or take a tenth of a cell) goes to
   that cell, anything longer stays for the last step;
2. each cell's shapes are fused on their own, as the one fuse would (a web's faces in
   a cell as one argument, never compared with each other), and only the result and
   its history are kept: on both cores where a child can be forked, each result
   packed and unpacked by whichever process fused it (`regions_apart.py`);
3. one last fuse takes each cell's result as one argument (a cell is never compared
   with itself again) with the longer pieces: it does only the work where cells meet
   and where the long pieces run, and makes the shapes on both sides of a cell's
   border one. It is given only the part of each cell's result that another argument
   comes near, and the rest is put back as the fuse would have left it
   (`last_fuse.py`: the same bytes; the 30 x 30 grid's last fuse 12.7 -> 11.1 s).

What a piece became is its images through its cell's history, then the last fuse's.
A web whose faces went to several cells has a share in each; a sub-shape's images
are taken through every share that holds it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from OCP.Bnd import Bnd_Box
from OCP.BRepBndLib import BRepBndLib
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape, TopTools_MapOfShape

from .faces import Piece
from .fuse import FuseAnswer, FuseHistory, all_sub_shapes, compound, history_images
from .last_fuse import NEAR_FUZZY, last_fuse, near_others, near_part
from .regions_apart import CellHistory, fuse_cells

SHAPES_PER_REGION = 1500
"""Cells are sized for about this many shapes (faces, rods, lines, points) each."""
CELL_MARGIN = 0.1
"""A shape belongs to a cell if its box lies inside the cell grown by this share of its side."""


@dataclass(frozen=True)
class RegionGrid:
    origin: tuple[float, float]
    side: tuple[float, float]
    counts: tuple[int, int]
    axes: tuple[int, int]
    """The two coordinate axes (0 x, 1 y, 2 z) the cells divide."""

    def cell_of(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int] | None:
        """The cell a box lies in, None when it reaches beyond one."""
        cell = []
        for k, axis in enumerate(self.axes):
            side, count = self.side[k], self.counts[k]
            centre = 0.5 * (lo[axis] + hi[axis]) - self.origin[k]
            i = min(max(int(centre // side), 0), count - 1)
            start = i * side - CELL_MARGIN * side
            if lo[axis] - self.origin[k] < start or hi[axis] - self.origin[k] > start + side * (1 + 2 * CELL_MARGIN):
                return None
            cell.append(i)
        return cell[0], cell[1]


@dataclass
class Share:
    """One piece's part in one fuse of the first step (None: it went to the last step)."""

    history: CellHistory | None
    members: TopTools_IndexedMapOfShape | None
    """The sub-shapes of this share, where the piece has several shares."""


@dataclass
class RegionFuse(FuseAnswer):
    """The fuse's answer, as `fuse.FuseOutput` gives it: `result` and `images`."""

    result: TopoDS_Shape
    last: FuseHistory | None
    shares: dict[int, list[Share]]
    """id(piece) -> its shares."""
    warnings: list[str] = field(default_factory=list)
    valid: bool | None = None
    info: dict = field(default_factory=dict)
    verdict: object = None
    """As `fuse.FuseOutput.verdict`."""

    def _drop_history(self) -> None:
        """The cells' and the last fuse's histories."""
        self.last, self.shares = None, {}

    def images(self, shape: TopoDS_Shape, piece: Piece | None = None) -> list[TopoDS_Shape]:
        if piece is None:
            raise ValueError("internal: a fuse by regions needs the piece a shape belongs to")
        self._history_held()
        images = []
        for share in self.shares[id(piece)]:
            if share.members is not None and not share.members.Contains(shape):
                continue
            for mid in history_images(share.history, shape):
                images += history_images(self.last, mid)
        if len(images) <= 1:  # nearly every question (200,000 on the 30 x 30 grid)
            return images
        found = TopTools_IndexedMapOfShape()  # in order, each once (a web's shared edge has two shares)
        for image in images:
            found.Add(image)
        return [found.FindKey(i) for i in range(1, found.Extent() + 1)]


def box(shape: TopoDS_Shape) -> tuple[np.ndarray, np.ndarray]:
    found = Bnd_Box()
    BRepBndLib.Add_s(shape, found, False)
    x0, y0, z0, x1, y1, z1 = found.Get()
    return np.array([x0, y0, z0]), np.array([x1, y1, z1])


def piece_shapes(piece: Piece) -> list[TopoDS_Shape]:
    """What of a piece may go to different cells: a web's faces, else the piece whole."""
    return list(piece.faces) if piece.faces else [piece.shape]


def regions_for(pieces: list[Piece], per_region: int = SHAPES_PER_REGION, regions_from: int = 2 * SHAPES_PER_REGION
                ) -> RegionGrid | None:
    """The grid of cells for these pieces; None for a model of fewer than `regions_from`
    shapes, fused in one operation."""
    count = sum(len(piece_shapes(p)) for p in pieces)
    if count < regions_from:
        return None
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for piece in pieces:
        a, b = box(piece.shape)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return grid_over(lo, hi, math.ceil(count / per_region))


def grid_over(lo: np.ndarray, hi: np.ndarray, cells: int) -> RegionGrid | None:
    """About `cells` square-ish cells over the two longest sides of the box lo..hi."""
    extent = hi - lo
    axes = tuple(int(a) for a in sorted(np.argsort(-extent, kind="stable")[:2]))
    a, b = (max(float(extent[axis]), 1e-9) for axis in axes)
    side = math.sqrt(a * b / max(cells, 1))
    counts = (max(1, round(a / side)), max(1, round(b / side)))
    if counts == (1, 1):
        return None
    return RegionGrid(origin=(float(lo[axes[0]]), float(lo[axes[1]])), side=(a / counts[0], b / counts[1]),
                      counts=counts, axes=axes)


def region_fuse(pieces: list[Piece], grid: RegionGrid, fuzzy: float, parallel: bool = True,
                cell_checks=None) -> RegionFuse:
    """`cell_checks`: a `validity.CellChecks` given each cell's result once all the
    cells are fused (`regions_apart.fuse_cells`), before the last fuse."""
    cells: dict[tuple[int, int], list[tuple[int, list[TopoDS_Shape]]]] = {}
    longer: list[tuple[int, list[TopoDS_Shape]]] = []
    places: dict[int, int] = {}  # piece index -> how many shares
    boxes: dict[tuple[int, int] | None, list[np.ndarray]] = {}  # the shapes' boxes, in the order of `cells`' shapes
    for i, piece in enumerate(pieces):
        by_cell: dict[tuple[int, int] | None, list[TopoDS_Shape]] = {}
        box_of: dict[tuple[int, int] | None, list[np.ndarray]] = {}
        for shape in piece_shapes(piece):
            lo, hi = box(shape)
            cell = grid.cell_of(lo, hi)
            by_cell.setdefault(cell, []).append(shape)
            box_of.setdefault(cell, []).append(np.concatenate([lo, hi]))
        places[i] = len(by_cell)
        for cell in sorted(by_cell, key=lambda c: (c is None, c or (0, 0))):
            (longer if cell is None else cells.setdefault(cell, [])).append((i, by_cell[cell]))
            boxes.setdefault(cell, []).extend(box_of[cell])

    shares: dict[int, list[Share]] = {}
    warnings: list[str] = []

    def share(i: int, history, shapes) -> None:
        members = None
        if places[i] > 1:
            members = all_sub_shapes(shapes)
        shares.setdefault(id(pieces[i]), []).append(Share(history, members))

    order = sorted(cells)
    near = near_others({cell: np.array(boxes[cell]) for cell in order}, np.array(boxes.get(None, [])),
                       NEAR_FUZZY * fuzzy)
    del boxes  # a small array per shape (the 30 x 30 grid: 6 MB), not to be held through the last fuse
    fused_cells = fuse_cells([[argument(pieces[i], shapes) for i, shapes in cells[cell]] for cell in order], fuzzy)
    cell_results, near_parts = [], []
    for cell, (result, history, cell_warnings) in zip(order, fused_cells):
        warnings += cell_warnings
        near_images = TopTools_MapOfShape()
        flags = iter(near[cell])
        for i, shapes in cells[cell]:
            share(i, history, shapes)
            for shape in shapes:
                if next(flags):
                    for image in history_images(history, shape):
                        near_images.Add(image)
        history.let_go_of_maps()  # until the description asks, after the last fuse
        cell_results.append(result)
        near_parts.append(near_part(result, near_images))
        if cell_checks is not None:
            cell_checks.add(result)
    if cell_checks is not None:
        cell_checks.flush()
    longer_arguments = []
    for i, shapes in longer:
        share(i, None, shapes)
        longer_arguments.append(argument(pieces[i], shapes))
    fused = last_fuse(cell_results, near_parts, longer_arguments, fuzzy, parallel)
    info = {"regions": list(grid.counts), "cells_fused": len(cells), "longer_shapes": sum(len(s) for _, s in longer),
            **fused.info}
    return RegionFuse(fused.result, fused.history, shares, warnings + fused.warnings, info=info)


def argument(piece: Piece, shapes: list[TopoDS_Shape]) -> TopoDS_Shape:
    """A piece's shapes in one fuse as one argument (a web's faces are never compared
    with each other, as in the one fuse)."""
    if not piece.faces:
        return shapes[0]
    return compound(shapes)
