"""gmsh's side of `mesher.relocate`: a face's mesh read from the model, its inner nodes
moved there (on the face's surface), in a face group's child after the 2D meshing."""
from __future__ import annotations

import numpy as np

from ...relocate import relocate_face
from .extract import GMSH_QUAD, GMSH_TRIANGLE


def relocate_in_model(tags: list[int]) -> int:
    """Move the inner nodes of the meshed gmsh faces `tags` where `relocate_face` finds
    better places; returns how many faces moved."""
    moved = 0
    for tag in sorted(tags):
        moved += _relocate(tag)
    return moved


def _relocate(tag: int) -> int:
    import gmsh

    node_tags, coords, _ = gmsh.model.mesh.getNodes(2, tag, includeBoundary=True, returnParametricCoord=False)
    node_tags = np.asarray(node_tags, dtype=np.int64)
    coords = np.asarray(coords, dtype=float).reshape(-1, 3)
    node_tags, first = np.unique(node_tags, return_index=True)
    coords = coords[first]
    inner_tags, _, _ = gmsh.model.mesh.getNodes(2, tag, includeBoundary=False, returnParametricCoord=False)
    inner = np.isin(node_tags, np.asarray(inner_tags, dtype=np.int64))
    quads, trias = np.zeros((0, 4), dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    for kind, _, conn in zip(*gmsh.model.mesh.getElements(2, tag)):
        rows = np.searchsorted(node_tags, np.asarray(conn, dtype=np.int64))
        if kind == GMSH_QUAD:
            quads = rows.reshape(-1, 4)
        elif kind == GMSH_TRIANGLE:
            trias = rows.reshape(-1, 3)

    def on_surface(points: np.ndarray) -> np.ndarray:
        closest, _ = gmsh.model.getClosestPoint(2, tag, points.ravel().tolist())
        return np.asarray(closest, dtype=float).reshape(-1, 3)

    new = relocate_face(coords, quads, trias, inner, on_surface)
    if new is None:
        return 0
    params = np.asarray(gmsh.model.getParametrization(2, tag, new.ravel().tolist()), dtype=float).reshape(-1, 2)
    for node, xyz, uv in zip(node_tags[inner], new, params):
        gmsh.model.mesh.setNode(int(node), xyz.tolist(), uv.tolist())
    return 1
