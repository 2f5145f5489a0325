"""Every check of a mesh against the manifest it was made from, in one place.

- `divisions`: each BREP edge whose element count the manifest fixes (1 across a web
  strip) is exactly that many mesh edges.
- `strips_one_across`: web strip faces (with nothing embedded) with no interior node.
- `web_cross_sections`: what a class surveyor counts: along lines across each web's
  height, at nine positions along the web, how many elements the line crosses
  (positions through an opening left out). The rule is `elements_across_web` (4).
- `response_points`: every response point is a mesh node at its own position.
- `triangles_on_webs`: triangles on web strip faces.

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
    cells = [mesh.quads[:, [i, (i + 1) % 4]] for i in range(4)] + [mesh.trias[:, [i, (i + 1) % 3]] for i in range(3)]
    return np.unique(np.sort(np.concatenate(cells), axis=1), axis=0)


def divisions(mesh: ShellMesh, manifest: Manifest) -> dict:
    """Each BREP edge with fixed `divisions` is that many mesh edges: with divisions 1,
    one mesh edge joining the BREP edge's two ends (same midpoint, same length)."""
    fixed = [e for e in manifest.edges if e.divisions]
    if not fixed:
        return {"checked_edges": 0, "violations": 0, "violating_edges": []}
    pairs = _edge_pairs(mesh)
    p0, p1 = mesh.nodes[pairs[:, 0]], mesh.nodes[pairs[:, 1]]
    mids = (p0 + p1) / 2
    lengths = np.linalg.norm(p1 - p0, axis=1)
    cell = 1.0  # mm: mesh edges bucketed by midpoint; a match is looked for in the 27 cells around
    buckets: dict[tuple, list[int]] = {}
    for k, key in enumerate(map(tuple, np.floor(mids / cell).astype(np.int64))):
        buckets.setdefault(key, []).append(k)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    violations = []
    for e in fixed:
        mid = np.array(e.midpoint)
        base = np.floor(mid / cell).astype(np.int64)
        count = 0
        for off in offsets:
            for k in buckets.get((base[0] + off[0], base[1] + off[1], base[2] + off[2]), ()):
                if abs(lengths[k] - e.length) <= max(1e-3, 1e-4 * e.length) and \
                        np.linalg.norm(mids[k] - mid) <= 1e-3 * e.length + 1e-6:
                    count += 1
        if count != e.divisions:
            violations.append(e.index)
    return {"checked_edges": len(fixed), "violations": len(violations), "violating_edges": violations[:20]}


def _face_elements(mesh: ShellMesh, face: int) -> list[np.ndarray]:
    els = []
    if mesh.quad_face is not None:
        els.append(mesh.quads[mesh.quad_face == face])
    if mesh.tria_face is not None:
        els.append(mesh.trias[mesh.tria_face == face])
    return [e for e in els if len(e)]


def strips_one_across(mesh: ShellMesh, manifest: Manifest) -> dict:
    """Web strip faces with nothing embedded whose elements have no interior node."""
    ok, bad = 0, []
    for f in manifest.faces:
        if f.role != "web_strip" or f.embedded_edges or f.embedded_vertices:
            continue
        els = _face_elements(mesh, f.index)
        if not els:
            bad.append(f.index)
            continue
        pairs = np.sort(np.concatenate([np.stack([e, np.roll(e, -1, axis=1)], 2).reshape(-1, 2) for e in els]), axis=1)
        uniq, counts = np.unique(pairs, axis=0, return_counts=True)
        inner = np.setdiff1d(np.unique(np.concatenate([e.ravel() for e in els])), uniq[counts == 1].ravel())
        if len(inner):
            bad.append(f.index)
        else:
            ok += 1
    return {"strips": ok + len(bad), "one_across": ok, "not_one_across": bad[:20]}


def triangles_on_webs(mesh: ShellMesh, manifest: Manifest) -> int:
    if mesh.tria_face is None or not len(mesh.tria_face):
        return 0
    web_faces = np.array(sorted(f.index for f in manifest.faces if f.role == "web_strip"), dtype=np.int64)
    return int(np.count_nonzero(np.isin(mesh.tria_face, web_faces)))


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
def web_cross_sections(mesh: ShellMesh, manifest: Manifest, per_web: int = CROSS_SECTIONS_PER_WEB) -> dict:
    """Elements across each web along lines across its height, at `per_web` evenly
    spaced positions along it (a line through an opening, where the elements it
    crosses leave a gap, is left out). A web is the elements of its strip faces; its
    length and height directions come from those elements (`metrics.webs.web_axes`),
    and the counting is `metrics.webs.cross_section_counts`: what `shipcad score`
    counts on a mesh alone."""
    from metrics.webs import cross_section_counts, summarize_counts, web_axes

    rule = int(manifest.sizes.elements_across_web or 4)
    webs: dict[int, list] = {}
    for f in manifest.faces:
        if f.role == "web_strip" and f.web is not None:
            webs.setdefault(f.web.web, []).append(f)
    quads_of, trias_of = _elements_by_web(mesh, webs)
    per_web_counts = {}
    for web_id in sorted(webs):
        blocks = [b for b in (mesh.quads[quads_of[web_id]], mesh.trias[trias_of[web_id]]) if len(b)]
        axes = web_axes(mesh.nodes, blocks)
        if axes is not None:
            per_web_counts[web_id] = cross_section_counts(mesh.nodes, blocks, *axes, per_web=per_web)
    return summarize_counts(per_web_counts, rule)


def _elements_by_web(mesh: ShellMesh, webs: dict) -> tuple[dict, dict]:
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
