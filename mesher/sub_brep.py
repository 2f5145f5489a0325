"""A BREP text holding only some faces, edges and vertices of a larger one (`sub_brep`),
written without OpenCASCADE.

A face group's meshing child reads it into a gmsh model of its own instead of cutting
the whole model down (gmsh removes an entity in time proportional to what is left, so
cutting is quadratic in the model). The shape records kept are those below the entities
asked for, in their file order (sub-shapes first, as the writer put them), renumbered,
under one compound: first the vertices, then the edges, then the faces, in the order
given, each with the orientation it has where the whole BREP's root first reaches it
(`TopExp_Explorer`'s, which is what gmsh gives its entity), so that the sub-model's
faces point the same way. A reader that numbers edges as it first meets them below
the faces (gmsh) can be made to number them in the order given: `edge_carrier`.

The geometry sections (3D curves, surfaces, 2D curves) carry only the entries the
kept records use, renumbered in their order (`GeometrySections`): OpenCASCADE parses
every entry of them, and the whole model's (30 x 30 grid: 45,000 entries, 2 MB) made
each child's reading twice as long as its group's. A section is cut only where each of
its entries is one line and the records' references to it can be told apart from
everything else: no polygons or triangulations (whose representations share their
lines' shapes), each representation line of the record's kind with its exact number of
fields. Where that is not so (a section of multi-line entries such as trimmed or
B-spline curves, or a record the walk does not know), the sections are kept whole,
as OpenCASCADE wrote them.

Where the sections are cut, each line edge of a plane face gets its curve in that plane
written in (`_curves_on_planes`), the 2D line OpenCASCADE would otherwise compute again
each time gmsh asks for it while it meshes the face: the same bits, so the same mesh,
with less work (the 30 x 30 grid's face groups: 51-57 s of CPU against 42-45 s).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .brep_text import SECTIONS, BrepText, Records, RecordTable, read_record_table, read_text
from .grouping import ranges, unique_values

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
    geometry: "GeometrySections | None" = None
    """Where the geometry sections' entries lie, to carry only those a sub-BREP uses;
    None where no section can be cut (`geometry_sections`)."""
    plane_lines: "PlaneLines | None" = None
    """The lines and planes of the geometry sections, to give a sub-BREP's line edges
    their curves in their faces' planes; None where they cannot be (`plane_lines`)."""


def read_source(path: Path) -> BrepSource:
    """The BREP at `path`, parsed (`brep_text.BrepError` if it cannot be read without
    OpenCASCADE, e.g. located sub-shapes)."""
    return source_of(read_text(Path(path)), Path(path).name)


def source_of(text: BrepText, name: str = "geometry.brep", records: Records | None = None) -> BrepSource:
    """`read_source` of a BREP text read already (`brep_text.read_text`); `records`: its
    records parsed already (`brep_text.Numbering.records`), not parsed again."""
    table = read_record_table(text, name, records)
    header = text.data.rfind(b"\nTShapes ", 0, text.starts[b"TShapes"]) + 1
    total = text.counts[b"TShapes"]
    order, orientation = _walk(table, total - text.root)
    kinds = np.frombuffer(table.kind, dtype=np.uint8)[order]
    faces, edges, vertices = (order[kinds == ord(k)] for k in "FEV")
    geometry = geometry_sections(text)
    return BrepSource(text.data[:header], table, faces, edges, vertices, orientation, geometry,
                      plane_lines(text.data, geometry))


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


CURVES_2D, CURVES, SURFACES = b"Curve2ds", b"Curves", b"Surfaces"
CUT_SECTIONS = (CURVES_2D, CURVES, SURFACES)
"""The geometry sections a sub-BREP may carry in part (those the shape records refer to
by number; locations are kept whole)."""
UNCUT_WHEN_FILLED = (b"Polygon3D", b"PolygonOnTriangulations", b"Triangulations")
"""Sections whose entries, where there are any, make representation lines that a walk
cannot tell from others by their fields alone: no section is cut then."""

