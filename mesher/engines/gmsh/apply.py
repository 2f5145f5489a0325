"""`apply_plan`: a `MeshPlan` set on the gmsh model (manifest indices -> gmsh tags)."""
from __future__ import annotations

from ...plan import MeshPlan
from .match import GmshEntities
from .settings import GmshSettings


def apply_plan(plan: MeshPlan, ents: GmshEntities, settings: GmshSettings) -> None:
    """Embedded entities, point sizes, exact divisions, structured faces, per-face
    algorithms; on the entities the model holds (a face group's model holds some)."""
    import gmsh

    mesh = gmsh.model.mesh
    faces = {ents.tag_face[t] for _, t in gmsh.model.getEntities(2)}
    edges = {ents.tag_edge[t] for _, t in gmsh.model.getEntities(1)}
    for face in sorted((plan.embedded_edges.keys() | plan.embedded_vertices.keys()) & faces):
        if face in plan.embedded_edges:
            mesh.embed(1, [ents.edge_tag[e] for e in plan.embedded_edges[face]], 2, ents.face_tag[face])
        if face in plan.embedded_vertices:
            mesh.embed(0, [ents.vertex_tag[v] for v in plan.embedded_vertices[face]], 2, ents.face_tag[face])
    for v in (v for _, v in gmsh.model.getEntities(0) if v in ents.tag_vertex):
        mesh.setSize([(0, v)], plan.vertex_sizes[ents.tag_vertex[v]])
    for curve in sorted(ents.edge_tag[e] for e in plan.divisions if e in edges):
        mesh.setTransfiniteCurve(curve, plan.divisions[ents.tag_edge[curve]] + 1)
    for patch in (p for p in plan.structured if p.face in faces):
        tag = ents.face_tag[patch.face]
        mesh.setTransfiniteSurface(tag, "Left", [ents.vertex_tag[v] for v in patch.corners])
        mesh.setRecombine(2, tag)
    for face, algorithm_class in ((f, a) for f, a in plan.algorithm.items() if f in faces):
        algorithm = settings.algorithm_for(algorithm_class)
        if algorithm is not None:
            mesh.setAlgorithm(2, ents.face_tag[face], algorithm)
