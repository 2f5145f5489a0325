"""gmsh's mesh -> `ShellMesh` (`extract`): compact deterministic numbering, consistent
orientation per face, groups, beams, response points, imprint lines."""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..mesh import Group, ShellMesh
from . import MeshingError
from ._match import Model


def _plate_source(face) -> int | None:
    for s in face.sources:
        if s.kind == "plate":
            return s.id
    return face.sources[0].id if face.sources else None


def extract(model: Model, stats: dict) -> ShellMesh:
    import gmsh

    man = model.manifest
    ntags, coords, _ = gmsh.model.mesh.getNodes()
    ntags = np.asarray(ntags, dtype=np.int64)
    coords = np.asarray(coords, dtype=float).reshape(-1, 3)
    # elements per face, in manifest face order
    quads, trias, qface, tface = [], [], [], []
    sicn = []
    for f in man.faces:
        ft = model.face_tag[f.index]
        types, etags, enodes = gmsh.model.mesh.getElements(2, ft)
        for typ, et, en in zip(types, etags, enodes):
            en = np.asarray(en, dtype=np.int64)
            if typ == 3:
                quads.append(en.reshape(-1, 4))
                qface.append(np.full(len(et), f.index, dtype=np.int64))
            elif typ == 2:
                trias.append(en.reshape(-1, 3))
                tface.append(np.full(len(et), f.index, dtype=np.int64))
            else:
                raise MeshingError(f"face {f.index}: unexpected gmsh element type {typ}")
            if len(et):
                sicn.append(np.asarray(gmsh.model.mesh.getElementQualities(list(et), "minSICN")))
    beams, bedge = [], []
    rod_edges = sorted(e.index for e in man.edges if e.rod is not None)
    for ei in rod_edges:
        ct = model.edge_tag[ei]
        types, etags, enodes = gmsh.model.mesh.getElements(1, ct)
        for typ, et, en in zip(types, etags, enodes):
            if typ == 1:
                beams.append(np.asarray(en, dtype=np.int64).reshape(-1, 2))
                bedge.append(np.full(len(et), ei, dtype=np.int64))
    lines: dict[int, list[np.ndarray]] = defaultdict(list)
    for e in man.edges:
        if "imprint_line" not in e.roles:
            continue
        ids = [s.id for s in e.sources if s.kind == "line"]
        if not ids:
            continue
        _, _, enodes = gmsh.model.mesh.getElements(1, model.edge_tag[e.index])
        pairs = np.asarray(enodes[0], dtype=np.int64).reshape(-1, 2) if len(enodes) else np.zeros((0, 2), np.int64)
        for lid in ids:
            lines[lid].append(pairs)
    points: dict[int, int] = {}
    for v in man.vertices:
        ids = [s.id for s in v.sources if s.kind == "response_point"]
        if not ids:
            continue
        tags, _, _ = gmsh.model.mesh.getNodes(0, model.vertex_tag[v.index])
        if len(tags) != 1:
            raise MeshingError(f"vertex {v.index} (response point {ids[0]}) has no mesh node")
        for pid in ids:
            points[pid] = int(tags[0])

    cat = lambda parts, k: np.concatenate(parts) if parts else np.zeros((0, k), dtype=np.int64)  # noqa: E731
    q, t, b = cat(quads, 4), cat(trias, 3), cat(beams, 2)
    qf, tf, be = cat(qface, 1).ravel(), cat(tface, 1).ravel(), cat(bedge, 1).ravel()

    # compact numbering in gmsh node-tag order, used nodes only
    used = np.unique(np.concatenate([q.ravel(), t.ravel(), b.ravel(), np.array(list(points.values()), dtype=np.int64)]))
    order = np.argsort(ntags)
    pos = np.searchsorted(ntags[order], used)
    nodes = coords[order[pos]]
    remap = lambda a: np.searchsorted(used, a).astype(np.int64)  # noqa: E731
    q, t, b = remap(q), remap(t), remap(b)
    points = {pid: int(np.searchsorted(used, tag)) for pid, tag in sorted(points.items())}
    line_edges = {lid: remap(np.concatenate(parts)) for lid, parts in sorted(lines.items())}

    _orient(model, nodes, q, qf, t, tf)

    groups: list[Group] = []
    gindex: dict[tuple, int] = {}

    def group(kind, gid, thickness=None):
        key = (kind, gid)
        if key not in gindex:
            gindex[key] = len(groups)
            groups.append(Group(kind, gid, thickness))
        return gindex[key]

    face_group = {}
    for f in sorted(man.faces, key=lambda f: (_plate_source(f) or 0, f.index)):
        face_group[f.index] = group("plate", _plate_source(f), f.thickness)
    edge_group = {ei: group("rod", man.edge(ei).rod) for ei in sorted(rod_edges, key=lambda i: (man.edge(i).rod, i))}
    qg = np.array([face_group[i] for i in qf], dtype=np.int64)
    tg = np.array([face_group[i] for i in tf], dtype=np.int64)
    bg = np.array([edge_group[i] for i in be], dtype=np.int64)

    if sicn:
        s = np.concatenate(sicn)
        stats["sicn_min"] = float(s.min())
        stats["sicn_mean"] = float(s.mean())
        stats["sicn_below_0.3"] = int(np.count_nonzero(s < 0.3))
    stats.update(n_nodes=len(nodes), n_quads=len(q), n_trias=len(t), n_beams=len(b))
    return ShellMesh(
        nodes=nodes,
        quads=q,
        trias=t,
        beams=b,
        groups=groups,
        quad_group=qg,
        tria_group=tg,
        beam_group=bg,
        point_nodes=points,
        quad_face=qf,
        tria_face=tf,
        beam_edge=be,
        line_edges=line_edges,
    )


def _orient(model: Model, nodes, q, qf, t, tf) -> None:
    """Flip elements so that each is counter-clockwise about its BREP face's normal."""
    import gmsh

    for conn, fidx in ((q, qf), (t, tf)):
        if not len(conn):
            continue
        p = nodes[conn]
        cen = p.mean(axis=1)
        if conn.shape[1] == 4:
            n_el = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        else:
            n_el = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        ref = np.empty_like(n_el)
        for fi in np.unique(fidx):
            sel = np.nonzero(fidx == fi)[0]
            ft = model.face_tag[int(fi)]
            uv = gmsh.model.getParametrization(2, ft, cen[sel].ravel().tolist())
            ref[sel] = np.asarray(gmsh.model.getNormal(ft, uv), dtype=float).reshape(-1, 3)
        flip = np.einsum("ij,ij->i", n_el, ref) < 0
        if np.any(flip):
            conn[flip] = conn[flip][:, ::-1]