_EDGE_REPRESENTATIONS = {  # first field -> (fields, (field, section) numbers in it)
    b"1": (5, ((1, CURVES),)),  # 1 curve location first last
    b"2": (6, ((1, CURVES_2D), (2, SURFACES))),  # 2 pcurve surface location first last
    b"3": (8, ((1, CURVES_2D), (2, CURVES_2D), (4, SURFACES))),  # 3 pcurve pcurve continuity surface location first last
    b"3+": (7, ((1, CURVES_2D), (2, CURVES_2D), (3, SURFACES))),  # the same, OpenCASCADE's: the second pcurve's
    # number and the continuity written as one field ("4CN"); the number is its digits
    b"4": (6, ((2, SURFACES), (4, SURFACES))),  # 4 continuity surface location surface location
}
_GLUED = re.compile(rb"(\d+)(?:C[0-3N]|G[12])")
_VERTEX_REPRESENTATIONS = {  # second field -> the same
    b"1": (4, ((2, CURVES),)),  # parameter 1 curve location
    b"2": (5, ((2, CURVES_2D), (3, SURFACES))),  # parameter 2 pcurve surface location
    b"3": (5, ((3, SURFACES),)),  # parameter 3 parameter surface location
}


@dataclass(frozen=True)
class GeometrySections:
    """Where each geometry section that can be cut lies in the text: `lines[name]` holds
    the offsets where its entries' lines start, and where the last one ends; `header[name]`
    where its header line starts."""

    lines: dict[bytes, np.ndarray]
    header: dict[bytes, int]


def geometry_sections(text: BrepText) -> GeometrySections | None:
    """The geometry sections of `text` that a sub-BREP may carry in part: those of
    `CUT_SECTIONS` whose entries are one line each (as many lines, none blank, each
    beginning with its type number, as the section announces); None where none is, or
    where polygons or triangulations are present."""
    if any(text.counts[name] for name in UNCUT_WHEN_FILLED):
        return None
    data = text.data
    found, position = {}, 0
    for name in SECTIONS:  # each header line: where it starts, where its entries start
        header = re.compile(rb"^" + name + rb" \d+[ \t]*\r?\n", re.MULTILINE).search(data, position)
        if header is None:
            return None
        found[name] = header.start(), header.end()
        position = header.end()
    order = list(SECTIONS)
    lines, headers = {}, {}
    for name in CUT_SECTIONS:
        start, end = found[name][1], found[order[order.index(name) + 1]][0]
        ends = np.flatnonzero(np.frombuffer(data, dtype=np.uint8, count=end - start, offset=start) == 10)
        if len(ends) != text.counts[name] or (len(ends) and ends[-1] != end - start - 1):
            continue
        starts = np.concatenate([[0], ends[:-1] + 1]).astype(np.int64) if len(ends) else np.zeros(0, dtype=np.int64)
        if np.any(ends - starts < 1) or any(data[start + k] not in b"0123456789" for k in starts.tolist()):
            continue
        lines[name] = np.concatenate([starts, [end - start]]).astype(np.int64) + start
        headers[name] = found[name][0]
    return GeometrySections(lines, headers) if lines else None


@dataclass(frozen=True)
class PlaneLines:
    """The geometry sections' lines and planes by their numbers there (row 0 unused; NaN
    rows for the other curves and surfaces), as written: `lines[k]` a line's point and
    direction, `planes[k]` a plane's origin and main, x and y directions."""

    lines: np.ndarray
    planes: np.ndarray


def plane_lines(data: bytes, cut: GeometrySections | None) -> PlaneLines | None:
    """The lines of the Curves section and the planes of the Surfaces section, each
    written on one line (``1 x y z dx dy dz``; ``1 x y z nx ny nz xx xy xz yx yy yz``);
    None where the sections cannot be cut (a sub-BREP then carries them whole) or hold
    no plane."""
    if cut is None or any(name not in cut.lines for name in CUT_SECTIONS):
        return None
    tables = []
    for name, fields in ((CURVES, 7), (SURFACES, 13)):
        offsets = cut.lines[name].tolist()
        table = np.full((len(offsets), fields - 1), np.nan)
        for number, (start, end) in enumerate(zip(offsets[:-1], offsets[1:]), start=1):
            values = data[start:end].split()
            if len(values) == fields and values[0] == b"1":
                table[number] = [float(v) for v in values[1:]]
        tables.append(table)
    lines, planes = tables
    if np.isnan(planes[:, 0]).all():
        return None
    return PlaneLines(lines, planes)


