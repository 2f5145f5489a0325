"""What an OpenCASCADE BREP text file says, read without OpenCASCADE.

The text's TShapes section holds one record per shape (its type, its geometry, a line
of seven flags, its sub-shapes as ``<orientation><number> <location>`` pairs, a lone
``*``); the writer puts sub-shapes first and numbers records from the end (number 1
is the last), and the root shape follows the records. `read_text` checks that the
file is complete (OpenCASCADE's reader, gmsh's too, loops forever on some truncated
files) and `read_numbering` walks the records from the root as `TopExp::MapShapes`
does (depth first, sub-shapes in their stored order, each shape numbered where it is
first met), which is the manifest's numbering: faces, edges and vertices, the
position of every vertex and the edges of every face.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .backends import BrepError

_HEADER = re.compile(rb"^CASCADE Topology V\d+", re.MULTILINE)
_ROOT = re.compile(rb"^([+\-ie])(\d+) (\d+)$")
_RECORD_END = re.compile(rb"(?<!\S)\*(?!\S)")
_RECORD = re.compile(rb"^(Ve|Ed|Wi|Fa|Sh|So|CS|Co)[ \t]*\r?\n(.*?)^[01]{7}[ \t]*\r?\n(.*?)(?<!\S)\*(?!\S)",
                     re.MULTILINE | re.DOTALL)
_CHILD = re.compile(rb"([+\-ie])(\d+)\s+(\d+)")
SECTIONS = (b"Locations", b"Curve2ds", b"Curves", b"Polygon3D", b"PolygonOnTriangulations", b"Surfaces",
            b"Triangulations", b"TShapes")
"""The sections of an OpenCASCADE BREP text file, in the order the writer puts them."""


@dataclass(frozen=True)
class BrepText:
    data: bytes
    counts: dict[bytes, int]
    """Each section's announced count (b"Locations", ..., b"TShapes")."""
    records_start: int
    """Offset of the first shape record."""
    root: int
    """The root shape's record number."""


@dataclass(frozen=True)
class Numbering:
    """Record numbers of the faces, edges and vertices in `TopExp::MapShapes` order."""

    faces: list[int]
    edges: list[int]
    vertices: list[int]
    vertex_xyz: np.ndarray
    """(n, 3), in the vertices' order."""
    face_edges: dict[int, list[int]]
    """Face index -> the indices of every edge below it (boundary and INTERNAL), 1-based."""


def read_text(path: Path) -> BrepText:
    """The file, checked complete: its header, every section in order, as many shape
    records as the TShapes section announces, and the root shape after them."""
    name = path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BrepError(f"{name}: cannot read the BREP: {exc.strerror or exc}") from None
    if not data.strip():
        raise BrepError(f"{name}: the BREP file is empty")
    header = _HEADER.search(data, 0, 4096)
    if header is None:
        raise BrepError(f"{name}: not an OpenCASCADE BREP text file (no 'CASCADE Topology' header)")
    position = header.end()
    counts = {}
    for section in SECTIONS:
        found = re.compile(rb"^" + section + rb" (\d+)\s*$", re.MULTILINE).search(data, position)
        if found is None:
            raise BrepError(f"{name}: the BREP is truncated or damaged: its {section.decode()} section is missing")
        position = found.end()
        counts[section] = int(found.group(1))
    announced = counts[b"TShapes"]
    start = position
    complete = 0
    for end in _RECORD_END.finditer(data, position):  # each shape record ends with a lone "*"
        complete += 1
        position = end.end()
        if complete == announced:
            break
    if complete < announced:
        raise BrepError(f"{name}: the BREP is truncated: {announced} shapes announced, {complete} complete")
    root = _ROOT.match(b" ".join(data[position:].split()))
    if not root:
        raise BrepError(f"{name}: the BREP is truncated or damaged: no root shape after its {announced} shapes")
    return BrepText(data, counts, start, int(root.group(2)))


def read_numbering(text: BrepText, name: str = "geometry.brep") -> Numbering:
    """The manifest's numbering of the shapes below the root (`TopExp::MapShapes`).
    Shapes with a location are not handled here (a caller reads such a file with
    OpenCASCADE): `BrepError` if one is met."""
    total = text.counts[b"TShapes"]
    kinds, bodies, children = [], [], []
    for record in _RECORD.finditer(text.data, text.records_start):
        kinds.append(record.group(1))
        bodies.append(record.group(2))
        refs = []
        for orientation, number, location in _CHILD.findall(record.group(3)):
            if location != b"0":
                raise BrepError(f"{name}: shape record {total - len(kinds) + 1} has located sub-shapes")
            refs.append(total - int(number))  # record number -> position in the file
        children.append(refs)
        if len(kinds) == total:
            break
    if len(kinds) != total:
        raise BrepError(f"{name}: the BREP is damaged: {len(kinds)} of its {total} shape records are readable")
    if not 1 <= text.root <= total:
        raise BrepError(f"{name}: the BREP is damaged: its root shape {text.root} is not one of its {total} shapes")
    order = {b"Fa": [], b"Ed": [], b"Ve": []}
    seen = bytearray(total)
    stack = [total - text.root]
    while stack:  # depth first, children in their stored order, each shape once
        at = stack.pop()
        if seen[at]:
            continue
        seen[at] = 1
        found = order.get(kinds[at])
        if found is not None:
            found.append(at)
        stack.extend(reversed(children[at]))
    edge_index = {at: i for i, at in enumerate(order[b"Ed"], start=1)}
    face_edges = {i: _edges_below(at, kinds, children, edge_index) for i, at in enumerate(order[b"Fa"], start=1)}
    xyz = np.array([_vertex_point(bodies[at], name) for at in order[b"Ve"]], dtype=float).reshape(-1, 3)
    return Numbering(order[b"Fa"], order[b"Ed"], order[b"Ve"], xyz, face_edges)


def _edges_below(face: int, kinds, children, edge_index) -> list[int]:
    edges, stack, seen = set(), [face], set()
    while stack:
        at = stack.pop()
        if at in seen:
            continue
        seen.add(at)
        if kinds[at] == b"Ed":
            edges.add(edge_index[at])
        else:
            stack.extend(children[at])
    return sorted(edges)


def _vertex_point(body: bytes, name: str) -> tuple[float, float, float]:
    """A vertex record's body: its tolerance line, then its point."""
    lines = body.split(b"\n")
    try:
        x, y, z = (float(v) for v in lines[1].split())
    except (IndexError, ValueError):
        raise BrepError(f"{name}: the BREP is damaged: a vertex record has no point") from None
    return x, y, z


__all__ = ["BrepText", "Numbering", "SECTIONS", "read_numbering", "read_text"]
