"""netgen's entities matched to the manifest's, and the BREP's `Topology` in manifest
terms, from plain arrays (`ShapeView`) the worker reads off netgen's own shape.

Everything here is numpy only, so it is tested without netgen. Faces are matched by
centre of mass, edges by the point at mid-parameter, vertices by coordinates: in
index order when every entity is where the manifest says, else by nearest point
(unique, within a tolerance) or `EntityMatchError`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...manifest import Manifest
from ...plan import Topology
from ..base import EntityMatchError


@dataclass
class ShapeView:
    """What the worker reads off netgen's shape; netgen indices are 0-based positions."""

    face_centres: np.ndarray
    """(F, 3)."""
    edge_midpoints: np.ndarray
    """(E, 3)."""
    vertex_points: np.ndarray
    """(V, 3)."""
    face_edges: list[list[int]]
    """Per face its edges (netgen indices, first occurrence order, repeats removed)."""
    edge_vertices: list[tuple[int, ...]]
    """Per edge its vertices (netgen indices) at curve parameter start, end; one if closed."""
    edge_tangents: list[tuple[np.ndarray, np.ndarray] | None]
    """Per edge the unit tangents at its start and end (None where degenerate)."""


@dataclass
class NetgenEntities:
    """netgen index (0-based) -> manifest index (1-based), per dimension."""

    face: list[int] = field(default_factory=list)
    edge: list[int] = field(default_factory=list)
    vertex: list[int] = field(default_factory=list)
    vertices_matched_by_position: int = 0
    notes: list[str] = field(default_factory=list)

    def netgen_edge(self) -> dict[int, int]:
        """manifest edge index -> netgen index."""
        return {m: i for i, m in enumerate(self.edge)}

    def netgen_face(self) -> dict[int, int]:
        return {m: i for i, m in enumerate(self.face)}


def tolerance(manifest: Manifest) -> float:
    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 1.0
    return max(1e-6 * diag, 1e-4, 0.05 * float(manifest.tolerance or 0.0))


def nearest(a: np.ndarray, b: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """For each row of a: index of the nearest row of b and its distance (chunked)."""
    idx = np.empty(len(a), dtype=np.int64)
    dist = np.empty(len(a))
    for s in range(0, len(a), chunk):
        d = np.linalg.norm(a[s:s + chunk, None, :] - b[None, :, :], axis=2)
        k = np.argmin(d, axis=1)
        idx[s:s + chunk] = k
        dist[s:s + chunk] = d[np.arange(len(k)), k]
    return idx, dist


PLURAL = {"face": "faces", "edge": "edges", "vertex": "vertices"}


def match_kind(kind: str, got: np.ndarray, want: np.ndarray, tol: float) -> tuple[list[int], int]:
    """Per netgen entity its manifest index (1-based), and how many are out of order."""
    if len(got) != len(want):
        raise EntityMatchError(f"netgen reads {len(got)} {PLURAL[kind]} in the BREP, the manifest lists {len(want)}: "
                               f"the manifest does not describe this BREP")
    if len(got) == 0:
        return [], 0
    if np.all(np.linalg.norm(got - want, axis=1) <= tol):
        return list(range(1, len(got) + 1)), 0
    idx, dist = nearest(got, want)
    bad = np.nonzero(dist > tol)[0]
    if len(bad):
        i = int(bad[0])
        raise EntityMatchError(f"netgen {kind} {i + 1} at {np.round(got[i], 3).tolist()} matches no manifest {kind} "
                               f"(nearest: {kind} {int(idx[i]) + 1} at {dist[i]:.3g} > {tol:.3g}); "
                               f"{len(bad)} unmatched")
    if len(np.unique(idx)) != len(idx):
        vals, counts = np.unique(idx, return_counts=True)
        raise EntityMatchError(f"several netgen {kind}s match manifest {kind} {int(vals[counts > 1][0]) + 1}: "
                               f"the match is ambiguous")
    mapping = [int(k) + 1 for k in idx]
    return mapping, sum(1 for i, k in enumerate(mapping) if k != i + 1)


def match_entities(manifest: Manifest, view: ShapeView) -> NetgenEntities:
    tol = tolerance(manifest)
    ents = NetgenEntities()
    ents.face, moved_f = match_kind("face", view.face_centres,
                                    np.array([f.centroid for f in manifest.faces], dtype=float).reshape(-1, 3), tol)
    ents.edge, moved_e = match_kind("edge", view.edge_midpoints,
                                    np.array([e.midpoint for e in manifest.edges], dtype=float).reshape(-1, 3), tol)
    ents.vertex, moved_v = match_kind("vertex", view.vertex_points,
                                      np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3), tol)
    # netgen, like gmsh, numbers vertices in another order than the manifest (TopExp::MapShapes):
    # counted, not news; faces or edges out of order would be
    ents.vertices_matched_by_position = moved_v
    for what, n in (("faces", moved_f), ("edges", moved_e)):
        if n:
            ents.notes.append(f"{n} {what} of the BREP are not in manifest order in netgen; matched by position")
    return ents


def read_topology(manifest: Manifest, view: ShapeView, ents: NetgenEntities) -> Topology:
    """Boundary edges per face, end vertices and tangents per edge, in manifest indices.

    netgen's face lists hold the INTERNAL edges lying inside a face too (its shape
    explorer does not tell orientations apart); the manifest names those (a face's
    `embedded_edges`), so they are left out of its boundary as gmsh leaves them out."""
    edge_vertices = {ents.edge[i]: tuple(ents.vertex[v] for v in vs) for i, vs in enumerate(view.edge_vertices)}
    edge_tangents = {ents.edge[i]: t for i, t in enumerate(view.edge_tangents)}
    face_edges = {}
    for i, edges in enumerate(view.face_edges):
        face = ents.face[i]
        inside = set(manifest.face(face).embedded_edges)
        face_edges[face] = [ents.edge[e] for e in edges if ents.edge[e] not in inside]
    return Topology(face_edges=dict(sorted(face_edges.items())), edge_vertices=dict(sorted(edge_vertices.items())),
                    edge_tangents=dict(sorted(edge_tangents.items())))