def sub_brep(source: BrepSource, faces: list[int], edges: list[int], vertices: list[int],
             edge_carrier: bool = False) -> bytes:
    """The BREP text of a compound of `vertices`, `edges` and `faces` (manifest indices,
    1-based, each list in the order its entities are to be numbered) and everything
    below them. With `edge_carrier`, the compound's first face carries `edges`, in
    their order, in an INTERNAL wire (so that no reader asks it to be closed), on the
    first face's surface; the caller removes that face once read. The records are
    handled in arrays, a group's few thousand at once: the text is what the writer
    would give them one by one."""
    table = source.table
    roots = np.concatenate([source.vertices[np.asarray(vertices, dtype=np.int64) - 1],
                            source.edges[np.asarray(edges, dtype=np.int64) - 1],
                            source.faces[np.asarray(faces, dtype=np.int64) - 1]]).astype(np.int64)
    kept = _below(roots, table)
    carrier = 2 if edge_carrier else 0  # its wire (number 3) and itself (number 2)
    total = len(kept) + carrier + 1  # and the compound, the last record: number 1
    number = np.zeros(len(table.kind), dtype=np.int64)
    number[kept] = total - np.arange(len(kept), dtype=np.int64)
    head, texts = _geometry_cut(source, kept)
    lo, hi = table.child_start[kept], table.child_start[kept + 1]
    below = ranges(lo, hi)
    refs = _refs(np.frombuffer(table.child_way, dtype=np.uint8)[below], number[table.child_at[below]])
    bounds = np.concatenate([[0], np.cumsum(hi - lo)]).tolist()
    data = table.data
    out = [head, b"TShapes %d\n" % total]
    for k, (at, start, end) in enumerate(zip(kept.tolist(), table.text_start[kept].tolist(),
                                             table.text_end[kept].tolist())):
        out += [texts.get(at) or data[start:end], b"\n", _ref_lines(refs[bounds[k]:bounds[k + 1]]), b"\n"]
    orientation = np.frombuffer(source.orientation, dtype=np.uint8)
    top = _refs(orientation[roots], number[roots])
    if edge_carrier:
        at_edges = source.edges[np.asarray(edges, dtype=np.int64) - 1]
        wire = _refs(orientation[at_edges], number[at_edges])
        first = int(source.faces[faces[0] - 1])
        face_head = (texts.get(first) or data[table.text_start[first]:table.text_end[first]])[:-7]  # its surface, tolerance
        out += [b"Wi\n\n0101100\n", _ref_lines(wire), b"\n", face_head, b"0101000\ni3 0 *\n"]
        top.insert(0, b"+2 0")
    out += [_COMPOUND, _ref_lines(top), b"\n\n+1 0\n"]
    return b"".join(out)


def _refs(ways: np.ndarray, numbers: np.ndarray) -> list[bytes]:
    """Sub-shape references (``+12 0``) from orientation characters and record numbers."""
    return [b"%c%d 0" % pair for pair in zip(ways.tolist(), numbers.tolist())]


_KIND = {ord(k): k.encode() for k in "VEF"}
_VERTEX = ord("V")
_PLAIN = {  # the records nearly every BREP is made of, matched whole: (pattern, section of group 1)
    b"V": (re.compile(rb"Ve\n[^\n]*\n[^\n]*\n0 0 *\n *\n[01]{7}"), None),  # no representations
    # one 3D curve: its number, location, first and last parameters, and what follows it
    b"E": (re.compile(rb"Ed\n[^\n]*\n1 +(\d+) +(\d+) +([^ \n]+) +([^ \n]+) *\n(0 *\n *\n[01]{7})"), CURVES),
    b"F": (re.compile(rb"Fa\n *[^ \n]+ +[^ \n]+ +(\d+) +(\d+) *\n *\n[01]{7}"), SURFACES),  # a surface, its location
}


def plain_face_surface(source: BrepSource, record: int) -> tuple[int, int] | None:
    """A face record's surface and location numbers, where the record is plain (one
    surface, no triangulation: `_PLAIN`); else None."""
    table = source.table
    found = _PLAIN[b"F"][0].fullmatch(table.data, table.text_start[record], table.text_end[record])
    return None if found is None else (int(found.group(1)), int(found.group(2)))


