"""gmsh's entities matched to the manifest's (`match_entities` -> `Model`).

gmsh numbers entities like the manifest (TopExp::MapShapes); this is verified entity
by entity (faces: centre of mass, edges: the point at mid-parameter, vertices:
coordinates) and, where the order differs, the entities are matched by nearest point
(unique, within a tolerance) or `EntityMatchError` is raised.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..manifest import Manifest
from . import EntityMatchError


def _nearest(a: np.ndarray, b: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """For each row of a: index of the nearest row of b and its distance (chunked)."""
    idx = np.empty(len(a), dtype=np.int64)
    dist = np.empty(len(a))
    bb = np.einsum("ij,ij->i", b, b)
    for s in range(0, len(a), chunk):
        x = a[s : s + chunk]
        d2 = np.einsum("ij,ij->i", x, x)[:, None] + bb[None, :] - 2.0 * x @ b.T
        k = np.argmin(d2, axis=1)
        idx[s : s + chunk] = k
        dist[s : s + chunk] = np.linalg.norm(x - b[k], axis=1)
    return idx, dist


def match_points(kind: str, tags: list[int], got: np.ndarray, want: np.ndarray, tol: float) -> tuple[dict[int, int], int]:
    """gmsh tag -> manifest index (1-based); also the number of entities out of order."""
    if len(got) != len(want):
        raise EntityMatchError(
            f"the BREP has {len(got)} {kind}s, the manifest lists {len(want)}: the manifest does not describe this BREP"
        )
    if len(got) == 0:
        return {}, 0
    order = np.array(tags, dtype=np.int64) - 1
    if order.min() >= 0 and order.max() < len(want) and len(np.unique(order)) == len(order):
        dev = np.linalg.norm(got - want[order], axis=1)
        if np.all(dev <= tol):
            return {int(t): int(t) for t in tags}, 0
    idx, dist = _nearest(got, want)
    bad = np.nonzero(dist > tol)[0]
    if len(bad):
        i = int(bad[0])
        raise EntityMatchError(
            f"gmsh {kind} {tags[i]} at {np.round(got[i], 3).tolist()} matches no manifest {kind} "
            f"(nearest: {kind} {int(idx[i]) + 1} at {dist[i]:.3g} > {tol:.3g}); {len(bad)} unmatched"
        )
    if len(np.unique(idx)) != len(idx):
        vals, counts = np.unique(idx, return_counts=True)
        k = int(vals[counts > 1][0])
        raise EntityMatchError(f"several gmsh {kind}s match manifest {kind} {k + 1}: the match is ambiguous")
    mapping = {int(t): int(k) + 1 for t, k in zip(tags, idx)}
    moved = sum(1 for t, k in mapping.items() if t != k)
    return mapping, moved


@dataclass
class Model:
    """The gmsh model's entities in manifest terms."""

    manifest: Manifest
    face_tag: dict[int, int] = field(default_factory=dict)  # manifest index -> gmsh tag
    edge_tag: dict[int, int] = field(default_factory=dict)
    vertex_tag: dict[int, int] = field(default_factory=dict)
    tag_face: dict[int, int] = field(default_factory=dict)  # gmsh tag -> manifest index
    tag_edge: dict[int, int] = field(default_factory=dict)
    tag_vertex: dict[int, int] = field(default_factory=dict)
    curve_ends: dict[int, tuple[int, ...]] = field(default_factory=dict)
    face_curves: dict[int, list[int]] = field(default_factory=dict)  # gmsh face tag -> boundary curve tags
    curve_faces: dict[int, list[int]] = field(default_factory=dict)
    vertices_matched_by_position: int = 0


def match_entities(manifest: Manifest, messages: list[str]) -> Model:
    import gmsh

    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 1.0
    tol = max(1e-6 * diag, 1e-4, 0.05 * float(manifest.tolerance or 0.0))
    model = Model(manifest)

    faces = [t for _, t in gmsh.model.getEntities(2)]
    got = np.array([gmsh.model.occ.getCenterOfMass(2, t) for t in faces], dtype=float).reshape(-1, 3)
    want = np.array([f.centroid for f in manifest.faces], dtype=float).reshape(-1, 3)
    model.tag_face, moved_f = match_points("face", faces, got, want, tol)

    edges = [t for _, t in gmsh.model.getEntities(1)]
    mids = []
    for t in edges:
        lo, hi = gmsh.model.getParametrizationBounds(1, t)
        mids.append(gmsh.model.getValue(1, t, [0.5 * (lo[0] + hi[0])]))
    got = np.array(mids, dtype=float).reshape(-1, 3)
    want = np.array([e.midpoint for e in manifest.edges], dtype=float).reshape(-1, 3)
    model.tag_edge, moved_e = match_points("edge", edges, got, want, tol)

    verts = [t for _, t in gmsh.model.getEntities(0)]
    got = np.array([gmsh.model.getValue(0, t, []) for t in verts], dtype=float).reshape(-1, 3)
    model.tag_vertex, moved_v = match_points("vertex", verts, got, pts, tol)

    # gmsh numbers vertices in another order than TopExp::MapShapes (the manifest's,
    # documented there), so vertices matched by position are expected, not news;
    # faces or edges out of order would be
    for what, n in (("faces", moved_f), ("edges", moved_e)):
        if n:
            messages.append(f"{n} {what} of the BREP are not in manifest order in gmsh; matched by position")
    model.vertices_matched_by_position = moved_v
    model.face_tag = {i: t for t, i in model.tag_face.items()}
    model.edge_tag = {i: t for t, i in model.tag_edge.items()}
    model.vertex_tag = {i: t for t, i in model.tag_vertex.items()}

    for t in edges:
        _, down = gmsh.model.getAdjacencies(1, t)
        model.curve_ends[t] = tuple(int(v) for v in down)
    for t in faces:
        _, down = gmsh.model.getAdjacencies(2, t)
        model.face_curves[t] = [int(c) for c in down]
        for c in down:
            model.curve_faces.setdefault(int(c), []).append(t)
    return model
