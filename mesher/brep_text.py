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
from itertools import chain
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
    edge_curves: list[tuple[int, float, float, float] | None]
    """Per edge: its 3D curve (1-based index in the Curves section), parameter range, and
    its tolerance (mm; infinite for a degenerate edge)."""
    records: "Records"


@dataclass(frozen=True)
class Records:
    """The shape records in file order: type, geometry lines (from the type line to the
    flags line), sub-shapes (file positions) and their orientations (+, -, i, e)."""

    kinds: list[bytes]
    bodies: list[bytes]
    children: list[list[int]]
    orientations: list[bytes]
    lengths: list[int]
    """Each record's text up to its closing "*" (the "*" left out): its characters."""


TIGHT = 1e-6
"""An edge this close to its curve (its tolerance, mm) is bounded by its curve's ends;
a looser one (a fuzzy fuse's) may leave gaps its vertices cover, and OpenCASCADE then
measures its face on the curves in the face's plane (pcurves), which lie within the
edge's tolerance of its 3D curve: a face bounded by looser edges is measured from the
text only where its caller allows (`face_areas_and_centroids(loose=...)`)."""


def _edge_curve(body: bytes) -> tuple[int, float, float, float] | None:
    """An edge record's 3D curve representation ("1 curve location first last") and the
    edge's tolerance (infinite where it is degenerate or unreadable)."""
    found = _CURVE_3D.search(body)
    if found is None or found.group(2) != b"0":
        return None
    head = body.strip().split(b"\n")[1].split()
    try:
        tolerance = float(head[0]) if head[3] == b"0" else np.inf
    except (IndexError, ValueError):
        tolerance = np.inf
    return int(found.group(1)), float(found.group(3)), float(found.group(4)), tolerance


def edge_lengths_and_midpoints(text: BrepText, numbering: Numbering) -> np.ndarray:
    """(m, 4): length and midpoint (the point at mid-parameter) of every edge whose 3D
    curve is a line or a circle, from the text; NaN rows for the others (a caller asks a
    kernel). The Curves section is read only when all its curves are lines or circles,
    one line each."""
    out = np.full((len(numbering.edges), 4), np.nan)
    curves = _simple_curves(text)
    if curves is None:
        return out
    table = np.zeros((len(curves), 14))  # a line's 7 numbers or a circle's 14, one row per curve
    for k, curve in enumerate(curves):
        table[k, :len(curve)] = curve
    known = [(i, rep) for i, rep in enumerate(numbering.edge_curves) if rep is not None and 1 <= rep[0] <= len(curves)]
    if not known:
        return out
    at = np.array([i for i, _ in known])
    curve = table[np.array([rep[0] - 1 for _, rep in known])]
    first, last = np.array([rep[1] for _, rep in known]), np.array([rep[2] for _, rep in known])
    middle, span = 0.5 * (first + last), np.abs(last - first)
    line, circle = curve[:, 0] == 1, curve[:, 0] == 2
    # line: origin, unit direction; circle: centre, axis, x and y directions, radius
    out[at[line], 0] = span[line] * np.linalg.norm(curve[line, 4:7], axis=1)
    out[at[line], 1:] = curve[line, 1:4] + middle[line, None] * curve[line, 4:7]
    c, m = curve[circle], middle[circle, None]
    out[at[circle], 0] = span[circle] * c[:, 13]
    out[at[circle], 1:] = c[:, 1:4] + c[:, 13, None] * (np.cos(m) * c[:, 7:10] + np.sin(m) * c[:, 10:13])
    return out


