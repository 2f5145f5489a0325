"""gmsh MSH 4.1 ASCII writer (own code: neither the gmsh API nor meshio).

Layout:
- ``$PhysicalNames``: one physical group per output set, named by the set's name
  (``plate:17``, ``rod:3``, ``line:5``, ``point:126``), dimension 2 for plates,
  1 for rods and lines, 0 for points. Physical tags are 1, 2, ... in the order of
  `_common.collect` (unique over all dimensions).
- ``$Entities``: one entity per physical group (a surface per plate group, a curve
  per rod or line group, a point per response point), entity tags 1, 2, ... per
  dimension; curve and surface bounding boxes are those of their nodes, no
  bounding entities. Nodes that no element uses (if any) are attached to one
  extra surface entity without a physical group.
- ``$Nodes``: node tag = index + 1. Each node is listed once, in the block of the
  first entity of the highest dimension that uses it.
- ``$Elements``: types 3 (4-node quad), 2 (3-node triangle), 1 (2-node line),
  15 (point). Tags: quads 1..Q, trias Q+1..Q+T, beams Q+T+1..Q+T+B, then the
  imprint-line edges, then one point element per response point.

Imprint lines (`ShellMesh.line_edges`) are written, only when there are any, as
2-node line elements in a ``line:<id>`` physical group: they are geometric
markers (edges of shell elements along the line), not structural elements.

Coordinates use the shortest text that reads back to the same float64, so the
output is exact and byte-identical for the same mesh.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..mesh import ShellMesh
from ._common import (KIND_DIM, atomic_open, check, collect, int_array, real, shared_reprs, write_real_rows,
                      write_table)

FORMAT = "msh"
SUFFIXES = (".msh",)

QUAD, TRIA, LINE, POINT = 3, 2, 1, 15


@dataclass
class _Entity:
    dim: int
    tag: int
    phys: int | None
    name: str | None
    blocks: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)
    """(gmsh element type, element tags, (M, k) 0-based node indices)."""
    extra_nodes: np.ndarray | None = None

    def node_ids(self) -> np.ndarray:
        parts = [conn.ravel() for _, _, conn in self.blocks]
        if self.extra_nodes is not None:
            parts.append(self.extra_nodes)
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def _entities(mesh: ShellMesh) -> list[_Entity]:
    quads = int_array(mesh.quads, 4)
    trias = int_array(mesh.trias, 3)
    beams = int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    n_line_edges = sum(len(e) for c in collect(mesh) for e in c.line_edges)
    next_tag = {0: 1, 1: 1, 2: 1}
    phys = 0
    ents: list[_Entity] = []
    point_elem = nq + nt + nb + n_line_edges + 1
    for c in collect(mesh):
        parts: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
        if c.quads:
            i = np.asarray(c.quads, dtype=np.int64)
            parts.setdefault(2, []).append((QUAD, i + 1, quads[i]))
        if c.trias:
            i = np.asarray(c.trias, dtype=np.int64)
            parts.setdefault(2, []).append((TRIA, nq + i + 1, trias[i]))
        if c.beams:
            i = np.asarray(c.beams, dtype=np.int64)
            parts.setdefault(1, []).append((LINE, nq + nt + i + 1, beams[i]))
        for edges, off in zip(c.line_edges, c.line_edge_offset):
            tags = nq + nt + nb + off + 1 + np.arange(len(edges), dtype=np.int64)
            parts.setdefault(1, []).append((LINE, tags, edges))
        if c.point_node is not None:
            parts.setdefault(0, []).append(
                (POINT, np.array([point_elem], dtype=np.int64), np.array([[c.point_node]], dtype=np.int64))
            )
            point_elem += 1
        # The kind decides the dimension; a set with elements of several
        # dimensions (not expected) gets one entity per dimension.
        for dim in sorted(parts, key=lambda d: (d != KIND_DIM.get(c.kind, d), -d)):
            phys += 1
            ents.append(_Entity(dim, next_tag[dim], phys, c.name, parts[dim]))
            next_tag[dim] += 1
    n = len(mesh.nodes)
    used = np.zeros(n, dtype=bool)
    for e in ents:
        used[e.node_ids()] = True
    orphans = np.flatnonzero(~used)
    if len(orphans):
        ents.append(_Entity(2, next_tag[2], None, None, [], extra_nodes=orphans))
    return ents


def _nodes_by_owner(owner: np.ndarray, n_entities: int) -> list[tuple[int, np.ndarray]]:
    """(entity, its nodes in ascending order) for every entity: one sort of all nodes
    by owner, not a scan of all nodes per entity (which grows with entities x nodes)."""
    order = np.argsort(owner, kind="stable")
    counts = np.bincount(owner[owner >= 0], minlength=n_entities)
    ends = np.cumsum(counts) + int(np.count_nonzero(owner < 0))
    return [(k, order[end - count:end]) for k, (count, end) in enumerate(zip(counts.tolist(), ends.tolist()))]


def _bbox(nodes: np.ndarray, ids: np.ndarray) -> str:
    pts = nodes[np.unique(ids)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return " ".join(real(v) for v in (*lo, *hi))


def write(mesh: ShellMesh, path: str | os.PathLike) -> None:
    """Write `mesh` to `path` as gmsh MSH 4.1 ASCII."""
    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    n = len(nodes)
    ents = _entities(mesh)
    named = [e for e in ents if e.phys is not None]

    # Node ownership: highest dimension first, then entity order.
    owner = np.full(n, -1, dtype=np.int64)
    for k in sorted(range(len(ents)), key=lambda k: (-ents[k].dim, k)):
        ids = np.unique(ents[k].node_ids())
        free = ids[owner[ids] < 0]
        owner[free] = k

    with atomic_open(path) as f:
        w = f.write
        w("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")

        w(f"$PhysicalNames\n{len(named)}\n")
        for e in named:
            w(f'{e.dim} {e.phys} "{e.name}"\n')
        w("$EndPhysicalNames\n")

        w("$Entities\n")
        counts = [sum(1 for e in ents if e.dim == d) for d in (0, 1, 2)]
        w(f"{counts[0]} {counts[1]} {counts[2]} 0\n")
        for d in (0, 1, 2):
            for e in ents:
                if e.dim != d:
                    continue
                phys = f"1 {e.phys}" if e.phys is not None else "0"
                ids = e.node_ids()
                if d == 0:
                    xyz = " ".join(real(v) for v in nodes[ids[0]])
                    w(f"{e.tag} {xyz} {phys}\n")
                else:
                    w(f"{e.tag} {_bbox(nodes, ids)} {phys} 0\n")
        w("$EndEntities\n")

        blocks = [(k, ids) for k, ids in sorted(_nodes_by_owner(owner, len(ents)), key=lambda b: (-ents[b[0]].dim, b[0]))
                  if len(ids)]
        w("$Nodes\n")
        w(f"{len(blocks)} {n} {1 if n else 0} {n}\n")
        for k, ids in blocks:
            e = ents[k]
            w(f"{e.dim} {e.tag} 0 {len(ids)}\n")
            write_table(w, [ids + 1], "%d\n")
            write_real_rows(w, nodes[ids], "%s %s %s\n", reprs=shared_reprs(nodes, ids))
        w("$EndNodes\n")

        # Element blocks in tag order: quads, trias, lines (beams, then imprint
        # lines), points; within a type, by entity.
        eblocks = [(e, typ, tags, conn) for e in ents for typ, tags, conn in e.blocks]
        eblocks.sort(key=lambda b: int(b[2][0]))
        n_el = sum(len(b[2]) for b in eblocks)
        lo = min((int(b[2].min()) for b in eblocks), default=0)
        hi = max((int(b[2].max()) for b in eblocks), default=0)
        w("$Elements\n")
        w(f"{len(eblocks)} {n_el} {lo} {hi}\n")
        for e, typ, tags, conn in eblocks:
            w(f"{e.dim} {e.tag} {typ} {len(tags)}\n")
            write_table(w, [tags, *(conn + 1).T], " ".join(["%d"] * (1 + conn.shape[1])) + "\n")
        w("$EndElements\n")
