"""gmsh's mesh -> `RawMesh` (`read_mesh`) and the face normals the builder orients by;
`extract` hands both to the shared builder `mesher.build.build_mesh`."""
from __future__ import annotations

import numpy as np

from ...build import RawMesh, build_mesh
from ...manifest import Manifest
from ...mesh import ShellMesh
from ..base import MeshingError
from .match import GmshEntities

GMSH_TRIANGLE, GMSH_QUAD, GMSH_LINE = 2, 3, 1


def extract(manifest: Manifest, ents: GmshEntities) -> tuple[ShellMesh, dict]:
    """The `ShellMesh` of the gmsh model's mesh, and gmsh's element quality statistics."""
    raw, sicn = read_mesh(manifest, ents)
    mesh = build_mesh(manifest, raw, lambda face, points: normals_at(ents.face_tag[face], points))
    return mesh, sicn_stats(sicn)


def extract_groups(manifest: Manifest, group_meshes, nodes, curves_and_points: RawMesh) -> tuple[ShellMesh, dict, list[str]]:
    """The `ShellMesh` of the curves' mesh (this process's `nodes`, `groups.curve_nodes`,
    and its beams, line segments and points, `read_curves_and_points`) and the faces'
    meshes made in groups (`groups.mesh_in_groups`), which the children turned about their
    faces' normals already; gmsh's quality statistics and error messages. Nothing is read
    from gmsh: the whole model may be dropped by now."""
    from .groups import assemble

    raw = RawMesh(node_ids=np.zeros(0, dtype=np.int64), coords=np.zeros((0, 3)))
    sicn: list[np.ndarray] = []
    errors = assemble(group_meshes, nodes.tags, nodes.coords, raw, sicn)
    raw.beams.extend(curves_and_points.beams)
    raw.lines.extend(curves_and_points.lines)
    raw.points.update(curves_and_points.points)
    mesh = build_mesh(manifest, raw, None)
    return mesh, sicn_stats(sicn), errors


def sicn_stats(sicn: list[np.ndarray]) -> dict:
    if not sicn:
        return {}
    s = np.concatenate(sicn)
    return {"sicn_min": float(s.min()), "sicn_mean": float(s.mean()), "sicn_below_0.3": int(np.count_nonzero(s < 0.3))}


def read_mesh(manifest: Manifest, ents: GmshEntities) -> tuple[RawMesh, list[np.ndarray]]:
    """gmsh's nodes and elements in manifest terms (gmsh node tags), and per-face minSICN."""
    import gmsh

    ntags, coords, _ = gmsh.model.mesh.getNodes()
    raw = RawMesh(node_ids=np.asarray(ntags, dtype=np.int64), coords=np.asarray(coords, dtype=float).reshape(-1, 3))
    faces = [f.index for f in manifest.faces]
    all_quads, all_trias, face_sicn = faces_elements(faces, [ents.face_tag[f] for f in faces])
    for f, quads, trias in zip(faces, all_quads, all_trias):
        if len(quads):
            raw.quads.append((f, quads))
        if len(trias):
            raw.trias.append((f, trias))
    sicn = [face_sicn] if len(face_sicn) else []
    read_curves_and_points(manifest, ents, raw)
    return raw, sicn


def faces_elements(faces: list[int], tags: list[int]) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Per manifest face of `faces` (gmsh tags `tags`) its quads and triangles (gmsh node
    tags), and the minSICN of all their elements, face after face, each face's in the
    order gmsh lists its elements. gmsh is asked for the qualities once: asked face by
    face, the calls cost more than the qualities (the 30 x 30 grid: 58,000 calls)."""
    import gmsh

    all_quads, all_trias, element_tags = [], [], []
    for face, tag in zip(faces, tags):
        quads = np.zeros((0, 4), dtype=np.int64)
        trias = np.zeros((0, 3), dtype=np.int64)
        types, etags, enodes = gmsh.model.mesh.getElements(2, tag)
        for typ, et, en in zip(types, etags, enodes):
            if typ == GMSH_QUAD:
                quads = np.asarray(en, dtype=np.int64).reshape(-1, 4)
            elif typ == GMSH_TRIANGLE:
                trias = np.asarray(en, dtype=np.int64).reshape(-1, 3)
            else:
                raise MeshingError(f"face {face}: unexpected gmsh element type {typ}")
            element_tags.append(np.asarray(et, dtype=np.uint64))
        all_quads.append(quads)
        all_trias.append(trias)
    wanted = np.concatenate(element_tags) if element_tags else np.zeros(0, dtype=np.uint64)
    sicn = np.asarray(gmsh.model.mesh.getElementQualities(wanted, "minSICN"), dtype=float) if len(wanted) \
        else np.zeros(0)
    return all_quads, all_trias, sicn


def read_curves_and_points(manifest: Manifest, ents: GmshEntities, raw: RawMesh) -> None:
    """The beams along rod edges, the segments along imprint lines and the node of each
    response point, into `raw`."""
    import gmsh

    for e in manifest.edges:
        if e.rod is None:
            continue
        types, _, enodes = gmsh.model.mesh.getElements(1, ents.edge_tag[e.index])
        for typ, en in zip(types, enodes):
            if typ == GMSH_LINE:
                raw.beams.append((e.index, np.asarray(en, dtype=np.int64).reshape(-1, 2)))
    for e in manifest.edges:
        line_ids = [s.id for s in e.sources if s.kind == "line"] if "imprint_line" in e.roles else []
        if not line_ids:
            continue
        _, _, enodes = gmsh.model.mesh.getElements(1, ents.edge_tag[e.index])
        pairs = np.asarray(enodes[0], dtype=np.int64).reshape(-1, 2) if len(enodes) else np.zeros((0, 2), np.int64)
        raw.lines.extend((lid, pairs) for lid in line_ids)
    for v in manifest.vertices:
        point_ids = [s.id for s in v.sources if s.kind == "response_point"]
        if not point_ids:
            continue
        tags, _, _ = gmsh.model.mesh.getNodes(0, ents.vertex_tag[v.index])
        if len(tags) != 1:
            raise MeshingError(f"vertex {v.index} (response point {point_ids[0]}) has no mesh node")
        for pid in point_ids:
            raw.points[pid] = int(tags[0])


def normals_at(face_tag: int, points: np.ndarray) -> np.ndarray:
    """`face_normals`, asked once for a plane (`gmsh.model.getType` "Plane"): a plane's
    derivatives are its axes, so its normal has the same bits wherever it is asked, and
    it is asked at (u, v) = (0, 0) without finding the points' parameters first. On the
    30 x 30 grid (the same bits at every face) its groups turned their elements in 2.7 s
    of CPU asking at every centroid, in 1.5 s so."""
    import gmsh

    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if gmsh.model.getType(2, face_tag) != "Plane":
        return face_normals(face_tag, points)
    normal = np.asarray(gmsh.model.getNormal(face_tag, [0.0, 0.0]), dtype=float)
    return np.broadcast_to(normal, points.shape)


def face_normals(face_tag: int, points: np.ndarray) -> np.ndarray:
    """The BREP face's normals at points on it (gmsh's parametrisation of the face)."""
    import gmsh

    uv = gmsh.model.getParametrization(2, face_tag, np.asarray(points).ravel().tolist())
    return np.asarray(gmsh.model.getNormal(face_tag, uv), dtype=float).reshape(-1, 3)