def face_areas_and_centroids(text: BrepText, numbering: Numbering, loose: float = TIGHT,
                             slack_share: float = 0.0) -> np.ndarray:
    """(n, 4): area and centroid of every planar face bounded by lines and circles whose
    tolerances are at most `TIGHT`, from the text (the boundary integrals of Green's
    theorem in the face's plane: exact for segments, 16-point Gauss-Legendre per quarter
    turn of an arc); NaN rows for the others (a caller asks a kernel). Edges inside the
    face (INTERNAL) bound nothing. With `loose` above `TIGHT`, a face whose boundary
    edges are at most `loose` from their curves is measured from the text too where the
    area between its curves and any boundary that close (its edges' lengths times their
    tolerances) is at most `slack_share` of its area (OpenCASCADE's own measure of it
    lies in that band)."""
    out = np.full((len(numbering.faces), 4), np.nan)
    curves, planes = _simple_curves(text), _planes(text)
    if curves is None or planes is None:
        return out
    records = numbering.records
    edge_index = {at: i for i, at in enumerate(numbering.edges)}
    plane_of = np.full(len(numbering.faces), -1)
    slack = np.zeros(len(numbering.faces))  # mm2 between the looser edges' curves and the boundary
    segments: list[tuple[int, int, bool]] = []  # face, edge, forward
    arcs: list[tuple[int, int, bool]] = []
    for i, at in enumerate(numbering.faces):
        head = records.bodies[at].strip().split(b"\n")[1].split()
        if len(head) < 4 or head[3] != b"0" or not 1 <= int(head[2]) <= len(planes):
            continue
        boundary = _boundary_edges(at, records, edge_index, numbering.edge_curves, len(curves), loose)
        if not boundary:
            continue
        plane_of[i] = int(head[2]) - 1
        for edge, forward in boundary:
            rep = numbering.edge_curves[edge]
            curve = curves[rep[0] - 1]
            (segments if curve[0] == 1 else arcs).append((i, edge, forward))
            if rep[3] > TIGHT:
                slack[i] += rep[3] * abs(rep[2] - rep[1]) * (np.linalg.norm(curve[4:7]) if curve[0] == 1 else curve[13])
    moments = np.zeros((len(numbering.faces), 3))  # 2 x area, 3 x the first moments in the plane's (x, y)
    frames = np.array([np.concatenate(plane) for plane in planes]).reshape(-1, 9)
    if segments:
        face, edge, forward = (np.array(column) for column in zip(*segments))
        reps = [numbering.edge_curves[e] for e in edge.tolist()]
        line = np.array([curves[r[0] - 1][1:7] for r in reps])
        ends = np.array([(r[1], r[2]) for r in reps])
        start = line[:, :3] + np.where(forward, ends[:, 0], ends[:, 1])[:, None] * line[:, 3:]
        stop = line[:, :3] + np.where(forward, ends[:, 1], ends[:, 0])[:, None] * line[:, 3:]
        frame = frames[plane_of[face]]
        x0, y0 = _in_plane(start, frame)
        x1, y1 = _in_plane(stop, frame)
        cross = x0 * y1 - x1 * y0
        np.add.at(moments, face, np.column_stack([cross, cross * (x0 + x1) / 2, cross * (y0 + y1) / 2]))
    if arcs:
        face = np.array([i for i, _, _ in arcs])
        reps = [numbering.edge_curves[e] for _, e, _ in arcs]
        circle = np.array([curves[r[0] - 1] for r in reps])
        ends = np.array([(r[1], r[2]) for r in reps])
        way = np.array([1.0 if forward else -1.0 for _, _, forward in arcs])
        np.add.at(moments, face, way[:, None] * _arcs_moments(circle, ends[:, 0], ends[:, 1], frames[plane_of[face]]))
    done = (plane_of >= 0) & (moments[:, 0] != 0)
    done &= slack <= slack_share * np.abs(moments[:, 0]) / 2
    area2 = moments[done, 0]
    frame = frames[plane_of[done]]
    cx, cy = 2 * moments[done, 1] / (3 * area2), 2 * moments[done, 2] / (3 * area2)
    out[done, 0] = np.abs(area2) / 2
    out[done, 1:] = frame[:, 0:3] + cx[:, None] * frame[:, 3:6] + cy[:, None] * frame[:, 6:9]
    return out


