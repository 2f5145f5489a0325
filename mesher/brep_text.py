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
_FLAGS = re.compile(rb"^[01]{7}[ \t]*\r?$", re.MULTILINE)
_KINDS = (b"Ve", b"Ed", b"Wi", b"Fa", b"Sh", b"So", b"CS", b"Co")
_CURVE_3D = re.compile(rb"^1 +(\d+) +(\d+) +(\S+) +(\S+)[ \t]*\r?$", re.MULTILINE)
SECTIONS = (b"Locations", b"Curve2ds", b"Curves", b"Polygon3D", b"PolygonOnTriangulations", b"Surfaces",
            b"Triangulations", b"TShapes")
"""The sections of an OpenCASCADE BREP text file, in the order the writer puts them."""


@dataclass(frozen=True)
class BrepText:
    data: bytes
    counts: dict[bytes, int]
    """Each section's announced count (b"Locations", ..., b"TShapes")."""
    starts: dict[bytes, int]
    """Offset of each section's first entry (just after its header line)."""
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
    edge_curves: list[tuple[int, float, float] | None]
    """Per edge: its 3D curve (1-based index in the Curves section) and parameter range."""


def _edge_curve(body: bytes) -> tuple[int, float, float] | None:
    """An edge record's 3D curve representation ("1 curve location first last")."""
    found = _CURVE_3D.search(body)
    if found is None or found.group(2) != b"0":
        return None
    return int(found.group(1)), float(found.group(3)), float(found.group(4))


def edge_lengths_and_midpoints(text: BrepText, numbering: Numbering) -> np.ndarray:
    """(m, 4): length and midpoint (the point at mid-parameter) of every edge whose 3D
    curve is a line or a circle, from the text; NaN rows for the others (a caller asks a
    kernel). The Curves section is read only when all its curves are lines or circles,
    one line each."""
    out = np.full((len(numbering.edges), 4), np.nan)
    curves = _simple_curves(text)
    if curves is None:
        return out
    for i, rep in enumerate(numbering.edge_curves):
        if rep is None or not 1 <= rep[0] <= len(curves):
            continue
        curve, first, last = curves[rep[0] - 1], rep[1], rep[2]
        middle = 0.5 * (first + last)
        if curve[0] == 1:  # line: origin, unit direction
            origin, direction = curve[1:4], curve[4:7]
            out[i, 0] = abs(last - first) * np.linalg.norm(direction)
            out[i, 1:] = origin + middle * direction
        elif curve[0] == 2:  # circle: centre, axis, x and y directions, radius
            centre, x_dir, y_dir, radius = curve[1:4], curve[7:10], curve[10:13], curve[13]
            out[i, 0] = abs(last - first) * radius
            out[i, 1:] = centre + radius * (np.cos(middle) * x_dir + np.sin(middle) * y_dir)
    return out


def _simple_curves(text: BrepText) -> list[np.ndarray] | None:
    count = text.counts[b"Curves"]
    end = text.data.find(b"\nPolygon3D ", text.starts[b"Curves"])
    lines = text.data[text.starts[b"Curves"]:end].split(b"\n")
    lines = [line for line in lines if line.strip()]
    if len(lines) != count:
        return None
    curves = []
    for line in lines:
        values = line.split()
        if (values[0], len(values)) not in ((b"1", 7), (b"2", 14)):
            return None
        curves.append(np.array([float(v) for v in values]))
    return curves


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
    counts, starts = {}, {}
    for section in SECTIONS:
        found = re.compile(rb"^" + section + rb" (\d+)\s*$", re.MULTILINE).search(data, position)
        if found is None:
            raise BrepError(f"{name}: the BREP is truncated or damaged: its {section.decode()} section is missing")
        position = found.end()
        counts[section] = int(found.group(1))
        starts[section] = position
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
    return BrepText(data, counts, starts, start, int(root.group(2)))


def read_numbering(text: BrepText, name: str = "geometry.brep") -> Numbering:
    """The manifest's numbering of the shapes below the root (`TopExp::MapShapes`).
    Shapes with a location are not handled here (a caller reads such a file with
    OpenCASCADE): `BrepError` if one is met."""
    total = text.counts[b"TShapes"]
    kinds, bodies, children = _records(text, name)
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
    edge_curves = [_edge_curve(bodies[at]) for at in order[b"Ed"]]
    return Numbering(order[b"Fa"], order[b"Ed"], order[b"Ve"], xyz, face_edges, edge_curves)


def _records(text: BrepText, name: str) -> tuple[list[bytes], list[bytes], list[list[int]]]:
    """Each shape record's type, its geometry lines and its sub-shapes (file positions),
    in file order. Records end with a lone "*"; the sub-shapes follow its flags line."""
    total = text.counts[b"TShapes"]
    chunks = text.data[text.records_start:].split(b"*", total)[:total]
    kinds, bodies, children = [], [], []
    for position, chunk in enumerate(chunks):
        flags = _FLAGS.search(chunk)
        head = chunk.lstrip()[:2]
        if flags is None or head not in _KINDS:
            raise BrepError(f"{name}: the BREP is damaged: shape record {total - position} is unreadable")
        tokens = chunk[flags.end():].split()
        if any(location != b"0" for location in tokens[1::2]):
            raise BrepError(f"{name}: shape record {total - position} has located sub-shapes")
        try:
            children.append([total - int(ref[1:]) for ref in tokens[0::2]])
        except ValueError:
            raise BrepError(f"{name}: the BREP is damaged: shape record {total - position} is unreadable") from None
        kinds.append(head)
        bodies.append(chunk[:flags.start()])
    return kinds, bodies, children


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
    """A vertex record's body: its type line, its tolerance line, then its point."""
    lines = body.strip().split(b"\n")
    try:
        x, y, z = (float(v) for v in lines[2].split())
    except (IndexError, ValueError):
        raise BrepError(f"{name}: the BREP is damaged: a vertex record has no point") from None
    return x, y, z


__all__ = ["BrepText", "Numbering", "SECTIONS", "read_numbering", "read_text"]
