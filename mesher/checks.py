"""Every check of a mesh against the manifest it was made from, in one place.

- `divisions`: each BREP edge whose element count the manifest fixes (1 across a web
  strip) is exactly that many mesh edges.
- `strips_one_across`: web strip faces (with nothing embedded) with no interior node.
- `web_cross_sections`: what a class surveyor counts: along lines across each web's
  height, at nine positions along the web, how many elements the line crosses
  (positions through an opening left out). The rule is `elements_across_web` (4).
- `response_points`: every response point is a mesh node at its own position.
- `triangles_on_webs`: triangles on web strip faces; `web_triangles`: each face with
  triangles and why (`WEB_TRIANGLE_REASONS`).

The mesh stage (`mesher.stage`), the bench and the tests all call these.
"""
from __future__ import annotations

import numpy as np

from .manifest import Manifest
from .mesh import ShellMesh

POINT_TOLERANCE = 1e-3
"""mm: a response point's node may be this far from the point (coordinates are
written with far more digits than that; gmsh puts the node on the BREP vertex)."""

CROSS_SECTIONS_PER_WEB = 9


def _edge_pairs(mesh: ShellMesh) -> np.ndarray:
    """The mesh's distinct shell edges, each (smaller node, larger node), in order."""
    from metrics.arrays import distinct

    cells = [mesh.quads[:, [i, (i + 1) % 4]] for i in range(4)] + [mesh.trias[:, [i, (i + 1) % 3]] for i in range(3)]
    pairs = np.sort(np.concatenate(cells), axis=1)
    n = max(len(mesh.nodes), 1)
    keys = distinct(pairs[:, 0] * n + pairs[:, 1])
    return np.column_stack([keys // n, keys % n])


MATCH_CELL = 1.0
"""mm: mesh edges are bucketed by midpoint in cells this size; a BREP edge's matches are
looked for in the 27 cells around its midpoint."""

_NEIGHBOURS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)], dtype=np.int64)


def divisions(mesh: ShellMesh, manifest: Manifest) -> dict:
    """Each BREP edge with fixed `divisions` is that many mesh edges: with divisions 1,
    one mesh edge joining the BREP edge's two ends (same midpoint, same length)."""
    fixed = [e for e in manifest.edges if e.divisions]
    if not fixed:
        return {"checked_edges": 0, "violations": 0, "violating_edges": []}
    pairs = _edge_pairs(mesh)
    p0, p1 = mesh.nodes[pairs[:, 0]], mesh.nodes[pairs[:, 1]]
    found = _matching_edges((p0 + p1) / 2, np.linalg.norm(p1 - p0, axis=1),
                            np.array([e.midpoint for e in fixed], dtype=float),
                            np.array([e.length for e in fixed], dtype=float))
    violations = [e.index for e, n in zip(fixed, found.tolist()) if n != e.divisions]
    return {"checked_edges": len(fixed), "violations": len(violations), "violating_edges": violations[:20]}


def _matching_edges(mids: np.ndarray, lengths: np.ndarray, want_mid: np.ndarray, want_length: np.ndarray) -> np.ndarray:
    """For each wanted edge (midpoint, length), how many mesh edges have its length (to
    1e-4 of it, at least 1e-3 mm) and its midpoint (to 1e-3 of its length + 1e-6 mm),
    among the mesh edges in the cells around its midpoint."""
    from metrics.arrays import column_min

    counts = np.zeros(len(want_mid), dtype=np.int64)
    if not len(mids):
        return counts
    cell = max(MATCH_CELL, float(np.ptp(np.vstack([mids, want_mid]), axis=0).max()) / 2**20)  # keys fit int64
    mesh_cells = np.floor(mids / cell).astype(np.int64)
    want_cells = np.floor(want_mid / cell).astype(np.int64)
    origin = np.minimum(column_min(mesh_cells), column_min(want_cells)) - 1
    mesh_cells -= origin
    want_cells -= origin
    m = int(max(mesh_cells.max(), want_cells.max())) + 2

    def key(c):
        return (c[:, 0] * m + c[:, 1]) * m + c[:, 2]

    order = np.argsort(key(mesh_cells), kind="stable")
    sorted_keys = key(mesh_cells)[order]
    length_tol = np.maximum(1e-3, 1e-4 * want_length)
    mid_tol = 1e-3 * want_length + 1e-6
    for offset in _NEIGHBOURS:
        query = key(want_cells + offset)
        left = np.searchsorted(sorted_keys, query, side="left")
        n = np.searchsorted(sorted_keys, query, side="right") - left
        wanted = np.repeat(np.arange(len(query)), n)
        k = order[np.repeat(left - (np.cumsum(n) - n), n) + np.arange(int(n.sum()))]
        ok = (np.abs(lengths[k] - want_length[wanted]) <= length_tol[wanted]) & \
            (np.linalg.norm(mids[k] - want_mid[wanted], axis=1) <= mid_tol[wanted])
        counts += np.bincount(wanted[ok], minlength=len(query))
    return counts


