"""Full recombination: a quad-dominant mesh -> an all-quad mesh (pure numpy).

Every quad is split into 4 and every triangle into 3 quads through the midpoints
of its edges and its centre. Edge midpoints are shared by the elements on both
sides of an edge, so the result is conforming wherever the input was, across
faces too; rod beams are split in 2 at the same midpoints (they stay on shell
nodes), imprint-line edges likewise. Then a few Jacobi iterations of Laplacian
smoothing move the interior nodes of each face (never nodes on a face boundary,
a rod, an imprint line or a response point), within the face's plane for planar
faces; nodes of non-planar (warped) faces are not smoothed.
"""
from __future__ import annotations

import numpy as np

from .mesh import ShellMesh


def _edge_ids(pairs: np.ndarray, n_nodes: int):
    """Unique undirected edges of (M, 2) pairs: (unique (E, 2) sorted, inverse (M,))."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    key = lo * np.int64(n_nodes) + hi
    uniq, inv = np.unique(key, return_inverse=True)
    return np.stack([uniq // n_nodes, uniq % n_nodes], axis=1), inv


def split(mesh: ShellMesh) -> tuple[ShellMesh, np.ndarray]:
    """Split into quads; returns the new mesh and the mask of nodes that may move
    (centres and midpoints of edges interior to a face)."""
    n = len(mesh.nodes)
    q = np.asarray(mesh.quads, dtype=np.int64).reshape(-1, 4)
    t = np.asarray(mesh.trias, dtype=np.int64).reshape(-1, 3)
    b = np.asarray(mesh.beams, dtype=np.int64).reshape(-1, 2)
    line_parts = [np.asarray(v, dtype=np.int64).reshape(-1, 2) for _, v in sorted(mesh.line_edges.items())]
    qe = np.stack([q, np.roll(q, -1, axis=1)], axis=2).reshape(-1, 2)  # (4Q, 2): edges i -> i+1
    te = np.stack([t, np.roll(t, -1, axis=1)], axis=2).reshape(-1, 2)
    all_pairs = np.concatenate([qe, te, b] + line_parts) if (len(qe) + len(te) + len(b)) else np.zeros((0, 2), np.int64)
    edges, inv = _edge_ids(all_pairs, max(n, 1))
    mid = n + np.arange(len(edges), dtype=np.int64)
    cq = n + len(edges) + np.arange(len(q), dtype=np.int64)
    ct = n + len(edges) + len(q) + np.arange(len(t), dtype=np.int64)
    nodes = np.concatenate([
        mesh.nodes,
        0.5 * (mesh.nodes[edges[:, 0]] + mesh.nodes[edges[:, 1]]),
        mesh.nodes[q].mean(axis=1) if len(q) else np.zeros((0, 3)),
        mesh.nodes[t].mean(axis=1) if len(t) else np.zeros((0, 3)),
    ])
    o = 0
    mq = mid[inv[o : o + 4 * len(q)]].reshape(-1, 4)  # mq[:, i] = midpoint of edge (i, i+1)
    o += 4 * len(q)
    mt = mid[inv[o : o + 3 * len(t)]].reshape(-1, 3)
    o += 3 * len(t)
    mb = mid[inv[o : o + len(b)]]
    o += len(b)
    ml = []
    for part in line_parts:
        ml.append(mid[inv[o : o + len(part)]])
        o += len(part)

    new_q = []
    for i in range(4):  # corner i: (corner, mid(i,i+1), centre, mid(i-1,i))
        new_q.append(np.stack([q[:, i], mq[:, i], cq, mq[:, (i - 1) % 4]], axis=1))
    for i in range(3):
        new_q.append(np.stack([t[:, i], mt[:, i], ct, mt[:, (i - 1) % 3]], axis=1))
    # element order: each old quad's 4 children together, then each tria's 3
    quads_q = np.stack(new_q[:4], axis=1).reshape(-1, 4) if len(q) else np.zeros((0, 4), np.int64)
    quads_t = np.stack(new_q[4:], axis=1).reshape(-1, 4) if len(t) else np.zeros((0, 4), np.int64)
    quads = np.concatenate([quads_q, quads_t])
    group = np.concatenate([np.repeat(mesh.quad_group, 4), np.repeat(mesh.tria_group, 3)]).astype(np.int64)
    face = None
    if mesh.quad_face is not None and mesh.tria_face is not None:
        face = np.concatenate([np.repeat(mesh.quad_face, 4), np.repeat(mesh.tria_face, 3)]).astype(np.int64)
    beams = np.stack([np.stack([b[:, 0], mb], 1), np.stack([mb, b[:, 1]], 1)], axis=1).reshape(-1, 2)
    line_edges = {}
    for (lid, _), part, m in zip(sorted(mesh.line_edges.items()), line_parts, ml):
        line_edges[lid] = np.stack([np.stack([part[:, 0], m], 1), np.stack([m, part[:, 1]], 1)], axis=1).reshape(-1, 2)
    out = ShellMesh(
        nodes=nodes,
        quads=quads.astype(np.int64),
        trias=np.zeros((0, 3), dtype=np.int64),
        beams=beams.astype(np.int64),
        groups=list(mesh.groups),
        quad_group=group,
        tria_group=np.zeros(0, dtype=np.int64),
        beam_group=np.repeat(mesh.beam_group, 2).astype(np.int64),
        point_nodes=dict(mesh.point_nodes),
        quad_face=face,
        tria_face=np.zeros(0, dtype=np.int64) if face is not None else None,
        beam_edge=None if mesh.beam_edge is None else np.repeat(mesh.beam_edge, 2).astype(np.int64),
        line_edges=line_edges,
        materials=dict(mesh.materials),
        beam_web=_halves(mesh.beam_web),
        beam_flange=_halves(mesh.beam_flange),
        beam_plate_offset=_halves(mesh.beam_plate_offset),
        plate_sides=_sides_with_midpoints(mesh.plate_sides, edges, mid, n),
    )
    return out, _movable(out)


def _halves(per_beam):
    """A per-beam array for the beams split in two (each beam's halves side by side)."""
    return None if per_beam is None else np.repeat(np.asarray(per_beam), 2, axis=0)


def _sides_with_midpoints(sides, edges, mid, n):
    """Each plate side's nodes and the midpoints of the edges between two of them (a
    straight side: those edges run along it)."""
    out = {}
    for key, ids in sides.items():
        on = np.zeros(n, dtype=bool)
        on[np.asarray(ids, dtype=np.int64)] = True
        both = on[edges[:, 0]] & on[edges[:, 1]]
        out[key] = np.sort(np.concatenate([np.asarray(ids, dtype=np.int64), mid[both]]))
    return out


def _movable(mesh: ShellMesh) -> np.ndarray:
    """Nodes interior to one face: not on a face boundary edge, beam, line or point."""
    n = len(mesh.nodes)
    q = mesh.quads
    face = mesh.quad_face if mesh.quad_face is not None else np.zeros(len(q), dtype=np.int64)
    pairs = np.stack([q, np.roll(q, -1, axis=1)], axis=2).reshape(-1, 2)
    pface = np.repeat(face, 4)
    edges, inv = _edge_ids(pairs, max(n, 1))
    # an edge is interior to a face when exactly 2 element sides of that one face use it
    uses = np.bincount(inv, minlength=len(edges))
    fmin = np.full(len(edges), np.iinfo(np.int64).max)
    fmax = np.full(len(edges), np.iinfo(np.int64).min)
    np.minimum.at(fmin, inv, pface)
    np.maximum.at(fmax, inv, pface)
    boundary = ~((uses == 2) & (fmin == fmax))
    move = np.ones(n, dtype=bool)
    move[edges[boundary].ravel()] = False
    move[mesh.beams.ravel()] = False
    for e in mesh.line_edges.values():
        move[np.asarray(e).ravel()] = False
    move[list(mesh.point_nodes.values())] = False
    used = np.zeros(n, dtype=bool)
    used[q.ravel()] = True
    return move & used


def smooth(mesh: ShellMesh, movable: np.ndarray, iterations: int = 3, planar_tol: float = 1e-6) -> ShellMesh:
    """Laplacian smoothing of the movable nodes, face by face (in place; returns mesh)."""
    if iterations <= 0 or not np.any(movable):
        return mesh
    q = mesh.quads
    face = mesh.quad_face if mesh.quad_face is not None else np.zeros(len(q), dtype=np.int64)
    x = mesh.nodes
    order = np.argsort(face, kind="stable")
    bounds = np.flatnonzero(np.diff(face[order])) + 1
    for sel in np.split(order, bounds):
        fq = q[sel]
        fn = np.unique(fq.ravel())
        mv = fn[movable[fn]]
        if not len(mv):
            continue
        p = x[fn]
        c = p.mean(axis=0)
        _, sv, vt = np.linalg.svd(p - c, full_matrices=False)
        normal = vt[-1]
        size = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) or 1.0
        if np.max(np.abs((p - c) @ normal)) > planar_tol * size + 1e-9:
            continue  # warped face: leave its nodes where they are
        pairs = np.stack([fq, np.roll(fq, -1, axis=1)], axis=2).reshape(-1, 2)
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        bb = np.concatenate([pairs[:, 1], pairs[:, 0]])
        key = np.unique(np.minimum(a, bb) * len(x) + np.maximum(a, bb))
        ea, eb = key // len(x), key % len(x)
        a = np.concatenate([ea, eb])
        bb = np.concatenate([eb, ea])
        keep = movable[a]
        a, bb = a[keep], bb[keep]
        deg = np.bincount(a, minlength=len(x))
        for _ in range(iterations):
            acc = np.zeros_like(x)
            np.add.at(acc, a, x[bb])
            newp = acc[mv] / deg[mv][:, None]
            newp -= np.outer((newp - c) @ normal, normal)  # stay in the face's plane
            x[mv] = newp
    return mesh


def full_quad(mesh: ShellMesh, iterations: int = 3) -> ShellMesh:
    """All-quad version of `mesh` (a new ShellMesh; the input is not modified)."""
    out, movable = split(mesh)
    out.nodes = out.nodes.copy()
    return smooth(out, movable, iterations)


__all__ = ["full_quad", "smooth", "split"]
