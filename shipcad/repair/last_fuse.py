"""The last fuse of a fuse by regions, given only what can meet there.

The last fuse (`regions.region_fuse`, step 3) joins the cells' results and the longer
pieces. A cell is never compared with itself again, so of its result the fuse only
ever touches what another argument comes near: the shapes along its borders and under
the long pieces. The rest comes out of the fuse as it went in, yet the fuse paid for
every one of them (its data structure, its tolerances' pass over the whole result,
its history).

So the last fuse is given, of each cell's result, only the faces, edges and vertices
made from a piece's shape whose box comes within `near` of another cell's or a longer
piece's (`near_others`: the boxes the cells were chosen by; a shape's fused images lie
within its box and the fuse's tolerance; on the 30 x 30 grid 46% of the cells' faces,
edges and vertices), and the result is put together as the fuse would have made it
from the whole of each cell (`last_fuse`, `_image`): each compound whose
contents the fuse changed made anew, in its order, from its contents' images turned as
their originals were, and kept where nothing in it changed (OCCT's `BOPAlgo_Builder`
images of compounds); the arguments' images in the order of their kinds (vertices,
edges, faces, then compounds). What the fuse never met it answers as kept, which is
what the whole fuse answers for it. The same bytes as the fuse of the whole cells
(`tests/test_last_fuse.py`; the 30 x 30 grid's last fuse 12.8 -> 10.1 s, 15.4 -> 11.9 s
of CPU, and 1.0 s to find the near parts and put the result together); where the
fuse's result is not laid out as expected, the whole cells are fused after all.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from OCP.TopAbs import TopAbs_COMPOUND
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_MapOfShape

from .fuse import FuseOutput, children, compound, general_fuse_shapes

NEAR_FUZZY = 4.0
"""Two shapes' boxes within this many fuzzy values (each grown by half of it) may meet
in the last fuse: the cells' fuses move a vertex and raise a tolerance by up to the
fuzzy value each side, and the last fuse compares boxes grown by it."""


def near_others(cells: dict, longer: np.ndarray, near: float) -> dict:
    """Per cell, which of its shapes' boxes come within `near` of a box of another
    cell's shape or of a longer piece's: `cells` maps a cell to its shapes' boxes
    (n, 6: low corner, high corner), `longer` holds the longer pieces' (m, 6); each
    cell's answer is an (n,) array of flags."""
    grown = {cell: _grown(boxes, near / 2) for cell, boxes in cells.items()}
    longer = _grown(longer.reshape(-1, 6), near / 2)
    hulls = {cell: _hull(boxes) for cell, boxes in grown.items()}
    answer = {}
    for cell, boxes in grown.items():
        flags = np.zeros(len(boxes), dtype=bool)
        hull = hulls[cell]
        for other, other_hull in hulls.items():
            if other == cell or not _overlap(hull, other_hull[None])[0]:
                continue
            mine = np.flatnonzero(~flags & _overlap(other_hull, boxes))
            theirs = grown[other][_overlap(hull, grown[other])]
            if len(mine) and len(theirs):
                flags[mine] = _any_overlap(boxes[mine], theirs)
        theirs = longer[_overlap(hull, longer)] if len(longer) else longer
        mine = np.flatnonzero(~flags)
        if len(mine) and len(theirs):
            flags[mine] = _any_overlap(boxes[mine], theirs)
        answer[cell] = flags
    return answer


def _grown(boxes: np.ndarray, by: float) -> np.ndarray:
    return np.hstack([boxes[:, :3] - by, boxes[:, 3:] + by])


def _hull(boxes: np.ndarray) -> np.ndarray:
    return np.hstack([boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)])


