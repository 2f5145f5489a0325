"""The whole model read as its curves alone, where every face group makes a model of its own.

On a model of more than `group_model.OWN_MODEL_FACES` faces each face group's child
reads a BREP of its own faces (`group_model`), so the meshing process's whole model
only meshes the curves and answers what the plan asks of the faces. gmsh's faces were
most of it: the 15 x 15 grid's whole model took 198 MB of the process, its curves
alone 118 MB. Such a model is read from a BREP of the file's edges, in the manifest's
order, and its loose vertices (`curves_text`). gmsh numbers the curves as it meets
them and the vertices as it meets them below the curves, so the entities get the
tags the whole file gives them, and the curves' mesh is the same, node for node and
bit for bit (tags, positions, parameters, elements: the 15 x 15 grid). On the 30 x 30
grid's `shipcad run` (every file the same bytes) the meshing process's peak went from
1,299 to 1,102 MB, and gmsh meshed the curves in 4.5 s of CPU instead of 10.1 s.

What gmsh's faces told is read from the BREP text instead:

- `face_loops`: each face's boundary curves in gmsh's order. gmsh takes a face's wires
  as they are written, leaves out the INTERNAL edges, and joins each wire's edges into
  a loop (its `GEdgeLoop`): from the wire's first edge, leaving it by its last vertex
  (its first where the wire holds it reversed), on to the next edge met there. The
  same lists as gmsh's on every face of G1, G2, W1 and the 15 x 15 grid.
- `plane_normals`: a plane face's normal as gmsh gives it at (0, 0): the plane's x
  direction crossed with its y direction, divided by its length, turned with the face
  where the file's root reverses it. The same bits as gmsh's on all 14,088 faces of the
  15 x 15 grid.

Where a wire's edges do not join into a loop that way, `face_loops` gives None and the
engine reads the whole file after all. A face whose record is not one plane and no
location gets no normal from `plane_normals`: it is meshed in its group's model, not in
the meshing process (a correct mesh, not bound to be the whole file's bytes). The repair
writes no such record on a model this module reads: a file with triangulations or
locations has no sections to cut, and is read whole.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ...brep_text import BrepText
from ...grouping import ranges
from ...sub_brep import BrepSource, plain_face_surface, source_of, sub_brep

CURVES_ONLY = True
"""Whether a large model's whole model is read as its curves alone (off: the whole file,
as before; the tests compare the two)."""


def curves_only_source(text: BrepText, name: str = "geometry.brep", records=None) -> BrepSource | None:
    """The parsed file (`sub_brep.source_of`) where its whole model is to be read as its
    curves alone: `CURVES_ONLY`, more faces than `group_model.OWN_MODEL_FACES` (the groups
    make their own models), geometry sections that can be cut, and every surface a
    plane (the normals of `plane_normals`; no face with a seam, which `face_loops` does
    not follow); else None."""
    from ...brep_text import BrepError
    from .group_model import OWN_MODEL_FACES

    if not CURVES_ONLY or text.counts[b"Locations"] > 0:
        return None
    try:
        source = source_of(text, name, records)
    except BrepError:
        return None
    if len(source.faces) <= OWN_MODEL_FACES or source.plane_lines is None:
        return None
    if np.isnan(source.plane_lines.planes[1:, 0]).any():  # a surface other than a plane: no seam to follow
        return None
    return source


def curves_text(source: BrepSource) -> bytes:
    """The BREP text of a compound of every edge of `source`, in the manifest's order,
    and of the vertices no edge holds (response points inside faces)."""
    table = source.table
    on_edges = np.zeros(len(table.kind), dtype=bool)
    on_edges[table.child_at[ranges(table.child_start[source.edges], table.child_start[source.edges + 1])]] = True
    loose = (np.flatnonzero(~on_edges[source.vertices]) + 1).tolist()
    return sub_brep(source, [], list(range(1, len(source.edges) + 1)), loose)


def import_curves(source: BrepSource) -> None:
    """`curves_text` read into the current gmsh model (`session.import_shapes`, then
    synchronised); raises gmsh's plain Exception as the import does."""
    import gmsh

    from .session import import_shapes

    handle, path = tempfile.mkstemp(prefix="shipcad-curves-", suffix=".brep")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(curves_text(source))
        import_shapes(Path(path))
        gmsh.model.occ.synchronize()
    finally:
        os.unlink(path)


def face_loops(source: BrepSource, curve_of_edge: dict[int, int],
               curve_ends: dict[int, tuple[int, ...]]) -> dict[int, list[int]] | None:
    """Face (manifest index) -> its boundary curves (gmsh tags) in the order gmsh lists
    them (the module's docstring). `curve_of_edge`: manifest edge -> gmsh curve tag;
    `curve_ends`: gmsh curve tag -> its vertices' tags in gmsh's order. None where a
    wire's edges do not join into a loop that way."""
    table = source.table
    edge_of_record = np.zeros(len(table.kind), dtype=np.int64)
    edge_of_record[source.edges] = np.arange(1, len(source.edges) + 1)
    way, at, start = table.child_way, table.child_at, table.child_start
    out: dict[int, list[int]] = {}
    for face, record in enumerate(source.faces.tolist(), start=1):
        loops: list[int] = []
        for k in range(start[record], start[record + 1]):
            wire = int(at[k])
            members = [(int(at[j]), way[j]) for j in range(start[wire], start[wire + 1]) if way[j] in b"+-"]
            if not members:
                continue
            curves = [curve_of_edge[int(edge_of_record[e])] for e, _ in members]
            first = curves.pop(0)
            ends = curve_ends[first]
            if len(ends) != 2:
                return None
            reversed_first = (members[0][1] == ord("-")) != (way[k] == ord("-"))
            at_vertex = ends[0] if reversed_first else ends[1]
            loop = [first]
            while curves:
                for i, curve in enumerate(curves):
                    ends = curve_ends[curve]
                    if len(ends) != 2:
                        return None
                    if ends[0] == at_vertex or ends[1] == at_vertex:
                        at_vertex = ends[1] if ends[0] == at_vertex else ends[0]
                        loop.append(curves.pop(i))
                        break
                else:
                    return None
            loops += loop
        out[face] = loops
    return out


def plane_normals(source: BrepSource) -> dict[int, np.ndarray]:
    """Face (manifest index) -> its normal as gmsh gives it at parameters (0, 0), for the
    faces on planes (the module's docstring); the other faces are left out."""
    planes = source.plane_lines.planes if source.plane_lines is not None else None
    if planes is None:
        return {}
    reversed_ = np.frombuffer(source.orientation, dtype=np.uint8) == ord("-")
    out = {}
    for face, record in enumerate(source.faces.tolist(), start=1):
        found = plain_face_surface(source, record)
        if found is None or found[1] != 0:
            continue
        row = planes[found[0]] if found[0] < len(planes) else None
        if row is None or math.isnan(row[0]):
            continue
        x0, x1, x2, y0, y1, y2 = row[6:12].tolist()
        n0, n1, n2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0  # gmsh's crossprod, term for term
        length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if length == 0.0:
            continue
        normal = [n0 / length, n1 / length, n2 / length]
        if reversed_[record]:
            normal = [-c for c in normal]
        out[face] = np.array(normal, dtype=float)
    return out


__all__ = ["CURVES_ONLY", "curves_only_source", "curves_text", "face_loops", "import_curves", "plane_normals"]