def _geometry_cut(source: BrepSource, kept: np.ndarray) -> tuple[bytes, dict[int, bytes]]:
    """The text before the shape records and the kept records' texts where they change:
    with the geometry sections cut to the entries the records use, renumbered in their
    order (`GeometrySections`), or, where the sections cannot be cut or a record is
    not one the walk knows, the whole sections and no record changed."""
    cut = source.geometry
    if cut is None:
        return source.head, {}
    table, data = source.table, source.table.data
    on_planes = source.plane_lines is not None
    plane_edges: list[tuple[int, int, re.Match]] = []  # unlocated plain edges and faces, for their curves on planes
    plane_faces: list[tuple[int, int]] = []
    kinds = np.frombuffer(table.kind, dtype=np.uint8)[kept]
    chosen = np.isin(kinds, np.frombuffer(b"VEF", dtype=np.uint8))
    kept, kinds = kept[chosen], kinds[chosen]
    refs: list[tuple[int, bytes, int, int, bytes, int]] = []  # record, its text, where the number is, section, number
    for at, kind, start, end in zip(kept.tolist(), kinds.tolist(), table.text_start[kept].tolist(),
                                    table.text_end[kept].tolist()):
        text = data[start:end]
        if kind == _VERTEX and text.count(b"\n") == 5:
            continue  # type, tolerance, point, "0 0", blank, flags: no representations
        kind = _KIND[kind]
        pattern, section = _PLAIN[kind]
        plain = pattern.fullmatch(text)
        if plain is not None:
            if section is None:
                found = []
            else:
                number = int(plain.group(1))
                found = [(plain.start(1), plain.end(1), section, number)]
                if on_planes and plain.group(2) == b"0":
                    if kind == b"E":
                        plane_edges.append((at, number, plain))
                    else:
                        plane_faces.append((at, number))
        else:
            found = _references(text, kind)
            if found is None:
                return source.head, {}
        refs += [(at, text, *ref) for ref in found if ref[2] in cut.lines and ref[3]]  # 0: none (no surface)
    used, renumbered = {}, [0] * len(refs)
    for name in cut.lines:
        rows = [k for k, ref in enumerate(refs) if ref[4] == name]
        numbers = np.array([refs[k][5] for k in rows], dtype=np.int64)
        used[name] = unique_values(numbers)
        if len(numbers) and used[name][-1] > len(cut.lines[name]) - 1:
            return source.head, {}
        for k, new in zip(rows, (np.searchsorted(used[name], numbers) + 1).tolist()):
            renumbered[k] = new
    pieces: dict[int, tuple[bytes, list]] = {}
    for (at, text, first, last, _, _), new in zip(refs, renumbered):
        pieces.setdefault(at, (text, []))[1].append((first, last, b"%d" % new))
    added: dict[bytes, list[bytes]] = {}
    if on_planes:
        entries, lines = _curves_on_planes(source.plane_lines, table, plane_edges, plane_faces, used,
                                           len(used[CURVES_2D]))
        added[CURVES_2D] = entries
        for at, (where, text) in lines.items():
            pieces[at][1].append((where, where, text))
    texts = {}
    for at, (text, changes) in pieces.items():
        out, cursor = [], 0
        for first, last, new in sorted(changes):
            out += [text[cursor:first], new]
            cursor = last
        out.append(text[cursor:])
        texts[at] = b"".join(out)
    return _head(source, used, added), texts


