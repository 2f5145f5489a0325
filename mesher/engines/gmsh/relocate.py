"""gmsh's side of `mesher.relocate`: the faces' meshes read from the model, their inner
nodes moved there (on each face's surface), in a face group's child after the 2D meshing."""
from __future__ import annotations

import numpy as np

from ...relocate import FaceMesh, relocate_faces
from .extract import GMSH_QUAD, GMSH_TRIANGLE


def relocate_in_model(tags: list[int]) -> int:
    """Move the inner nodes of the meshed gmsh faces `tags` where `relocate_faces` finds
    better places for them (all the faces in one call: their minimisations share numpy's
    calls); returns how many faces moved. A face gmsh cannot answer for (it raises plain
    Exception) keeps its mesh: the relocation only ever improves one."""
    import gmsh

    read = []
    for tag in sorted(tags):
        try:
            read.append((tag, *_face_mesh(tag)))
        except Exception:  # noqa: BLE001 - gmsh's errors are plain Exceptions
            continue
    moved = 0
    for (tag, face, node_tags), new in zip(read, relocate_faces([face for _, face, _ in read])):
        if new is None:
            continue
        try:
            params = gmsh.model.getParametrization(2, tag, new.ravel().tolist())
            params = np.asarray(params, dtype=float).reshape(-1, 2)
        except Exception:  # noqa: BLE001
            continue
        for node, xyz, uv in zip(node_tags[face.inner], new, params):
            gmsh.model.mesh.setNode(int(node), xyz.tolist(), uv.tolist())
        moved += 1
    return moved


def _face_mesh(tag: int) -> tuple[FaceMesh, np.ndarray]:
    """Face `tag`'s nodes (its boundary's too), elements as rows of them, and its node tags."""
    import gmsh

    model = gmsh.model
    node_tags, coords, _ = model.mesh.getNodes(2, tag, includeBoundary=True, returnParametricCoord=False)
    node_tags, first = np.unique(np.asarray(node_tags, dtype=np.int64), return_index=True)
    coords = np.asarray(coords, dtype=float).reshape(-1, 3)[first]
    inner_tags, _, _ = model.mesh.getNodes(2, tag, includeBoundary=False, returnParametricCoord=False)
    inner = np.isin(node_tags, np.asarray(inner_tags, dtype=np.int64))
    quads, trias = np.zeros((0, 4), dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    for kind, _, conn in zip(*model.mesh.getElements(2, tag)):
        rows = np.searchsorted(node_tags, np.asarray(conn, dtype=np.int64))
        if kind == GMSH_QUAD:
            quads = rows.reshape(-1, 4)
        elif kind == GMSH_TRIANGLE:
            trias = rows.reshape(-1, 3)

    def on_surface(points: np.ndarray) -> np.ndarray:
        """The nearest points on the face; where gmsh cannot tell, not-a-number (the
        relocation then leaves the face as it was)."""
        try:
            closest, _ = model.getClosestPoint(2, tag, points.ravel().tolist())
        except Exception:  # noqa: BLE001
            return np.full_like(points, np.nan)
        return np.asarray(closest, dtype=float).reshape(-1, 3)

    return FaceMesh(coords, quads, trias, inner, on_surface), node_tags