def _in_plane(points: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    relative = points - frame[:, 0:3]
    return np.einsum("ij,ij->i", relative, frame[:, 3:6]), np.einsum("ij,ij->i", relative, frame[:, 6:9])


def _boundary_edges(face: int, records: "Records", edge_index, edge_curves, n_curves,
                    loose: float = TIGHT) -> list[tuple[int, bool]]:
    """(edge index, traversed along its curve) of the face's boundary, oriented as the
    face's wires run; [] where an edge is not a curve of the Curves section within
    `loose` of its boundary."""
    out = []
    for wire, wire_way in zip(records.children[face], records.orientations[face]):
        if wire_way not in b"+-":
            continue  # an INTERNAL wire or vertex (stiffener ends, response points): bounds nothing
        if records.kinds[wire] != b"Wi":
            return []
        for edge, edge_way in zip(records.children[wire], records.orientations[wire]):
            if edge_way not in b"+-":
                continue  # INTERNAL or EXTERNAL: not a boundary
            index = edge_index.get(edge)
            rep = edge_curves[index] if index is not None else None
            if rep is None or not rep[3] <= loose or not 1 <= rep[0] <= n_curves:
                return []
            out.append((index, (wire_way == 43) == (edge_way == 43)))  # 43: "+"
    return out


_GAUSS_T, _GAUSS_W = np.polynomial.legendre.leggauss(16)


def _arc_moments(curve: np.ndarray, first: float, last: float, forward: bool, origin, x_dir, y_dir) -> np.ndarray:
    """For one boundary arc in the plane (origin, x_dir, y_dir): the integrals of
    (x dy - y dx), (x dy - y dx) x and (x dy - y dx) y along it; the first sums to twice
    the area, the others to three times the area times the centroid (Green's theorem;
    for a segment they are exact: cross, cross (x0 + x1) / 2, cross (y0 + y1) / 2)."""
    centre, cx_dir, cy_dir, radius = curve[1:4], curve[7:10], curve[10:13], curve[13]
    pieces = max(1, int(np.ceil(abs(last - first) / (np.pi / 2))))
    bounds = np.linspace(first, last, pieces + 1)
    total = np.zeros(3)
    for a, b in zip(bounds[:-1], bounds[1:]):
        t = 0.5 * (a + b) + 0.5 * (b - a) * _GAUSS_T
        weights = 0.5 * (b - a) * _GAUSS_W
        points = centre + radius * (np.cos(t)[:, None] * cx_dir + np.sin(t)[:, None] * cy_dir)
        tangents = radius * (-np.sin(t)[:, None] * cx_dir + np.cos(t)[:, None] * cy_dir)
        x, y = (points - origin) @ x_dir, (points - origin) @ y_dir
        dx, dy = tangents @ x_dir, tangents @ y_dir
        density = x * dy - y * dx
        total += [weights @ density, weights @ (density * x), weights @ (density * y)]
    return total if forward else -total


def _arcs_moments(circles: np.ndarray, first: np.ndarray, last: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """`_arc_moments` of many arcs at once (traversed along their curves): (n, 3). Each
    arc is cut into the same quarter turns, each integrated by the same 16 points."""
    pieces = np.maximum(1, np.ceil(np.abs(last - first) / (np.pi / 2)).astype(np.int64))
    arc = np.repeat(np.arange(len(circles)), pieces)
    k = np.arange(len(arc)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    step = (last - first)[arc] / pieces[arc]
    a = first[arc] + k * step
    b = np.where(k + 1 == pieces[arc], last[arc], first[arc] + (k + 1) * step)
    t = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GAUSS_T  # (P, 16)
    weights = 0.5 * (b - a)[:, None] * _GAUSS_W
    c = circles[arc]
    centre, cx_dir, cy_dir, radius = c[:, None, 1:4], c[:, None, 7:10], c[:, None, 10:13], c[:, 13, None, None]
    cos, sin = np.cos(t)[..., None], np.sin(t)[..., None]
    points = centre + radius * (cos * cx_dir + sin * cy_dir)  # (P, 16, 3)
    tangents = radius * (-sin * cx_dir + cos * cy_dir)
    frame = frames[arc]
    origin, x_dir, y_dir = frame[:, None, 0:3], frame[:, None, 3:6], frame[:, None, 6:9]
    x, y = ((points - origin) * x_dir).sum(-1), ((points - origin) * y_dir).sum(-1)
    dx, dy = (tangents * x_dir).sum(-1), (tangents * y_dir).sum(-1)
    density = x * dy - y * dx
    per_piece = np.stack([(weights * density).sum(1), (weights * density * x).sum(1), (weights * density * y).sum(1)], 1)
    out = np.zeros((len(circles), 3))
    np.add.at(out, arc, per_piece)
    return out


def _planes(text: BrepText) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """The Surfaces section's planes (origin, x and y directions), when every surface is
    a plane written on one line; None otherwise."""
    count = text.counts[b"Surfaces"]
    end = text.data.find(b"\nTriangulations ", text.starts[b"Surfaces"])
    lines = [line for line in text.data[text.starts[b"Surfaces"]:end].split(b"\n") if line.strip()]
    if len(lines) != count:
        return None
    planes = []
    for line in lines:
        values = line.split()
        if values[0] != b"1" or len(values) != 13:
            return None
        v = np.array([float(x) for x in values[1:]])
        planes.append((v[0:3], v[6:9], v[9:12]))
    return planes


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
    ends = record_ends(data, position)  # each shape record ends with a lone "*"
    complete = min(len(ends), announced) if announced else len(ends)
    if complete:
        position = int(ends[complete - 1])
    if complete < announced:
        raise BrepError(f"{name}: the BREP is truncated: {announced} shapes announced, {complete} complete")
    root = _ROOT.match(b" ".join(data[position:].split()))
    if not root:
        raise BrepError(f"{name}: the BREP is truncated or damaged: no root shape after its {announced} shapes")
    return BrepText(data, counts, starts, start, int(root.group(2)))


_SPACE = np.zeros(256, dtype=bool)
_SPACE[list(b" \t\n\r\f\v")] = True
"""The bytes a bytes pattern's \\s matches."""


def record_ends(data: bytes, position: int) -> np.ndarray:
    """Where each lone "*" after `position` ends (`_RECORD_END`'s matches' ends, in
    order): every "*" with no other character than white space either side, found in
    one pass over the bytes (30 x 30 grid: 313,765 in 0.02-0.03 s, where matching them
    one by one took 0.4 s, on the meshing process's way to the mesh)."""
    text = np.frombuffer(data, dtype=np.uint8)
    stars = np.flatnonzero(text[position:] == ord("*")) + position
    last = len(text) - 1
    alone = (stars == 0) | _SPACE[text[np.maximum(stars - 1, 0)]]
    alone &= (stars == last) | _SPACE[text[np.minimum(stars + 1, last)]]
    return stars[alone] + 1


def read_numbering(text: BrepText, name: str = "geometry.brep") -> Numbering:
    """The manifest's numbering of the shapes below the root (`TopExp::MapShapes`).
    Shapes with a location are not handled here (a caller reads such a file with
    OpenCASCADE): `BrepError` if one is met."""
    total = text.counts[b"TShapes"]
    records = _records(text, name)
    kinds, bodies, children = records.kinds, records.bodies, records.children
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
    return Numbering(order[b"Fa"], order[b"Ed"], order[b"Ve"], xyz, face_edges, edge_curves, records)


def _records(text: BrepText, name: str) -> "Records":
    """Each shape record's type, its geometry lines and its sub-shapes (file positions),
    in file order. Records end with a lone "*"; the sub-shapes follow its flags line."""
    total = text.counts[b"TShapes"]
    chunks = text.data[text.records_start:].split(b"*", total)[:total]
    kinds, bodies, children, orientations = [], [], [], []
    for position, chunk in enumerate(chunks):
        head, flags, refs, below = _record_parts(chunk, total - position, total, name)
        children.append(below)
        orientations.append(b"".join(ref[:1] for ref in refs))
        kinds.append(head)
        bodies.append(chunk[:flags.start()])
    return Records(kinds, bodies, children, orientations, [len(chunk) for chunk in chunks])


def _record_parts(chunk: bytes, number: int, total: int, name: str):
    """One shape record's text (up to its closing "*"): its type (b"Fa", ...), its flags
    line (a match), its sub-shape references (b"+12", ...) and their file positions;
    `BrepError` names record `number` where it is unreadable or has located sub-shapes."""
    flags = _FLAGS.search(chunk)
    head = chunk.lstrip()[:2]
    if flags is None or head not in _KINDS:
        raise BrepError(f"{name}: the BREP is damaged: shape record {number} is unreadable")
    tokens = chunk[flags.end():].split()
    locations = tokens[1::2]
    if locations.count(b"0") != len(locations):
        raise BrepError(f"{name}: shape record {number} has located sub-shapes")
    refs = tokens[0::2]
    try:
        return head, flags, refs, [total - int(ref[1:]) for ref in refs]
    except ValueError:
        raise BrepError(f"{name}: the BREP is damaged: shape record {number} is unreadable") from None


@dataclass(frozen=True)
class RecordTable:
    """The shape records in file order, in arrays (a few bytes a record, where `Records`
    takes a few Python objects each): record `at`'s text, from its type line to its
    flags, is ``data[text_start[at]:text_end[at]]``; its sub-shapes are
    ``child_at[child_start[at]:child_start[at + 1]]`` (file positions), their
    orientations the same slice of `child_way` (+, -, i, e); `kind` is the first letter
    of its type (V, E, W, F, S, C...)."""

    data: bytes
    text_start: np.ndarray
    text_end: np.ndarray
    child_start: np.ndarray
    child_at: np.ndarray
    child_way: bytes
    kind: bytes


def read_record_table(text: BrepText, name: str = "geometry.brep", records: Records | None = None) -> RecordTable:
    """The shape records of `text` as a `RecordTable` (`BrepError` as `read_numbering`).
    `records`: the same text's, parsed already (`Numbering.records`): the table is then
    made from them, without parsing the records again (30 x 30 grid: 313,765 records,
    1.19 -> 0.17 s, on the meshing process's way to the mesh when it reads the file ahead)."""
    if records is not None:
        return _table_of(text, records)
    total = text.counts[b"TShapes"]
    chunks = text.data[text.records_start:].split(b"*", total)[:total]
    text_start = np.zeros(total, dtype=np.int64)
    text_end = np.zeros(total, dtype=np.int64)
    child_start = np.zeros(total + 1, dtype=np.int64)
    child_at: list[int] = []
    child_way = bytearray()
    kind = bytearray(total)
    at_char = text.records_start
    for position, chunk in enumerate(chunks):
        head, flags, refs, below = _record_parts(chunk, total - position, total, name)
        child_at.extend(below)
        child_way.extend(ref[0] for ref in refs)
        child_start[position + 1] = len(child_at)
        text_start[position] = at_char + len(chunk) - len(chunk.lstrip(b"\r\n"))
        text_end[position] = at_char + flags.start() + 7  # the seven flags
        kind[position] = head[0]
        at_char += len(chunk) + 1  # and its "*"
    return RecordTable(text.data, text_start, text_end, child_start, np.array(child_at, dtype=np.int32),
                       bytes(child_way), bytes(kind))


def _table_of(text: BrepText, records: Records) -> RecordTable:
    """`read_record_table`'s table from the records `_records` parsed: the same arrays."""
    total = len(records.kinds)
    record_start = np.zeros(total, dtype=np.int64)  # where each record's chunk begins, after the last one's "*"
    np.cumsum(np.array(records.lengths[:-1], dtype=np.int64) + 1, out=record_start[1:])
    record_start += text.records_start
    body_length = np.fromiter(map(len, records.bodies), dtype=np.int64, count=total)
    leading = np.fromiter((len(body) - len(body.lstrip(b"\r\n")) for body in records.bodies), dtype=np.int64,
                          count=total)  # within the body: a record's type line comes before its flags
    child_start = np.zeros(total + 1, dtype=np.int64)
    np.cumsum(np.fromiter(map(len, records.children), dtype=np.int64, count=total), out=child_start[1:])
    child_at = np.fromiter(chain.from_iterable(records.children), dtype=np.int32, count=int(child_start[-1]))
    return RecordTable(text.data, record_start + leading, record_start + body_length + 7, child_start, child_at,
                       b"".join(records.orientations), bytes(kind[0] for kind in records.kinds))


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


__all__ = ["BrepText", "Numbering", "RecordTable", "SECTIONS", "read_numbering", "read_record_table", "read_text"]
