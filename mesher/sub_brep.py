"""A BREP text holding only some faces, edges and vertices of a larger one (`sub_brep`),
written without OpenCASCADE.

A face group's meshing child reads it into a gmsh model of its own instead of cutting
the whole model down (gmsh removes an entity in time proportional to what is left, so
cutting is quadratic in the model). The geometry sections (curves, surfaces) are kept
whole: they are small beside the shape records (30 x 30 grid: 1.2 of 21.5 MB) and the
records refer to them by number. The shape records kept are those below the entities
asked for, in their file order (sub-shapes first, as the writer put them), renumbered,
under one compound: first the vertices, then the edges, then the faces, in the order
given, each with the orientation it has where the whole BREP's root first reaches it
(`TopExp_Explorer`'s, which is what gmsh gives its entity), so that the sub-model's
faces point the same way. A reader that numbers edges as it first meets them below
the faces (gmsh) can be made to number them in the order given: `edge_carrier`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .brep_text import RecordTable, read_record_table, read_text

_COMPOUND = b"Co\n\n1100000\n"
"""A compound's record, up to its sub-shapes (what OpenCASCADE writes for a root)."""
REFS_PER_LINE = 10


@dataclass(frozen=True)
class BrepSource:
    """What sub-BREPs are cut from: the text before the shape records, the records, the
    manifest's numbering of them and their orientations where the root first reaches
    them (the meshing process keeps it while the face groups are meshed: arrays, about
    100 bytes a record)."""

    head: bytes
    table: RecordTable
    faces: np.ndarray
    edges: np.ndarray
    vertices: np.ndarray
    """The records (file positions) of the faces, edges and vertices in manifest order."""
    orientation: bytes
    """Per record: its orientation where the root first reaches it (+, -, i, e)."""


def read_source(path: Path) -> BrepSource:
    """The BREP at `path`, parsed (`brep_text.BrepError` if it cannot be read without
    OpenCASCADE, e.g. located sub-shapes)."""
    text = read_text(Path(path))
    table = read_record_table(text, Path(path).name)
    header = text.data.rfind(b"\nTShapes ", 0, text.starts[b"TShapes"]) + 1
    total = text.counts[b"TShapes"]
    order, orientation = _walk(table, total - text.root)
    kinds = np.frombuffer(table.kind, dtype=np.uint8)[order]
    faces, edges, vertices = (order[kinds == ord(k)] for k in "FEV")
    return BrepSource(text.data[:header], table, faces, edges, vertices, orientation)


def _walk(table: RecordTable, root: int) -> tuple[np.ndarray, bytes]:
    """The records in the order a depth-first walk from the root first meets them
    (sub-shapes in their stored order: `TopExp::MapShapes`'s, the manifest's), and each
    one's orientation composed down from the root (`TopAbs::Compose`) where it is met."""
    start, at_child, way_child = table.child_start.tolist(), table.child_at.tolist(), table.child_way
    found = bytearray(len(table.kind))  # 0: not met yet
    order = []
    stack = [(root, 43)]  # 43: "+"
    while stack:
        at, way = stack.pop()
        if found[at]:
            continue
        found[at] = way
        order.append(at)
        for i in range(start[at + 1] - 1, start[at] - 1, -1):
            stack.append((at_child[i], _compose(way, way_child[i])))
    return np.array(order, dtype=np.int64), bytes(b or 43 for b in found)


def _compose(parent: int, child: int) -> int:
    if parent == 43:  # "+"
        return child
    if parent == 45:  # "-": forward and reversed swap
        return {43: 45, 45: 43}.get(child, child)
    return parent  # below an INTERNAL or EXTERNAL shape everything is so


def sub_brep(source: BrepSource, faces: list[int], edges: list[int], vertices: list[int],
             edge_carrier: bool = False) -> bytes:
    """The BREP text of a compound of `vertices`, `edges` and `faces` (manifest indices,
    1-based, each list in the order its entities are to be numbered) and everything
    below them. With `edge_carrier`, the compound's first face carries `edges`, in
    their order, in an INTERNAL wire (so that no reader asks it to be closed), on the
    first face's surface; the caller removes that face once read."""
    table = source.table
    roots = ([int(source.vertices[v - 1]) for v in vertices] + [int(source.edges[e - 1]) for e in edges]
             + [int(source.faces[f - 1]) for f in faces])
    kept = _below(roots, table)
    carrier = 2 if edge_carrier else 0  # its wire (number 3) and itself (number 2)
    total = len(kept) + carrier + 1  # and the compound, the last record: number 1
    number = {at: total - rank for rank, at in enumerate(kept)}
    data, way = table.data, table.child_way
    out = [source.head, b"TShapes %d\n" % total]
    for at in kept:
        lo, hi = table.child_start[at], table.child_start[at + 1]
        refs = [way[i:i + 1] + b"%d 0" % number[int(table.child_at[i])] for i in range(lo, hi)]
        out += [data[table.text_start[at]:table.text_end[at]], b"\n", _ref_lines(refs), b"\n"]
    refs = [source.orientation[at:at + 1] + b"%d 0" % number[at] for at in roots]
    if edge_carrier:
        at_edges = [int(source.edges[e - 1]) for e in edges]
        wire = [source.orientation[at:at + 1] + b"%d 0" % number[at] for at in at_edges]
        first = int(source.faces[faces[0] - 1])
        face_head = data[table.text_start[first]:table.text_end[first] - 7]  # its surface, tolerance
        out += [b"Wi\n\n0101100\n", _ref_lines(wire), b"\n", face_head, b"0101000\ni3 0 *\n"]
        refs.insert(0, b"+2 0")
    out += [_COMPOUND, _ref_lines(refs), b"\n\n+1 0\n"]
    return b"".join(out)


def _below(roots: list[int], table: RecordTable) -> list[int]:
    """The records `roots` and every record below them, in file order."""
    seen = set(roots)
    stack = list(roots)
    start, at_child = table.child_start, table.child_at
    while stack:
        at = stack.pop()
        for child in at_child[start[at]:start[at + 1]].tolist():
            if child not in seen:
                seen.add(child)
                stack.append(child)
    return sorted(seen)


def _ref_lines(refs: list[bytes]) -> bytes:
    """Sub-shape references, ten to a line as OpenCASCADE writes them, ending the record."""
    lines = [b" ".join(refs[i:i + REFS_PER_LINE]) for i in range(0, len(refs), REFS_PER_LINE)]
    return b" \n".join(lines) + (b" *" if lines else b"*")


__all__ = ["BrepSource", "read_source", "sub_brep"]