def _curves_on_planes(plane_lines: PlaneLines, table: RecordTable, edges: list[tuple[int, int, re.Match]],
                      faces: list[tuple[int, int]], used: dict[bytes, np.ndarray], first_number: int
                      ) -> tuple[list[bytes], dict[int, tuple[int, bytes]]]:
    """The curves in their faces' planes (2D lines) of a sub-BREP's line edges, which
    OpenCASCADE computes again at every use where the BREP holds none (gmsh asks for
    them at each point it places on a face: gmsh's 2D meshing of a 420-face group of the
    15 x 15 grid, 0.25 s without them, 0.16 s with). Each is what OpenCASCADE's
    `BRep_Tool::CurveOnPlane` gives, bit for bit (`_line_in_plane`), on the edge's
    parameter range.

    `edges`: the unlocated plain edge records (record, 3D curve, `_PLAIN` match);
    `faces`: the unlocated plain face records (record, surface). Returns the Curve2ds
    entries to add (numbered from `first_number` + 1) and, per edge record, where its
    representation lines go in its text and what they are: one per surface (several
    faces on one plane share the edge's curve on it)."""
    lines, planes = plane_lines.lines, plane_lines.planes
    if not edges or not faces:
        return [], {}
    at, surface = (np.array(column, dtype=np.int64) for column in zip(*faces))
    chosen = _written(planes, surface)
    at, surface = at[chosen], surface[chosen]
    kinds = np.frombuffer(table.kind, dtype=np.uint8)
    for kind in b"WE":  # the faces' wires, then their edges
        lo, hi = table.child_start[at], table.child_start[at + 1]
        surface = np.repeat(surface, hi - lo)
        at = table.child_at[ranges(lo, hi)].astype(np.int64)
        chosen = kinds[at] == kind
        at, surface = at[chosen], surface[chosen]
    edge_at, curve = (np.array(column, dtype=np.int64) for column in zip(*((a, c) for a, c, _ in edges)))
    on_line = _written(lines, curve)
    row_of = np.full(len(kinds), -1, dtype=np.int64)  # record -> its row in `edges`, if on a line
    row_of[edge_at[on_line]] = np.flatnonzero(on_line)
    chosen = row_of[at] >= 0
    span = len(planes)
    pairs = unique_values(at[chosen] * span + surface[chosen])
    at, surface = pairs // span, pairs % span
    rows = row_of[at]
    x, y, dx, dy, chosen = _line_in_plane(lines[curve[rows]], planes[surface])
    numbers = np.searchsorted(used[SURFACES], surface[chosen]) + 1
    values = np.column_stack([x, y, dx, dy])[chosen].tolist()
    entries = [b"1 %r %r %r %r\n" % tuple(v) for v in values]
    out: dict[int, tuple[int, bytes]] = {}
    for k, (row, number) in enumerate(zip(rows[chosen].tolist(), numbers.tolist()), start=first_number + 1):
        record, _, plain = edges[row]
        text = b"2  %d %d 0 %s %s\n" % (k, number, plain.group(3), plain.group(4))
        held = out.get(record)
        out[record] = (plain.start(5), text if held is None else held[1] + text)
    return entries, out


