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
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .brep_text import SECTIONS, BrepText, RecordTable, read_record_table, read_text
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
    return BrepSource(text.data[:header], table, faces, edges, vertices, orientation, geometry_sections(text))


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
    b"E": (re.compile(rb"Ed\n[^\n]*\n1 +(\d+) +\d+ +[^ \n]+ +[^ \n]+ *\n0 *\n *\n[01]{7}"), CURVES),  # one 3D curve
    b"F": (re.compile(rb"Fa\n *[^ \n]+ +[^ \n]+ +(\d+) +\d+ *\n *\n[01]{7}"), SURFACES),  # a surface
}


def _geometry_cut(source: BrepSource, kept: np.ndarray) -> tuple[bytes, dict[int, bytes]]:
    """The text before the shape records and the kept records' texts where they change:
    with the geometry sections cut to the entries the records use, renumbered in their
    order (`GeometrySections`), or, where the sections cannot be cut or a record is
    not one the walk knows, the whole sections and no record changed."""
    cut = source.geometry
    if cut is None:
        return source.head, {}
    table, data = source.table, source.table.data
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
            found = [] if section is None else [(plain.start(1), plain.end(1), section, int(plain.group(1)))]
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
        pieces.setdefault(at, (text, []))[1].append((first, last, new))
    texts = {}
    for at, (text, numbers) in pieces.items():
        out, cursor = [], 0
        for first, last, new in sorted(numbers):
            out += [text[cursor:first], b"%d" % new]
            cursor = last
        out.append(text[cursor:])
        texts[at] = b"".join(out)
    return _head(source, used), texts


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


def _head(source: BrepSource, used: dict[bytes, np.ndarray]) -> bytes:
    """The text before the shape records with each cut section holding only the entries
    `used` (their numbers in the whole text), in their order."""
    cut, data = source.geometry, source.table.data
    out, cursor = [], 0
    for name in SECTIONS:
        if name not in cut.lines:
            continue
        lines = cut.lines[name]
        out += [data[cursor:cut.header[name]], b"%s %d\n" % (name, len(used[name]))]
        wanted = used[name]
        out += [data[a:b] for a, b in zip(lines[wanted - 1].tolist(), lines[wanted].tolist())]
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


__all__ = ["BrepSource", "read_source", "sub_brep"]
