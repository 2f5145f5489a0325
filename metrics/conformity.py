"""Conformity checks of shell meshes: duplicate, hanging and unused nodes,
free and non-manifold edges, beams off shell nodes.

Pure numpy; neighbour searches use uniform-grid hashing (sort + searchsorted),
so the cost is about linear in the mesh size (no O(N^2) pair loops).
"""

from __future__ import annotations

import numpy as np

from .arrays import column_max, column_min, distinct
from .quality import as_conn, as_nodes

__all__ = ["check_conformity", "shell_edges", "duplicate_node_pairs", "hanging_nodes"]

MAX_EXAMPLES = 20

# the 13 "positive" neighbour offsets of a 3x3x3 block plus the cell itself:
# every unordered pair of adjacent cells is visited exactly once.
_HALF_OFFSETS = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
     if (dx, dy, dz) >= (0, 0, 0)],
    dtype=np.int64,
)


def default_tol(nodes) -> float:
    """1e-6 times the bounding-box diagonal of ``nodes`` (0 if empty)."""
    pts = as_nodes(nodes)
    if len(pts) == 0:
        return 0.0
    return 1e-6 * float(np.linalg.norm(column_max(pts) - column_min(pts)))


def _cell_keys(cells: np.ndarray, m: int) -> np.ndarray:
    return (cells[:, 0] * m + cells[:, 1]) * m + cells[:, 2]


def _ranges(sorted_keys: np.ndarray, query: np.ndarray):
    """For each query key, the [left, right) range of equal sorted keys,
    expanded to (query_index, sorted_position) pairs."""
    left = np.searchsorted(sorted_keys, query, side="left")
    right = np.searchsorted(sorted_keys, query, side="right")
    cnt = right - left
    total = int(cnt.sum())
    qi = np.repeat(np.arange(len(query)), cnt)
    start = np.repeat(left - (np.cumsum(cnt) - cnt), cnt)
    pos = start + np.arange(total)
    return qi, pos