def strips_one_across(mesh: ShellMesh, manifest: Manifest) -> dict:
    """Web strip faces with nothing embedded whose elements have no interior node."""
    from metrics.arrays import distinct

    strips = [f.index for f in manifest.faces
              if f.role == "web_strip" and not f.embedded_edges and not f.embedded_vertices]
    if not strips:
        return {"strips": 0, "one_across": 0, "not_one_across": []}
    face_ids = np.array(sorted(set(strips)), dtype=np.int64)
    n = max(len(mesh.nodes), 1)
    edge_keys, edge_strip, node_keys = [], [], []
    for conn, face_of in ((mesh.quads, mesh.quad_face), (mesh.trias, mesh.tria_face)):
        if face_of is None or not len(conn):
            continue
        on = np.isin(face_of, face_ids)
        conn, strip = conn[on], np.searchsorted(face_ids, np.asarray(face_of)[on])
        k = conn.shape[1]
        ends = np.sort(np.stack([conn, np.roll(conn, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        edge_keys.append(ends[:, 0] * n + ends[:, 1])
        edge_strip.append(np.repeat(strip, k))
        node_keys.append(np.repeat(strip, k) * n + conn.ravel())
    meshed, inner = set(), set()
    if edge_keys:
        edge_ids, edge_of = np.unique(np.concatenate(edge_keys), return_inverse=True)
        strip_of_edge = np.concatenate(edge_strip)
        per_strip, uses = np.unique(strip_of_edge * len(edge_ids) + edge_of.reshape(-1), return_counts=True)
        boundary = edge_ids[per_strip[uses == 1] % len(edge_ids)]
        boundary_strip = per_strip[uses == 1] // len(edge_ids)
        on_boundary = np.concatenate([boundary_strip * n + boundary // n, boundary_strip * n + boundary % n])
        nodes = distinct(np.concatenate(node_keys))
        meshed = set(face_ids[distinct(nodes // n)].tolist())
        interior = np.setdiff1d(nodes, distinct(on_boundary), assume_unique=True)
        inner = set(face_ids[distinct(interior // n)].tolist())
    bad = [f for f in strips if f not in meshed or f in inner]
    return {"strips": len(strips), "one_across": len(strips) - len(bad), "not_one_across": bad[:20]}


def triangles_on_webs(mesh: ShellMesh, manifest: Manifest) -> int:
    if mesh.tria_face is None or not len(mesh.tria_face):
        return 0
    web_faces = np.array(sorted(f.index for f in manifest.faces if f.role == "web_strip"), dtype=np.int64)
    return int(np.count_nonzero(np.isin(mesh.tria_face, web_faces)))


WEB_TRIANGLE_REASONS = {
    "opening": "the strip is cut by an opening (its elements touch it)",
    "odd_boundary": "an odd number of mesh segments round the face: quads alone cannot close it",
    "embedded": "an edge or point of other structure lies inside the face",
    "recombination": "gmsh's recombination left it (none of the above)",
}


def web_triangles(mesh: ShellMesh, manifest: Manifest, band: tuple[np.ndarray, np.ndarray]) -> dict:
    """Every web strip face with triangles, how many, and why (the first of
    `WEB_TRIANGLE_REASONS` that holds). `band`: the (quads, trias) masks of the
    openings' immediate bands (`mesher.stage.opening_band`)."""
    from metrics.arrays import distinct

    faces = {f.index: f for f in manifest.faces if f.role == "web_strip"}
    out = {"total": 0, "by_reason": {k: 0 for k in WEB_TRIANGLE_REASONS}, "faces": []}
    if mesh.tria_face is None or mesh.quad_face is None or not len(mesh.tria_face):
        return out
    tria_face = np.asarray(mesh.tria_face, dtype=np.int64)
    quad_face = np.asarray(mesh.quad_face, dtype=np.int64)
    on_web = np.isin(tria_face, np.array(sorted(faces), dtype=np.int64))
    if not on_web.any():
        return out
    touched = set(distinct(np.concatenate([quad_face[band[0]], tria_face[band[1]]])).tolist())
    with_trias, n_trias = np.unique(tria_face[on_web], return_counts=True)
    segments = _boundary_segments(mesh, with_trias)
    for face, n, around in zip(with_trias.tolist(), n_trias.tolist(), segments.tolist()):
        entry = faces[face]
        if face in touched:
            reason = "opening"
        elif around % 2:
            reason = "odd_boundary"
        elif entry.embedded_edges or entry.embedded_vertices:
            reason = "embedded"
        else:
            reason = "recombination"
        out["total"] += n
        out["by_reason"][reason] += n
        out["faces"].append({"face": face, "web": entry.web.web if entry.web else None,
                             "triangles": n, "reason": reason})
    return out


def _boundary_segments(mesh: ShellMesh, faces: np.ndarray) -> np.ndarray:
    """Per face of `faces` (sorted), the mesh edges used by one of its elements only."""
    keys, labels = [], []
    n = len(mesh.nodes)
    for cells, face_of in ((mesh.quads, mesh.quad_face), (mesh.trias, mesh.tria_face)):
        mine = np.isin(face_of, faces)
        if not mine.any():
            continue
        c = cells[mine]
        pairs = np.sort(np.stack([c, np.roll(c, -1, axis=1)], 2).reshape(-1, 2), axis=1)
        keys.append(pairs[:, 0] * n + pairs[:, 1])
        labels.append(np.repeat(np.searchsorted(faces, face_of[mine]), c.shape[1]))
    key, label = np.concatenate(keys), np.concatenate(labels)
    _, first, uses = np.unique(label * (n * n) + key, return_index=True, return_counts=True)
    return np.bincount(label[first][uses == 1], minlength=len(faces))


def response_points(mesh: ShellMesh, manifest: Manifest, tolerance: float = POINT_TOLERANCE) -> dict:
    """Response points that are not a mesh node at their own position."""
    total, missing = 0, []
    for v in manifest.vertices:
        for s in v.sources:
            if s.kind != "response_point":
                continue
            total += 1
            node = mesh.point_nodes.get(s.id)
            if node is None or np.linalg.norm(mesh.nodes[node] - np.asarray(v.xyz, dtype=float)) > tolerance:
                missing.append(s.id)
    return {"total": total, "not_nodes": sorted(missing)}


# ----------------------------------------------------------------- web cross-sections
def web_cross_sections(mesh: ShellMesh, manifest: Manifest, per_web: int = CROSS_SECTIONS_PER_WEB,
                       band: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Elements across each web along lines across its height, at `per_web` evenly
    spaced positions along it (a line through an opening, where the elements it
    crosses leave a gap, is left out; with `band`, (quads, trias) masks of the
    openings' immediate bands, so is a line crossing one of those elements). A web is the elements of its strip faces; its
    length and height directions come from those elements (`metrics.webs.web_axes`,
    along its longest straight sides: a notch in a strip does not tilt them) and the
    counting is `metrics.webs.cross_section_counts`: what `shipcad score` counts on a
    mesh alone."""
    return web_cross_sections_for(mesh, manifest, [band], per_web)[0]


def web_cross_sections_for(mesh: ShellMesh, manifest: Manifest, bands: list, per_web: int = CROSS_SECTIONS_PER_WEB,
                           by_web: tuple[dict, dict] | None = None) -> list[dict]:
    """`web_cross_sections` once per entry of `bands` (None: no band), the webs' elements
    and axes found once for all; `by_web`: `elements_by_web` of the mesh, when known."""
    from metrics.webs import cross_section_counts_each, summarize_counts, web_axes

    rule = int(manifest.sizes.elements_across_web or 4)
    webs = web_strip_faces(manifest)
    quads_of, trias_of = by_web if by_web is not None else elements_by_web(mesh, webs)
    counts: list[dict] = [{} for _ in bands]
    for web_id in sorted(webs):
        blocks = [mesh.quads[quads_of[web_id]], mesh.trias[trias_of[web_id]]]
        if not any(len(b) for b in blocks):
            continue
        axes = web_axes(mesh.nodes, [b for b in blocks if len(b)])
        if axes is None:
            continue
        excluded = [None if band is None else [band[0][quads_of[web_id]], band[1][trias_of[web_id]]] for band in bands]
        for k, found in enumerate(cross_section_counts_each(mesh.nodes, blocks, *axes, per_web, excluded)):
            counts[k][web_id] = found
    return [summarize_counts(per_web_counts, rule) for per_web_counts in counts]


def web_strip_faces(manifest: Manifest) -> dict[int, list]:
    """{web: its strip faces}, in the manifest's order."""
    webs: dict[int, list] = {}
    for f in manifest.faces:
        if f.role == "web_strip" and f.web is not None:
            webs.setdefault(f.web.web, []).append(f)
    return webs


def elements_by_web(mesh: ShellMesh, webs: dict) -> tuple[dict, dict]:
    """{web: quad indices}, {web: tria indices} of the elements on the web's strip faces."""
    from metrics.webs import group_elements

    n_faces = max([f.index for faces in webs.values() for f in faces] + [0]) + 1
    none = min(list(webs) + [0]) - 1  # a label that is no web
    web_of_face = np.full(n_faces, none, dtype=np.int64)
    for web_id, faces in webs.items():
        web_of_face[[f.index for f in faces]] = web_id
    out = []
    for face_of, n in ((mesh.quad_face, len(mesh.quads)), (mesh.tria_face, len(mesh.trias))):
        if face_of is None or not len(face_of):
            labels = np.full(n, none, dtype=np.int64)
        else:
            face_of = np.asarray(face_of, dtype=np.int64)
            inside = (face_of >= 0) & (face_of < n_faces)
            labels = np.where(inside, web_of_face[np.clip(face_of, 0, n_faces - 1)], none)
        out.append(group_elements(labels, webs))
    return out[0], out[1]
