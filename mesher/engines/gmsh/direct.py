"""The structured faces on planes meshed in this process, from the curves' mesh alone
(`mesher.transfinite`), rather than in face groups by gmsh.

gmsh's transfinite mesher interpolates a structured face's boundary nodes on the
surface's parameter plane; a plane's parameters are distances along two axes of it, so
the same interpolation on the nodes' positions gives gmsh's nodes (to rounding, checked
against gmsh's on G1, G2, W1 and the grids) and its elements, in its order. What a
face group costs gmsh for them (a model of their own, read back face by face) was 96 %
of their time on the 30 x 30 grid. Faces whose nodes are moved after meshing
(`MeshPlan.relocated`), faces on other surfaces, and options under which gmsh would
mesh them otherwise (smoothing, optimisation passes, higher order) stay with gmsh.
"""
from __future__ import annotations

import numpy as np

from ...build import flip_against
from ...plan.structured import boundary_cycle
from ...transfinite import corner_sicn, face_loop, grid, sides_match
from ..base import MeshingError
from .groups import CurveNodes, GroupMesh
from .settings import PP_OPTIONS, GmshSettings

NEUTRAL_OPTIONS = frozenset(PP_OPTIONS) - {"Mesh.Smoothing"} | {
    "Mesh.MeshSizeMin", "Mesh.MeshSizeMax", "Mesh.MeshSizeFactor", "Mesh.MaxNumThreads1D", "Mesh.MaxNumThreads2D",
    "General.NumThreads", "General.Terminal", "General.Verbosity"}
"""gmsh options that do not change a transfinite face's grid once its curves are meshed."""


TURNED = [0, 3, 2, 1]
"""A quad turned the other way about its first corner, as gmsh turns a face's elements
to its normal (so that they start at the corner gmsh's do)."""


def meshed_here_allowed(settings: GmshSettings, opts: dict) -> bool:
    """Whether gmsh would mesh the structured faces as `grid` does under these settings:
    no smoothing of transfinite grids (Mesh.Smoothing above 1 smooths them), no
    optimisation pass after meshing, no option this module does not know to be neutral."""
    if not settings.transfinite_here or settings.optimize:
        return False
    if float(opts.get("Mesh.Smoothing", 1)) > 1:
        return False
    return all(name in NEUTRAL_OPTIONS or name == "Mesh.Smoothing" for name in settings.overrides)


def faces_meshed_here(plan, ents, curves=None) -> dict[int, np.ndarray]:
    """Face -> its plane's normal (gmsh's, as the BREP face is turned) for the plan's
    structured faces on planes whose nodes are not moved after meshing; asked of the
    whole model, before it is dropped, or, where it holds the curves alone, read in the
    file parsed (`curves`: `curves_model.plane_normals`, the same bits)."""
    import gmsh

    moved = set(plan.relocated)
    out = {}
    if curves is not None:
        from .curves_model import plane_normals

        normals = plane_normals(curves)
        for patch in plan.structured:
            if patch.face not in moved and patch.face in normals:
                out[patch.face] = normals[patch.face]
        return out
    for patch in plan.structured:
        tag = ents.face_tag[patch.face]
        if patch.face in moved or gmsh.model.getType(2, tag) != "Plane":
            continue
        # a copy: gmsh's array holds its C buffer and a finaliser (30 x 30 grid: 80 MB for 51,000 faces)
        out[patch.face] = np.array(gmsh.model.getNormal(tag, [0.0, 0.0]), dtype=float)
    return out


def mesh_here(faces: dict[int, np.ndarray], plan, topology, ents, nodes: CurveNodes) -> GroupMesh:
    """The faces' grids as one `GroupMesh` (as a face group's child sends it: curve nodes
    as this process's numbers, the inner nodes as -(1 + row)), each element turned
    counter-clockwise about its face's normal, with its minSICN. The faces of one shape
    (the same segments along and across) are interpolated together, in face order; the
    shapes follow one another by their first face."""
    empty = np.zeros(0, dtype=np.int64)

    def edge_nodes(edge: int, start: int) -> np.ndarray:
        along = nodes.along.get(ents.edge_tag[edge], empty)
        return along if topology.edge_vertices[edge][0] == start else along[::-1]

    def vertex_node(vertex: int) -> int:
        return nodes.at_vertex[ents.vertex_tag[vertex]]

    by_shape: dict[tuple[int, ...], list[tuple[int, np.ndarray]]] = {}
    for face in sorted(faces):
        patch = plan.patch_of(face)
        cycle = boundary_cycle(topology.face_edges[face], topology.edge_vertices)
        loop = None if cycle is None else face_loop(cycle, patch.corners, edge_nodes, vertex_node)
        if loop is None or not sides_match(len(loop.nodes), loop.corner_rows):
            raise MeshingError(f"face {face}: its curves' nodes do not make a structured grid "
                               f"between corners {list(patch.corners)}")
        by_shape.setdefault((len(loop.nodes),) + loop.corner_rows, []).append((face, loop.nodes))
    out = GroupMesh()
    order, quads, counts, coords, sicn = [], [], [], [], []
    inner_so_far = 0
    for (n, *rows), members in by_shape.items():
        tags = np.stack([loop for _, loop in members])  # (k, n) boundary nodes
        boundary = nodes.coords[nodes.rows_of(tags.ravel())].reshape(len(members), n, 3)
        inner, local = grid(boundary, tuple(rows))
        k, m = len(members), inner.shape[1]
        points = np.concatenate([boundary, inner], axis=1)[:, local].reshape(-1, 4, 3)  # (k q, 4, 3)
        normals = np.repeat(np.stack([faces[face] for face, _ in members]), len(local), axis=0)
        conn = np.broadcast_to(local, (k,) + local.shape).reshape(-1, 4).copy()
        flip = flip_against(points, conn, normals, turned=TURNED)
        points[flip] = points[flip][:, TURNED]
        conn = conn.reshape(k, -1, 4)
        inner_rows = inner_so_far + np.arange(k)[:, None] * m - n  # (k, 1): local row r >= n is inner node r - n
        numbered = np.where(conn < n, np.take_along_axis(tags, np.minimum(conn, n - 1).reshape(k, -1), axis=1)
                            .reshape(conn.shape), -(1 + inner_rows[:, :, None] + conn))
        quads.append(numbered.reshape(-1, 4))
        counts.extend([local.shape[0]] * k)
        coords.append(inner.reshape(-1, 3))
        sicn.append(corner_sicn(points, normals))
        order.extend(face for face, _ in members)
        inner_so_far += k * m
    out.face_index = np.asarray(order, dtype=np.int64)
    if order:
        out.quads = np.concatenate(quads)
        out.quad_counts = np.asarray(counts, dtype=np.int64)
        out.tria_counts = np.zeros(len(order), dtype=np.int64)
        out.coords = np.concatenate(coords)
        out.sicn = np.concatenate(sicn)
    return out