# --------------------------------------------------------------------------
# edges
# --------------------------------------------------------------------------
def shell_edges(quads, trias, n_nodes: int | None = None):
    """Unique undirected edges of the shell elements and their use counts.

    Returns ``(edges (E, 2) int64 with edges[:,0] < edges[:,1], counts (E,))``.
    Collapsed edges (both ends the same node) are skipped.
    """
    q = as_conn(quads, 4, "quads")
    t = as_conn(trias, 3, "trias")
    parts = [np.stack([q, np.roll(q, -1, axis=1)], axis=2).reshape(-1, 2),
             np.stack([t, np.roll(t, -1, axis=1)], axis=2).reshape(-1, 2)]
    e = np.concatenate(parts)
    e = e[e[:, 0] != e[:, 1]]
    if len(e) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    e = np.sort(e, axis=1)
    n = int(n_nodes) if n_nodes is not None else int(e.max()) + 1
    key = e[:, 0] * n + e[:, 1]
    ukey, counts = np.unique(key, return_counts=True)
    edges = np.column_stack([ukey // n, ukey % n])
    return edges, counts


# --------------------------------------------------------------------------
# duplicate nodes
# --------------------------------------------------------------------------
def duplicate_node_pairs(nodes, tol: float, subset=None) -> np.ndarray:
    """(P, 2) pairs (i < j) of node indices closer than or at ``tol``.

    Only nodes in ``subset`` (index array) are considered when given.
    Uses a uniform grid of cell size >= tol: close pairs lie in the same or
    adjacent cells.
    """
    pts_all = as_nodes(nodes)
    ids = np.arange(len(pts_all)) if subset is None else np.asarray(subset, dtype=np.int64)
    if len(ids) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pts = pts_all[ids]
    lo = column_min(pts)
    extent = float((column_max(pts) - lo).max())
    # cell size: >= tol, and coarse enough that keys fit in int64
    h = max(float(tol), extent / 2**20)
    if h <= 0.0:  # all points identical
        h = 1.0
    cells = np.floor((pts - lo) / h).astype(np.int64) + 1  # >= 1, room for -1
    m = int(cells.max()) + 2
    keys = _cell_keys(cells, m)
    order = np.argsort(keys, kind="stable")
    skeys = keys[order]

    found_i, found_j = [], []
    tol2 = float(tol) ** 2
    for off in _HALF_OFFSETS:
        qkeys = _cell_keys(cells + off, m)
        qi, pos = _ranges(skeys, qkeys)
        qj = order[pos]
        if not off.any():
            keep = qi < qj
            qi, qj = qi[keep], qj[keep]
        if len(qi) == 0:
            continue
        d2 = np.einsum("ij,ij->i", pts[qi] - pts[qj], pts[qi] - pts[qj])
        close = d2 <= tol2
        found_i.append(qi[close])
        found_j.append(qj[close])
    if not found_i:
        return np.zeros((0, 2), dtype=np.int64)
    a = ids[np.concatenate(found_i)]
    b = ids[np.concatenate(found_j)]
    pairs = np.sort(np.column_stack([a, b]), axis=1)
    if len(pairs):
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs


# --------------------------------------------------------------------------
# hanging nodes
# --------------------------------------------------------------------------
def _subsegments(a, b, length, h):
    """Cut each edge into ceil(length / h) equal pieces; return
    (edge index, piece start, piece end) per piece."""
    nsub = np.maximum(np.ceil(length / h).astype(np.int64), 1)
    s_edge = np.repeat(np.arange(len(a)), nsub)
    k = np.arange(int(nsub.sum())) - np.repeat(np.cumsum(nsub) - nsub, nsub)
    ns = nsub[s_edge]
    d = (b - a)[s_edge]
    s0 = a[s_edge] + (k / ns)[:, None] * d
    s1 = a[s_edge] + ((k + 1) / ns)[:, None] * d
    return s_edge, s0, s1


def _choose_cell_size(a, b, length, cp, origin, tol) -> float:
    """Cell size for the edge/node grid.

    Small cells mean many edge pieces, large cells many (piece, node)
    candidates; for anisotropic meshes neither the median nor the longest
    edge is a good size.  Starting from a short-edge length, the size is
    doubled while an estimate of the total work (pieces + candidates found
    through each piece's midpoint cell, on a sample of edges) decreases.
    """
    n_edges = len(length)
    pos = length[length > 0]
    # per array, not of one stacked copy (the 30 x 30 grid's 2.5 million ends: 0.4 s a copy)
    lo = np.minimum(np.minimum(column_min(a), column_min(b)), column_min(cp))
    hi = np.maximum(np.maximum(column_max(a), column_max(b)), column_max(cp))
    extent = float(np.max(hi - lo))
    h = float(np.quantile(pos, 0.1))
    h = max(h, extent / 2**19, 4.0 * tol, 1e-300)
    # the estimate uses a fixed, evenly spread sample of the edges
    n_sample = min(n_edges, 4096)
    sel = np.unique(np.linspace(0, n_edges - 1, n_sample).astype(np.int64))
    scale = n_edges / len(sel)
    best_h, best_cost = None, np.inf
    for _ in range(64):
        n_pieces = int(np.maximum(np.ceil(length / h), 1).sum())
        if n_pieces <= 64 * n_edges + 1024:
            _, s0, s1 = _subsegments(a[sel], b[sel], length[sel], h)
            mid = np.floor((0.5 * (s0 + s1) - origin) / h).astype(np.int64)
            ncell = np.floor((cp - origin) / h).astype(np.int64)
            m = int(max(mid.max(), ncell.max())) + 1
            nk = np.sort(_cell_keys(ncell, m))
            mk = _cell_keys(mid, m)
            occ = np.searchsorted(nk, mk, "right") - np.searchsorted(nk, mk, "left")
            cost = 8.0 * n_pieces + 4.0 * scale * float(occ.sum())
            if cost < best_cost:
                best_h, best_cost = h, cost
            elif best_h is not None:
                break  # work started to grow again
        if h >= extent:
            break
        h *= 2.0
    return best_h if best_h is not None else max(h, extent)


def _hits(pts, edges, a, b, length, cand, order, left, cnt, e_idx, tol: float, max_chunk: int):
    """The (node * len(edges) + edge) keys of the hanging (node, edge) pairs among the
    candidates of (edge, cell) pairs (`left`, `cnt`: each pair's range of nodes in
    `order`), tested in chunks of at most `max_chunk` pairs."""
    csum = np.cumsum(cnt)
    tol2 = tol * tol
    start = 0
    while start < len(cnt):
        base = csum[start - 1] if start else 0
        stop = max(int(np.searchsorted(csum, base + max_chunk, side="right")), start + 1)
        c = cnt[start:stop]
        ei = np.repeat(e_idx[start:stop], c)
        pos = np.repeat(left[start:stop] - (np.cumsum(c) - c), c) + np.arange(int(c.sum()))
        ni = cand[order[pos]]
        start = stop

        keep = (ni != edges[ei, 0]) & (ni != edges[ei, 1])
        ei, ni = ei[keep], ni[keep]
        p = pts[ni]
        pa = a[ei]
        ab = b[ei] - pa
        ap = p - pa
        t = np.einsum("ij,ij->i", ap, ab) / (length[ei] ** 2)
        inside = (t > 0.0) & (t < 1.0)
        ei, ni, p, pa, ab, ap, t = ei[inside], ni[inside], p[inside], pa[inside], \
            ab[inside], ap[inside], t[inside]
        off = ap - t[:, None] * ab
        d2 = np.einsum("ij,ij->i", off, off)
        da2 = np.einsum("ij,ij->i", ap, ap)
        pb = p - b[ei]
        db2 = np.einsum("ij,ij->i", pb, pb)
        hit = (d2 <= tol2) & (da2 > tol2) & (db2 > tol2)
        if hit.any():
            yield ni[hit] * len(edges) + ei[hit]


EDGES_PER_PASS = 200_000
"""Edges whose pieces and cells `hanging_nodes` holds at a time (the 30 x 30 grid's
1.25 million edges held 0.8 GB at once)."""


def hanging_nodes(nodes, edges, candidates, tol: float, max_chunk: int = 2_000_000):
    """Nodes lying on the open segment of a mesh edge they do not end.

    A candidate node P is hanging on edge (A, B) if P is neither A nor B,
    its distance to the segment is <= ``tol``, its projection falls strictly
    between A and B, and it is farther than ``tol`` from both ends (a node
    that close to an end is a duplicate node, not a hanging one).

    Edges are hashed into a uniform grid (each edge, cut into cell-sized
    pieces, into every cell a piece's ``tol``-inflated box touches),
    candidate nodes by their cell; candidates are tested in chunks of at
    most ``max_chunk`` (edge, node) pairs to bound memory.
    Returns ``(node_ids (H,), edge_index (H,))``: one row per (node, edge) hit.
    """
    pts = as_nodes(nodes)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    cand = np.asarray(candidates, dtype=np.int64)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if len(edges) == 0 or len(cand) == 0:
        return empty
    a = pts[edges[:, 0]]
    b = pts[edges[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    if not np.any(length > 0):
        return empty
    tol = float(tol)
    cp = pts[cand]
    origin = np.minimum(np.minimum(column_min(a), column_min(b)), column_min(cp)) - tol
    h = _choose_cell_size(a, b, length, cp, origin, tol)

    n_cells = np.floor((cp - origin) / h).astype(np.int64)
    top = np.maximum(np.maximum(column_max(a), column_max(b)), column_max(cp)) + tol
    m = int(np.floor((top - origin) / h).max()) + 2  # above every cell index an edge or a node can have
    n_keys = _cell_keys(n_cells, m)
    order = np.argsort(n_keys, kind="stable")
    s_keys = n_keys[order]
    del n_cells, n_keys
    found = []
    for first in range(0, len(edges), EDGES_PER_PASS):  # memory bounded by a pass's pieces and cells
        passed = np.arange(first, min(first + EDGES_PER_PASS, len(edges)))
        s_edge, s0, s1 = _subsegments(a[passed], b[passed], length[passed], h)
        s_edge = passed[s_edge]
        # each piece of each edge -> the cells its tol-inflated box touches
        c_lo = np.floor((np.minimum(s0, s1) - tol - origin) / h).astype(np.int64)
        c_lo = np.maximum(c_lo, 0)  # guard against round-off below the origin
        c_hi = np.floor((np.maximum(s0, s1) + tol - origin) / h).astype(np.int64)
        dims = np.maximum(c_hi - c_lo + 1, 1)
        per_sub = dims.prod(axis=1)
        total = int(per_sub.sum())
        sub_idx = np.repeat(np.arange(len(s_edge)), per_sub)
        local = np.arange(total) - np.repeat(np.cumsum(per_sub) - per_sub, per_sub)
        dy = dims[sub_idx, 1]
        dz = dims[sub_idx, 2]
        e_cells = c_lo[sub_idx] + np.column_stack([local // (dy * dz), (local // dz) % dy, local % dz])
        e_idx = s_edge[sub_idx]
        del s0, s1, c_lo, c_hi, dims, sub_idx, local, dy, dz
        q_keys = _cell_keys(e_cells, m)
        del e_cells
        # drop (edge, cell) pairs of empty cells, then chunk by candidate count
        left = np.searchsorted(s_keys, q_keys, side="left")
        cnt = np.searchsorted(s_keys, q_keys, side="right") - left
        busy = cnt > 0
        del q_keys
        found.extend(_hits(pts, edges, a, b, length, cand, order, left[busy], cnt[busy], e_idx[busy], tol, max_chunk))
    if not found:
        return empty
    # a (node, edge) pair may be found through several cells: dedupe
    key = distinct(np.concatenate(found))
    return key // len(edges), key % len(edges)


def _repeated_rows(rows: np.ndarray) -> int:
    """How many rows equal an earlier one: `len(rows) - len(np.unique(rows, axis=0))`, by one
    lexsort of the columns and a comparison of neighbours (np.unique over rows sorts a
    structured view: 0.39 s for the 30 x 30 grid's shells)."""
    order = np.lexsort(rows.T[::-1])
    ranked = rows[order]
    return int(np.count_nonzero((ranked[1:] == ranked[:-1]).all(axis=1)))


# --------------------------------------------------------------------------
# main entry point
# --------------------------------------------------------------------------
def check_conformity(nodes, quads, trias, beams=None, tol=None, other_used=None) -> dict:
    """Conformity report of a shell mesh.

    Parameters
    ----------
    nodes : (N, 2|3) coordinates;  quads : (Q, 4);  trias : (T, 3)
    beams : optional (B, 2) beam (line) elements
    tol : distance tolerance; default 1e-6 * bounding-box diagonal
    other_used : optional node ids referenced by other cells (e.g. mid-side
        nodes of reduced quad8/triangle6, vertex cells); they are not counted
        as unused.

    Returns a dict with counts and the matching arrays:

    * ``n_nodes``, ``tol``
    * ``duplicate_nodes`` (pairs of used nodes within tol), ``duplicate_node_pairs`` (P, 2)
    * ``hanging_nodes`` (distinct shell nodes lying inside a shell edge they
      do not end), ``hanging_node_ids``, ``hanging_node_examples`` (up to 20
      dicts: node, xyz, edge)
    * ``free_edges`` (edges of exactly one shell), ``free_edge_array`` (F, 2)
    * ``non_manifold_edges`` (edges of > 2 shells; normal at plate
      T-junctions), ``non_manifold_edge_array``
    * ``n_edges``
    * ``duplicate_elements`` (shells with the same node set as an earlier one)
    * ``beams_off_shell_nodes`` (beam nodes not on any shell; None without
      beams), ``beams_off_shell_node_ids``
    * ``unused_nodes``, ``unused_node_ids``
    """
    pts = as_nodes(nodes)
    n = len(pts)
    q = as_conn(quads, 4, "quads")
    t = as_conn(trias, 3, "trias")
    bm = None if beams is None else as_conn(beams, 2, "beams")
    for name, arr in (("quads", q), ("trias", t), ("beams", bm)):
        if arr is not None and arr.size and (arr.min() < 0 or arr.max() >= n):
            raise ValueError(f"{name} reference node indices outside [0, {n})")
    if tol is None:
        tol = default_tol(pts)
    tol = float(tol)

    shell_nodes = distinct(np.concatenate([q.ravel(), t.ravel()]))
    beam_nodes = distinct(bm.ravel()) if bm is not None else np.zeros(0, dtype=np.int64)
    used = np.zeros(n, dtype=bool)
    used[shell_nodes] = True
    used[beam_nodes] = True
    used_ids = np.flatnonzero(used)
    if other_used is not None:
        ou = np.asarray(other_used, dtype=np.int64).ravel()
        used[ou[(ou >= 0) & (ou < n)]] = True
    unused_ids = np.flatnonzero(~used)

    # duplicates among nodes referenced by shells/beams
    dup = duplicate_node_pairs(pts, tol, subset=used_ids)

    # edges
    edges, counts = shell_edges(q, t, n_nodes=max(n, 1))
    free = edges[counts == 1]
    nonman = edges[counts > 2]

    # hanging nodes
    h_nodes, h_edges = hanging_nodes(pts, edges, shell_nodes, tol)
    h_ids = distinct(h_nodes)
    examples = []
    if len(h_nodes):
        first = np.unique(h_nodes, return_index=True)[1][:MAX_EXAMPLES]
        for k in first:
            nid = int(h_nodes[k])
            e = edges[h_edges[k]]
            examples.append({
                "node": nid,
                "xyz": [float(v) for v in pts[nid]],
                "edge": [int(e[0]), int(e[1])],
            })

    # duplicate elements (same node set)
    dup_elems = 0
    for conn in (q, t):
        if len(conn) > 1:
            dup_elems += _repeated_rows(np.sort(conn, axis=1))

    # beams
    if bm is not None:
        is_shell = np.zeros(n, dtype=bool)
        is_shell[shell_nodes] = True
        off = beam_nodes[~is_shell[beam_nodes]]
        n_off = int(len(off))
    else:
        off, n_off = None, None

    return {
        "n_nodes": int(n),
        "tol": tol,
        "duplicate_nodes": int(len(dup)),
        "duplicate_node_pairs": dup,
        "hanging_nodes": int(len(h_ids)),
        "hanging_node_ids": h_ids,
        "hanging_node_examples": examples,
        "n_edges": int(len(edges)),
        "free_edges": int(len(free)),
        "free_edge_array": free,
        "non_manifold_edges": int(len(nonman)),
        "non_manifold_edge_array": nonman,
        "duplicate_elements": int(dup_elems),
        "beams_off_shell_nodes": n_off,
        "beams_off_shell_node_ids": off,
        "unused_nodes": int(len(unused_ids)),
        "unused_node_ids": unused_ids,
    }
