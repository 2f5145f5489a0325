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

from collections import Counter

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
def _web_axes(mesh: ShellMesh, faces, nodes: np.ndarray):
    """The web's plane (origin, normal) and its in-plane length and height directions:
    height from the centroid of its first strip towards that of its last."""
    centre = nodes.mean(axis=0)
    _, _, vt = np.linalg.svd(nodes - centre, full_matrices=False)
    normal = vt[2]
    first = [f for f in faces if f.web.strip == 1]
    last = [f for f in faces if f.web.strip == f.web.of]
    if not first or not last or first[0].web.of < 2:
        return None
    height = np.mean([f.centroid for f in last], axis=0) - np.mean([f.centroid for f in first], axis=0)
    height -= np.dot(height, normal) * normal
    if np.linalg.norm(height) == 0:
        return None
    height /= np.linalg.norm(height)
    length = np.cross(normal, height)
    return centre, length, height


def _crossings(p: np.ndarray, u: np.ndarray, at: float, height_axis: np.ndarray):
    """For elements (E, k, 3) with node coordinates `u` along the web (E, k): the
    elements the line u = at crosses (strictly inside their u-range), with the interval
    of the height coordinate the line covers in each."""
    lo, hi = u.min(axis=1), u.max(axis=1)
    hit = np.nonzero((lo < at) & (hi > at))[0]
    intervals = []
    k = p.shape[1]
    for e in hit:
        vs = []
        for i in range(k):
            a, b = i, (i + 1) % k
            ua, ub = u[e, a], u[e, b]
            if (ua - at) * (ub - at) < 0:
                t = (at - ua) / (ub - ua)
                q = p[e, a] + t * (p[e, b] - p[e, a])
                vs.append(float(np.dot(q, height_axis)))
            elif ua == at:
                vs.append(float(np.dot(p[e, a], height_axis)))
        if len(vs) >= 2:
            intervals.append((min(vs), max(vs)))
    return intervals


def web_cross_sections(mesh: ShellMesh, manifest: Manifest, per_web: int = CROSS_SECTIONS_PER_WEB) -> dict:
    """Elements across each web along lines across its height, at `per_web` evenly
    spaced positions along it (a line through an opening, where the elements it
    crosses leave a gap, is left out)."""
    rule = int(manifest.sizes.elements_across_web or 4)
    webs: dict[int, list] = {}
    for f in manifest.faces:
        if f.role == "web_strip" and f.web is not None:
            webs.setdefault(f.web.web, []).append(f)
    counts: Counter = Counter()
    webs_exact, off_rule = 0, []
    checked_webs = 0
    for web_id in sorted(webs):
        faces = webs[web_id]
        els = [e for f in faces for e in _face_elements(mesh, f.index)]
        quads = [e for e in els if e.shape[1] == 4]
        trias = [e for e in els if e.shape[1] == 3]
        if not els:
            continue
        node_ids = np.unique(np.concatenate([e.ravel() for e in els]))
        axes = _web_axes(mesh, faces, mesh.nodes[node_ids])
        if axes is None:
            continue
        centre, length_axis, height_axis = axes
        groups = [np.concatenate(g) for g in (quads, trias) if g]
        span = np.dot(mesh.nodes[node_ids] - centre, length_axis)
        u0, u1 = float(span.min()), float(span.max())
        if u1 - u0 <= 0:
            continue
        checked_webs += 1
        local = []
        for conn in groups:
            p = mesh.nodes[conn] - centre
            local.append((p, np.einsum("ekj,j->ek", p, length_axis)))
        web_counts = []
        for k in range(1, per_web + 1):
            at = u0 + (u1 - u0) * k / (per_web + 1) + 1e-7 * (u1 - u0)  # off the node lines of a regular mesh
            intervals = []
            for p, u in local:
                intervals += _crossings(p, u, at, height_axis)
            if not intervals:
                continue
            intervals.sort()
            gap = max(1e-3, 1e-6 * (u1 - u0))
            reach = intervals[0][1]
            through_opening = False
            for a, b in intervals[1:]:
                if a > reach + gap:
                    through_opening = True
                    break
                reach = max(reach, b)
            if through_opening:
                continue
            web_counts.append(len(intervals))
        counts.update(web_counts)
        if web_counts and all(c == rule for c in web_counts):
            webs_exact += 1
        elif web_counts:
            off_rule.append({"web": web_id, "counts": web_counts})
    total = sum(counts.values())
    return {
        "rule": rule,
        "webs": checked_webs,
        "webs_exact_everywhere": webs_exact,
        "cross_sections": total,
        "exact": counts.get(rule, 0),
        "share_exact": (counts.get(rule, 0) / total) if total else None,
        "histogram": {str(c): n for c, n in sorted(counts.items())},
        "max_across": max(counts) if counts else None,
        "webs_off_rule": off_rule[:20],
    }