def _written(table: np.ndarray, numbers: np.ndarray) -> np.ndarray:
    """Whether each of `numbers` is a row of `table` (`PlaneLines.lines` or `planes`) that
    holds a line or a plane (not NaN, not past its end)."""
    return ~np.isnan(table[np.minimum(numbers, len(table) - 1), 0]) & (numbers < len(table))


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows made unit as `gp_Dir` makes them: each divided by sqrt(x*x + y*y + z*z)."""
    return v / np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])[:, None]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


def _line_in_plane(line: np.ndarray, plane: np.ndarray):
    """Lines (point, direction as written) in planes (origin, main, x and y directions
    as written), each pair's 2D line in its plane's parameters (x, y, dx, dy) and whether
    it is one, by the operations OpenCASCADE makes, in their order, so that the values are
    its own bit for bit: its reader makes every direction unit and the plane's frame
    from its main and x directions (`gp_Ax3(P, N, Vx)`: X = N ^ (Vx ^ N), Y = N ^ X, Y
    turned where the written Y lies the other way); `BRep_Tool::CurveOnPlane` projects
    the line along the plane's normal (`ProjLib_ProjectOnPlane`: a line only where the
    projected direction keeps a unit length, within 1e-7; none is written otherwise,
    and OpenCASCADE computes it where it is asked for, as before) and takes the
    coordinates of its point and of its unit direction in the frame (`ProjLib_Plane`),
    the latter as they are: OpenCASCADE 7.9 (OCP's) and gmsh 4.15's give the same bits,
    which making them unit once more would change in one case out of 45."""
    point, direction = line[:, 0:3], _unit(line[:, 3:6])
    origin, normal = plane[:, 0:3], _unit(plane[:, 3:6])
    x_written, y_written = _unit(plane[:, 6:9]), _unit(plane[:, 9:12])
    x_dir = _unit(_cross(normal, _cross(x_written, normal)))
    y_dir = _unit(_cross(normal, x_dir))
    y_dir = np.where((_dot(y_written, _cross(normal, x_written)) < 0)[:, None], -y_dir, y_dir)
    along = _dot(normal, normal)
    projected = direction - (_dot(direction, normal) / along)[:, None] * normal
    length = np.sqrt(_dot(projected, projected))
    kept = np.abs(length - 1.0) < 1e-8  # OpenCASCADE's bound is 1e-7: far inside it
    foot = point + (_dot(origin - point, normal) / along)[:, None] * normal
    unit = projected / np.where(kept, length, 1.0)[:, None]
    from_origin = foot - origin
    return _dot(from_origin, x_dir), _dot(from_origin, y_dir), _dot(unit, x_dir), _dot(unit, y_dir), kept


def _references(text: bytes, kind: bytes) -> list[tuple[int, int, bytes, int]] | None:
    """A vertex, edge or face record's references to the geometry sections (its text
    from its type line to its flags): (where the number starts and ends in the text,
    section, number); None where a line is not what a record of its kind holds."""
    lines, at = [], 0
    for line in text.split(b"\n"):  # each line's fields between spaces, with where they are
        lines.append([(m.start() + at, m.end() + at) for m in re.finditer(rb"[^ ]+", line)])
        at += len(line) + 1
    if len(lines) < 3:
        return None
    if kind == b"F":  # natural restriction, tolerance, surface, location; then blank lines
        if len(lines[1]) != 4 or any(lines[2:-1]):
            return None
        wanted = [(lines[1][2], SURFACES)]
    else:
        first, shapes, at_kind = (3, _VERTEX_REPRESENTATIONS, 1) if kind == b"V" else (2, _EDGE_REPRESENTATIONS, 0)
        end = [b"0", b"0"] if kind == b"V" else [b"0"]
        wanted = []
        row = first
        while row < len(lines) - 1 and [text[a:b] for a, b in lines[row]] != end:
            fields = lines[row]
            shape = shapes.get(text[slice(*fields[at_kind])]) if len(fields) > at_kind else None
            if kind == b"E" and shape is not None and len(fields) == 7 and text[slice(*fields[0])] == b"3":
                glued = _GLUED.fullmatch(text, *fields[2])
                if glued is None:
                    return None
                fields = fields[:2] + [glued.span(1)] + fields[3:]
                shape = shapes[b"3+"]
            if shape is None or len(fields) != shape[0]:
                return None
            wanted += [(fields[field], section) for field, section in shape[1]]
            row += 1
        if row >= len(lines) - 1 or any(lines[row + 1:-1]):
            return None
    refs = []
    for (a, b), section in wanted:
        try:
            refs.append((a, b, section, int(text[a:b])))
        except ValueError:  # a tab or a carriage return in a field reads as no number
            return None
    return refs


def _head(source: BrepSource, used: dict[bytes, np.ndarray], added: dict[bytes, list[bytes]]) -> bytes:
    """The text before the shape records with each cut section holding only the entries
    `used` (their numbers in the whole text), in their order, then those `added`."""
    cut, data = source.geometry, source.table.data
    out, cursor = [], 0
    for name in SECTIONS:
        if name not in cut.lines:
            continue
        lines = cut.lines[name]
        more = added.get(name, [])
        out += [data[cursor:cut.header[name]], b"%s %d\n" % (name, len(used[name]) + len(more))]
        wanted = used[name]
        out += [data[a:b] for a, b in zip(lines[wanted - 1].tolist(), lines[wanted].tolist())]
        out += more
        cursor = int(lines[-1])
    out.append(source.head[cursor:])
    return b"".join(out)


def _below(roots: np.ndarray, table: RecordTable) -> np.ndarray:
    """The records `roots` and every record below them, in file order (one level of
    sub-shapes at a time)."""
    seen = np.zeros(len(table.kind), dtype=bool)
    level = unique_values(roots)
    while len(level):
        seen[level] = True
        children = unique_values(table.child_at[ranges(table.child_start[level], table.child_start[level + 1])])
        level = children[~seen[children]]
    return np.flatnonzero(seen)


def _ref_lines(refs: list[bytes]) -> bytes:
    """Sub-shape references, ten to a line as OpenCASCADE writes them, ending the record."""
    if len(refs) <= REFS_PER_LINE:
        return b" ".join(refs) + (b" *" if refs else b"*")
    lines = [b" ".join(refs[i:i + REFS_PER_LINE]) for i in range(0, len(refs), REFS_PER_LINE)]
    return b" \n".join(lines) + (b" *" if lines else b"*")


__all__ = ["BrepSource", "plain_face_surface", "read_source", "source_of", "sub_brep"]
