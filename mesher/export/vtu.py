"""VTK unstructured grid (.vtu) writer, through meshio.

Cells, in element-number order: quads (``quad``), trias (``triangle``), beams
(``line``) and, if there are any, imprint-line edges (``line``, geometric
markers only).

Cell data:
- ``element_id`` (int): the element number used by the other writers
  (quads 1..Q, trias Q+1..Q+T, beams Q+T+1..Q+T+B, then imprint-line edges).
- ``source_id`` (int): the id of the source entity (the group's id, e.g. 17 for
  ``plate:17``; the line id for imprint-line edges).
- ``kind`` (int): 0 plate, 1 rod, 2 line (an imprint line, or a group of kind
  ``line``), 3 any other group kind.
- ``eta`` (float): the quad quality as `metrics` scores it,
  ``eta = max(1 - (2/pi) * max_i |pi/2 - a_i|, 0)`` over the four corner angles
  a_i, 0 for folded (non-convex, self-intersecting or degenerate) quads; -1 for
  trias, beams and line edges.
- ``thickness`` (float): the shell thickness; 0 for beams and line edges.

Point data: ``point_id`` (int), the response point id of a node, -1 elsewhere
(the smallest id if several points share a node).
"""
from __future__ import annotations

import os

import numpy as np

from ..mesh import ShellMesh
from ._common import atomic_path, check, int_array, line_edge_arrays, shell_thickness

FORMAT = "vtu"
SUFFIXES = (".vtu",)

KIND_CODE = {"plate": 0, "rod": 1, "line": 2}
OTHER_KIND = 3


def quad_eta(nodes: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(Q,) quality eta of each quad: the scorer's own (`metrics.quad_eta`), so that the
    field a viewer colours by is the figure the report averages."""
    from metrics import quad_eta as scored_eta

    quads = int_array(quads, 4)
    if len(quads) == 0:
        return np.zeros(0)
    return scored_eta(np.asarray(nodes, dtype=np.float64), quads)


def to_meshio(mesh: ShellMesh) -> "meshio.Mesh":
    """The meshio.Mesh that `write` writes (meshio is loaded here, by the one writer that needs it)."""
    import meshio

    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    gid = np.array([g.id for g in mesh.groups], dtype=np.int64)
    gkind = np.array([KIND_CODE.get(g.kind, OTHER_KIND) for g in mesh.groups], dtype=np.int64)
    thick = shell_thickness(mesh)

    cells, data = [], {k: [] for k in ("element_id", "source_id", "kind", "eta", "thickness")}

    def block(ctype, conn, first, sid, kind, eta, t):
        m = len(conn)
        if m == 0:
            return
        cells.append(meshio.CellBlock(ctype, conn))
        data["element_id"].append(first + np.arange(m, dtype=np.int64))
        data["source_id"].append(np.asarray(sid, dtype=np.int64))
        data["kind"].append(np.asarray(kind, dtype=np.int64))
        data["eta"].append(np.asarray(eta, dtype=np.float64))
        data["thickness"].append(np.asarray(t, dtype=np.float64))

    qg = np.asarray(mesh.quad_group, dtype=np.int64)
    tg = np.asarray(mesh.tria_group, dtype=np.int64)
    bg = np.asarray(mesh.beam_group, dtype=np.int64)
    block("quad", quads, 1, gid[qg] if nq else [], gkind[qg] if nq else [], quad_eta(nodes, quads), thick[:nq])
    block("triangle", trias, nq + 1, gid[tg] if nt else [], gkind[tg] if nt else [], np.full(nt, -1.0), thick[nq:])
    block("line", beams, nq + nt + 1, gid[bg] if nb else [], gkind[bg] if nb else [], np.full(nb, -1.0), np.zeros(nb))
    lines = line_edge_arrays(mesh)
    if lines:
        conn = np.concatenate([e for _, e in lines])
        sid = np.concatenate([np.full(len(e), lid, dtype=np.int64) for lid, e in lines])
        m = len(conn)
        block("line", conn, nq + nt + nb + 1, sid, np.full(m, KIND_CODE["line"]), np.full(m, -1.0), np.zeros(m))

    point_id = np.full(len(nodes), -1, dtype=np.int64)
    for pid in sorted(mesh.point_nodes, reverse=True):
        point_id[int(mesh.point_nodes[pid])] = pid
    return meshio.Mesh(nodes, cells, point_data={"point_id": point_id}, cell_data=data if cells else {})


def write(mesh: ShellMesh, path: str | os.PathLike, binary: bool = True, compression: str | None = "zlib") -> None:
    """Write `mesh` to `path` as VTU (meshio's writer; `binary` and `compression`
    are passed to it)."""
    import meshio

    m = to_meshio(mesh)
    with atomic_path(path) as tmp:
        meshio.write(tmp, m, file_format="vtu", binary=binary, compression=compression)