def _overlap(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Which of `boxes` overlap `box`."""
    return np.all(boxes[:, :3] <= box[3:], axis=1) & np.all(boxes[:, 3:] >= box[:3], axis=1)


def _any_overlap(boxes: np.ndarray, others: np.ndarray, rows: int = 512) -> np.ndarray:
    """Per box of `boxes`, whether any of `others` overlaps it (in blocks of rows)."""
    out = np.zeros(len(boxes), dtype=bool)
    for start in range(0, len(boxes), rows):
        block = boxes[start:start + rows]
        out[start:start + rows] = np.any(np.all(block[:, None, :3] <= others[None, :, 3:], axis=2)
                                         & np.all(block[:, None, 3:] >= others[None, :, :3], axis=2), axis=1)
    return out


@dataclass
class NearPart:
    """What of one cell's result goes to the last fuse: its shapes met (in the order a
    walk of the result meets them) and the compounds that hold any of them."""

    shapes: list[TopoDS_Shape]
    holders: TopTools_MapOfShape


def near_part(result: TopoDS_Shape, near: TopTools_MapOfShape) -> NearPart:
    """The faces, edges and vertices of a cell's `result` that `near` holds, in order."""
    part = NearPart([], TopTools_MapOfShape())

    def walk(shape: TopoDS_Shape) -> bool:
        held = False
        for child in children(shape):
            if child.ShapeType() == TopAbs_COMPOUND:
                held |= walk(child)
            elif near.Contains(child):
                part.shapes.append(child)
                held = True
        if held:
            part.holders.Add(shape)
        return held

    walk(result)
    return part


def _image(shape: TopoDS_Shape, part: NearPart, history) -> tuple[list[TopoDS_Shape], bool]:
    """What the fuse of the whole cell would make of a compound (or a shape) of the
    cell's result, and whether that is new."""
    if shape.ShapeType() != TopAbs_COMPOUND:
        modified = history.modified(shape) if history is not None else None
        if modified is not None:
            return list(modified), True
        if history is not None and history.removed(shape):
            return [], True
        return [shape], False
    if not part.holders.Contains(shape):
        return [shape], False
    contents, changed = [], False
    for child in children(shape):
        images, new = _image(child, part, history)
        if new:
            changed = True
            contents += [image.Oriented(child.Orientation()) for image in images]
        else:
            contents.append(child)
    if not changed:
        return [shape], False
    return [compound(contents)], True


def last_fuse(cell_results: list[TopoDS_Shape], near_parts: list[NearPart], longer: list[TopoDS_Shape],
              fuzzy: float, parallel: bool = True) -> FuseOutput:
    """The fuse of the cells' results (whole) with the longer pieces' arguments, run on
    the cells' near parts (`near_part`, one per cell, in order)."""
    whole = cell_results + longer
    if len(whole) < 2:
        return general_fuse_shapes(whole, fuzzy, parallel, store=False)
    given = [compound(p.shapes) for p in near_parts if p.shapes]
    longer_compounds = sum(1 for a in longer if a.ShapeType() == TopAbs_COMPOUND)
    fused = general_fuse_shapes(given + longer, fuzzy, parallel, store=False)
    if fused.history is None:  # one argument, which meets nothing: every argument as it was, in the kinds' order
        return FuseOutput(None, compound(in_kinds_order(whole)), fused.warnings)
    out = children(fused.result)
    first = next((k for k, s in enumerate(out) if s.ShapeType() == TopAbs_COMPOUND), len(out))
    laid_out = (len(out) - first == len(given) + longer_compounds
                and all(s.ShapeType() == TopAbs_COMPOUND for s in out[first:]))
    if not laid_out:
        fused = general_fuse_shapes(whole, fuzzy, parallel, store=False)
        fused.info["last_fuse"] = "whole cells (the near parts' result was not laid out as expected)"
        return fused
    cells = [_image(r, p, fused.history)[0][0] if p.shapes else r for r, p in zip(cell_results, near_parts)]
    result = compound(out[:first] + cells + out[first + len(given):])
    return FuseOutput(fused.history, result, fused.warnings,
                      info={"last_fuse_shapes": sum(len(p.shapes) for p in near_parts)})


def in_kinds_order(arguments: list[TopoDS_Shape]) -> list[TopoDS_Shape]:
    """Arguments in the order a general fuse puts their images in its result: by kind,
    vertices first and compounds last (`TopAbs_ShapeEnum` from the highest), each kind
    in the arguments' order."""
    return sorted(arguments, key=lambda a: -int(a.ShapeType()))


__all__ = ["NEAR_FUZZY", "NearPart", "in_kinds_order", "last_fuse", "near_others", "near_part"]
