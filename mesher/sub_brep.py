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

from .brep_text import Numbering, read_numbering, read_text

_COMPOUND = b"Co\n\n1100000\n"
"""A compound's record, up to its sub-shapes (what OpenCASCADE writes for a root)."""
REFS_PER_LINE = 10


@dataclass(frozen=True)
class BrepSource:
    """What sub-BREPs are cut from: the text before the shape records, the records, and
    the manifest's numbering of them."""

    head: bytes
    numbering: Numbering
    orientation: list[bytes]
    """Per record (file position): its orientation where the root first reaches it."""


def read_source(path: Path) -> BrepSource:
    """The BREP at `path`, parsed (`brep_text.BrepError` if it cannot be read without
    OpenCASCADE, e.g. located sub-shapes)."""
    text = read_text(Path(path))
    numbering = read_numbering(text, Path(path).name)
    header = text.data.rfind(b"\nTShapes ", 0, text.starts[b"TShapes"]) + 1
    total = text.counts[b"TShapes"]
    return BrepSource(text.data[:header], numbering, _first_orientations(numbering, total - text.root))


def _first_orientations(numbering: Numbering, root: int) -> list[bytes]:
    """Each record's orientation composed down from the root (`TopAbs::Compose`) where a
    depth-first walk (sub-shapes in their stored order) first meets it."""
    records = numbering.records
    found: list[bytes | None] = [None] * len(records.kinds)
    stack = [(root, b"+")]
    while stack:
        at, way = stack.pop()
        if found[at] is not None:
            continue
        found[at] = way
        below = [(child, _compose(way, records.orientations[at][i:i + 1]))
                 for i, child in enumerate(records.children[at])]
        stack.extend(reversed(below))
    return [way or b"+" for way in found]


def _compose(parent: bytes, child: bytes) -> bytes:
    if parent == b"+":
        return child
    if parent == b"-":
        return {b"+": b"-", b"-": b"+"}.get(child, child)
    return parent  # below an INTERNAL or EXTERNAL shape everything is so


def sub_brep(source: BrepSource, faces: list[int], edges: list[int], vertices: list[int],
             edge_carrier: bool = False) -> bytes:
    """The BREP text of a compound of `vertices`, `edges` and `faces` (manifest indices,
    1-based, each list in the order its entities are to be numbered) and everything
    below them. With `edge_carrier`, the compound's first face carries `edges`, in
    their order, in an INTERNAL wire (so that no reader asks it to be closed), on the
    first face's surface; the caller removes that face once read."""
    numbering = source.numbering
    records = numbering.records
    roots = ([numbering.vertices[v - 1] for v in vertices] + [numbering.edges[e - 1] for e in edges]
             + [numbering.faces[f - 1] for f in faces])
    kept = _below(roots, records.children)
    carrier = 2 if edge_carrier else 0  # its wire (number 3) and itself (number 2)
    total = len(kept) + carrier + 1  # and the compound, the last record: number 1
    number = {at: total - rank for rank, at in enumerate(kept)}
    out = [source.head, b"TShapes %d\n" % total]
    for at in kept:
        refs = [records.orientations[at][i:i + 1] + b"%d 0" % number[child]
                for i, child in enumerate(records.children[at])]
        out += [records.bodies[at].lstrip(b"\r\n"), records.flags[at], b"\n", _ref_lines(refs), b"\n"]
    refs = [source.orientation[at] + b"%d 0" % number[at] for at in roots]
    if edge_carrier:
        at_edges = [numbering.edges[e - 1] for e in edges]
        wire = [source.orientation[at] + b"%d 0" % number[at] for at in at_edges]
        face_head = records.bodies[numbering.faces[faces[0] - 1]].lstrip(b"\r\n")  # its surface, tolerance
        out += [b"Wi\n\n0101100\n", _ref_lines(wire), b"\n", face_head, b"0101000\ni3 0 *\n"]
        refs.insert(0, b"+2 0")
    out += [_COMPOUND, _ref_lines(refs), b"\n\n+1 0\n"]
    return b"".join(out)


def _below(roots: list[int], children: list[list[int]]) -> list[int]:
    """The records `roots` and every record below them, in file order."""
    seen = set(roots)
    stack = list(roots)
    while stack:
        for child in children[stack.pop()]:
            if child not in seen:
                seen.add(child)
                stack.append(child)
    return sorted(seen)


def _ref_lines(refs: list[bytes]) -> bytes:
    """Sub-shape references, ten to a line as OpenCASCADE writes them, ending the record."""
    lines = [b" ".join(refs[i:i + REFS_PER_LINE]) for i in range(0, len(refs), REFS_PER_LINE)]
    return b" \n".join(lines) + (b" *" if lines else b"*")


__all__ = ["BrepSource", "read_source", "sub_brep"]
