"""One mesh builder for every engine: raw arrays in engine node ids -> `ShellMesh`.

An engine hands over a `RawMesh` (its node ids and coordinates, the shell elements
of each manifest face, the segments along each rod and imprint-line edge, the node
of each response-point vertex) and a way to get the face normal at points of a
face; `build_mesh` numbers the used nodes compactly in the engine's node-id order,
turns every element counter-clockwise about its face's normal and builds the
groups (plates by plate id, rods by rod id).
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .manifest import Manifest
from .mesh import Group, ShellMesh

FaceNormals = Callable[[int, np.ndarray], np.ndarray]
"""normals(face index, (k, 3) points on it) -> (k, 3) normals of the BREP face there."""


@dataclass
class RawMesh:
    node_ids: np.ndarray
    """(N,) int64 the engine's node ids."""
    coords: np.ndarray
    """(N, 3) their coordinates."""
    quads: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(face index, (k, 4) node ids), faces in manifest order."""
    trias: list[tuple[int, np.ndarray]] = field(default_factory=list)
    beams: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(rod edge index, (k, 2) node ids), edges in manifest order."""
    lines: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(imprint line id, (k, 2) node ids) along its edges, edges in manifest order."""
    points: dict[int, int] = field(default_factory=dict)
    """Response point id -> node id."""


def _stack(parts: list[tuple[int, np.ndarray]], k: int) -> tuple[np.ndarray, np.ndarray]:
    if not parts:
        return np.zeros((0, k), dtype=np.int64), np.zeros((0,), dtype=np.int64)
    conn = np.concatenate([np.asarray(a, dtype=np.int64).reshape(-1, k) for _, a in parts])
    owner = np.concatenate([np.full(len(a), i, dtype=np.int64) for i, a in parts])
    return conn, owner


def plate_source(face) -> int | None:
    """The plate a face comes from (its first source when none is a plate)."""
    for s in face.sources:
        if s.kind == "plate":
            return s.id
    return face.sources[0].id if face.sources else None


def build_mesh(manifest: Manifest, raw: RawMesh, normals: FaceNormals) -> ShellMesh:
    q, qf = _stack(raw.quads, 4)
    t, tf = _stack(raw.trias, 3)
    b, be = _stack(raw.beams, 2)
    point_ids = np.array(list(raw.points.values()), dtype=np.int64)
    used = np.unique(np.concatenate([q.ravel(), t.ravel(), b.ravel(), point_ids]))
    ids = np.asarray(raw.node_ids, dtype=np.int64)
    order = np.argsort(ids)
    nodes = np.asarray(raw.coords, dtype=float).reshape(-1, 3)[order[np.searchsorted(ids[order], used)]]

    def remap(a):
        return np.searchsorted(used, a).astype(np.int64)

    q, t, b = remap(q), remap(t), remap(b)
    points = {pid: int(np.searchsorted(used, nid)) for pid, nid in sorted(raw.points.items())}
    by_line: dict[int, list[np.ndarray]] = defaultdict(list)
    for lid, pairs in raw.lines:
        by_line[lid].append(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
    line_edges = {lid: remap(np.concatenate(parts)) for lid, parts in sorted(by_line.items())}
    orient(nodes, q, qf, normals)
    orient(nodes, t, tf, normals)
    groups, qg, tg, bg = _groups(manifest, qf, tf, be)
    return ShellMesh(nodes=nodes, quads=q, trias=t, beams=b, groups=groups, quad_group=qg, tria_group=tg,
                     beam_group=bg, point_nodes=points, quad_face=qf, tria_face=tf, beam_edge=be,
                     line_edges=line_edges)


def orient(nodes: np.ndarray, conn: np.ndarray, faces: np.ndarray, normals: FaceNormals) -> None:
    """Flip elements (in place) so that each is counter-clockwise about its face's normal."""
    if not len(conn):
        return
    p = nodes[conn]
    cen = p.mean(axis=1)
    if conn.shape[1] == 4:
        n_el = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    else:
        n_el = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ref = np.empty_like(n_el)
    for fi in np.unique(faces):
        sel = np.nonzero(faces == fi)[0]
        ref[sel] = np.asarray(normals(int(fi), cen[sel]), dtype=float).reshape(-1, 3)
    flip = np.einsum("ij,ij->i", n_el, ref) < 0
    if np.any(flip):
        conn[flip] = conn[flip][:, ::-1]


def _groups(manifest: Manifest, qf, tf, be):
    """Plate groups (by plate id, then face), rod groups (by rod id, then edge)."""
    groups: list[Group] = []
    index: dict[tuple, int] = {}

    def group(kind, gid, thickness=None):
        key = (kind, gid)
        if key not in index:
            index[key] = len(groups)
            groups.append(Group(kind, gid, thickness))
        return index[key]

    face_group = {}
    for f in sorted(manifest.faces, key=lambda f: (plate_source(f) or 0, f.index)):
        face_group[f.index] = group("plate", plate_source(f), f.thickness)
    rod_edges = sorted(e.index for e in manifest.edges if e.rod is not None)
    edge_group = {ei: group("rod", manifest.edge(ei).rod)
                  for ei in sorted(rod_edges, key=lambda i: (manifest.edge(i).rod, i))}
    qg = np.array([face_group[i] for i in qf], dtype=np.int64)
    tg = np.array([face_group[i] for i in tf], dtype=np.int64)
    bg = np.array([edge_group[i] for i in be], dtype=np.int64)
    return groups, qg, tg, bg
