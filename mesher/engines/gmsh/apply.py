"""`apply_plan`: a `MeshPlan` set on the gmsh model (manifest indices -> gmsh tags)."""
from __future__ import annotations

from ...plan import MeshPlan
from .match import GmshEntities
from .settings import GmshSettings


def apply_plan(plan: MeshPlan, ents: GmshEntities, settings: GmshSettings) -> None:
    """Embedded entities, point sizes, exact divisions, structured faces, per-face
    algorithms; on the entities the model holds (a face group's model holds some).
    Each entity the model holds is looked up in the plan, never the plan scanned: a
    large model's face groups each apply it (30 x 30 grid: 0.06 s of a 128-face group's
    0.46 s set-up went to scanning the plan's 55,000 faces and 130,000 edges)."""
    import gmsh

    mesh = gmsh.model.mesh
    faces = sorted(ents.tag_face[t] for _, t in gmsh.model.getEntities(2))
    edges = [ents.tag_edge[t] for _, t in gmsh.model.getEntities(1)]
    for face in faces:
        inside = plan.embedded_edges.get(face)
        if inside:
            mesh.embed(1, [ents.edge_tag[e] for e in inside], 2, ents.face_tag[face])
        points = plan.embedded_vertices.get(face)
        if points:
            mesh.embed(0, [ents.vertex_tag[v] for v in points], 2, ents.face_tag[face])
    by_size: dict[float, list[tuple[int, int]]] = {}
    for v in (v for _, v in gmsh.model.getEntities(0) if v in ents.tag_vertex):
        by_size.setdefault(plan.vertex_sizes[ents.tag_vertex[v]], []).append((0, v))
    for size, points in by_size.items():  # one call per size: each call costs its list's conversion (30 x 30 grid: 74,000)
        mesh.setSize(points, size)
    for curve in sorted(ents.edge_tag[e] for e in edges if e in plan.divisions):
        mesh.setTransfiniteCurve(curve, plan.divisions[ents.tag_edge[curve]] + 1)
    for patch in (plan.patch_of(f) for f in faces):
        if patch is not None:
            tag = ents.face_tag[patch.face]
            mesh.setTransfiniteSurface(tag, "Left", [ents.vertex_tag[v] for v in patch.corners])
            mesh.setRecombine(2, tag)
    for face in faces:
        algorithm_class = plan.algorithm.get(face)
        algorithm = None if algorithm_class is None else settings.algorithm_for(algorithm_class)
        if algorithm is not None:
            mesh.setAlgorithm(2, ents.face_tag[face], algorithm)
