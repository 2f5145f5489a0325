"""The netgen worker: one meshing run in its own process (netgen brings its own
OpenCASCADE, which must not share a process with OCP).

    python -m mesher.engines.netgen.worker REQUEST.json OUT_DIR

REQUEST.json: {"brep", "manifest", "settings" (`NetgenSettings.to_json`), "size"}.
Writes OUT_DIR/mesh.npz (the `RawMesh` arrays, see `mesher.engines.netgen.run.read_raw`)
and OUT_DIR/info.json (notes, stats), or OUT_DIR/error.json ({"kind", "message"},
one line) and exits 1.

The run: the BREP read by netgen (`read_shape`), its entities matched to the
manifest's and the `Topology` read from it (`match`), the plan made
(`mesher.plan.make_plan`), the plan applied (`apply_plan`: per-face maxh, local h at
the vertices, each planned edge division as a fixed partition), the surface meshed
quad-dominated, and the mesh read back in manifest terms (`read_mesh`).
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ... import manifest as manifest_io
from ...grouping import rows_by_key
from ...plan import MeshPlan, make_plan
from ..base import MeshingError
from .match import NetgenEntities, ShapeView, match_entities, read_topology
from .settings import NetgenSettings
from .structured import FaceSurface, structure_faces

ARC_SAMPLES = 256
"""Samples along a curve to place its divisions at equal arc length."""


def read_shape(brep: str):
    """netgen's geometry of the BREP and the `ShapeView` of it.

    The geometry is built with dimension 3 (the default): with dimension 2 netgen
    splits entities shared by faces of different orientation, and the counts no
    longer match the BREP's."""
    from netgen.occ import OCCGeometry

    try:
        geo = OCCGeometry(brep)
    except Exception as exc:  # netgen raises its own exception types
        raise MeshingError(f"{brep}: netgen cannot read the BREP: {one_line(exc)}") from None
    faces, edges, vertices = list(geo.faces), list(geo.edges), list(geo.vertices)
    vertex_index = {v: i for i, v in enumerate(vertices)}
    edge_index = {e: i for i, e in enumerate(edges)}
    view = ShapeView(
        face_centres=_points([f.center for f in faces]),
        edge_midpoints=_points([_value(e, 0.5) for e in edges]),
        vertex_points=_points([v.p for v in vertices]),
        face_edges=[list(dict.fromkeys(edge_index[e] for e in f.edges)) for f in faces],
        edge_vertices=[_edge_ends(e, vertex_index) for e in edges],
        edge_tangents=[_tangents(e) for e in edges],
    )
    return geo, view


def _points(pts) -> np.ndarray:
    """netgen points and vectors (gp_Pnt, gp_Vec, Pnt) -> (k, 3) array."""
    return np.array([[p.x, p.y, p.z] for p in pts], dtype=float).reshape(-1, 3)


def _value(edge, t: float):
    a, b = edge.parameter_interval
    return edge.Value(a + t * (b - a))


def _edge_ends(edge, vertex_index) -> tuple[int, ...]:
    """The edge's vertices at its curve's start and end (one for a closed edge)."""
    ends = list(dict.fromkeys(vertex_index[v] for v in edge.vertices))
    if len(ends) < 2:
        return tuple(ends)
    start, end = _points([_value(edge, 0.0), _value(edge, 1.0)])
    first = _points([next(v for v in edge.vertices if vertex_index[v] == ends[0]).p])[0]
    if np.linalg.norm(first - start) > np.linalg.norm(first - end):
        ends.reverse()
    return tuple(ends)


def _tangents(edge):
    a, b = edge.parameter_interval
    d = _points([edge.Tangent(s) for s in (a, b)])
    n = np.linalg.norm(d, axis=1)
    if np.any(n == 0):
        return None
    return d[0] / n[0], d[1] / n[1]


def size_counts(manifest: manifest_io.Manifest, topology, plan: MeshPlan) -> dict[int, int]:
    """Edge -> segments for the plan's sizes at its ends, varying linearly along it
    (the integral of 1 / h over the length, rounded; at least 1)."""
    out = {}
    for e in manifest.edges:
        ends = topology.edge_vertices.get(e.index, ())
        if not ends:
            continue
        h0, h1 = (plan.vertex_sizes[ends[0]], plan.vertex_sizes[ends[-1]])
        if abs(h1 - h0) <= 1e-9 * max(h0, h1):
            n = e.length / h0
        else:
            n = e.length * math.log(h1 / h0) / (h1 - h0)
        out[e.index] = max(1, int(round(n)))
    return out


def apply_plan(geo, plan: MeshPlan, ents: NetgenEntities, settings: NetgenSettings,
               manifest: manifest_io.Manifest, topology):
    """Per-face maxh, each planned division as a fixed partition of its edge, and the
    meshing parameters (global size, local h at every vertex, quad-dominated).

    netgen reads a shape's properties when its geometry is built, so they are set on
    the shape's entities and the geometry is built again from the shape."""
    from netgen.meshing import MeshingParameters
    from netgen.occ import OCCGeometry

    faces, edges = list(geo.faces), list(geo.edges)
    for i, face in enumerate(faces):
        face.maxh = float(plan.face_sizes[ents.face[i]])
    edge_of = ents.netgen_edge()
    counts = dict(plan.divisions)
    if settings.divide_all_edges:
        counts = {**size_counts(manifest, topology, plan), **counts}
    for edge, n in sorted(counts.items()):
        edges[edge_of[edge]].partition = equal_arc_partition(edges[edge_of[edge]], n)
    mp = MeshingParameters(maxh=float(plan.size), grading=settings.grading, quad_dominated=True,
                           optsteps2d=settings.optsteps2d, closeedgefac=settings.close_edge_factor,
                           segmentsperedge=settings.segments_per_edge, curvaturesafety=settings.curvature_safety)
    vertex_points = _points([v.p for v in geo.vertices])
    for i, p in enumerate(vertex_points):
        mp.RestrictH(float(p[0]), float(p[1]), float(p[2]), float(plan.vertex_sizes[ents.vertex[i]]))
    return OCCGeometry(geo.shape), mp


def equal_arc_partition(edge, n: int) -> list[float]:
    """The n - 1 inner parameters (0..1) that cut the edge into n pieces of equal length."""
    if n <= 1:
        return []
    t = np.linspace(0.0, 1.0, ARC_SAMPLES + 1)
    pts = _points([_value(edge, s) for s in t])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if arc[-1] <= 0:
        return list(np.linspace(0.0, 1.0, n + 1)[1:-1])
    return [float(v) for v in np.interp(arc[-1] * np.arange(1, n) / n, arc, t)]


def generate(geo, mp):
    import netgen.meshing as ngm

    ngm.SetMessageImportance(0)
    try:
        return geo.GenerateMesh(mp)
    except Exception as exc:  # netgen raises its own exception types
        raise MeshingError(f"netgen surface meshing failed: {one_line(exc)}") from None


def read_mesh(manifest: manifest_io.Manifest, geo, mesh, ents: NetgenEntities) -> dict[str, np.ndarray]:
    """netgen's mesh in manifest terms: nodes (netgen point numbers), shells per face,
    segments per edge, the node of each response point, reference normals per shell."""
    # copies: netgen's arrays are views into the mesh, freed with it
    coords = np.array(mesh.Coordinates(), dtype=float).reshape(-1, 3)
    els = mesh.Elements2D().NumPy()
    conn = np.array(els["nodes"], dtype=np.int64)
    face = np.array([ents.face[int(i) - 1] for i in els["index"]], dtype=np.int64)
    sides = np.count_nonzero(conn, axis=1)
    if np.any((sides != 3) & (sides != 4)):
        raise MeshingError("netgen made surface elements that are neither triangles nor quads")
    normals = reference_normals(geo, mesh, coords, conn, sides, face, ents)
    segs = mesh.Elements1D().NumPy()
    seg_nodes = np.array(segs["nodes"][:, :2], dtype=np.int64)
    seg_edge = np.array([ents.edge[int(i) - 1] for i in segs["index"]], dtype=np.int64)
    out = {"node_ids": np.arange(1, len(coords) + 1, dtype=np.int64), "coords": coords}
    for name, k in (("quads", 4), ("trias", 3)):
        sel = np.nonzero(sides == k)[0]
        order = sel[np.argsort(face[sel], kind="stable")]
        out[name] = conn[order, :k]
        out[name[:-1] + "_face"] = face[order]
        out[name[:-1] + "_normal"] = normals[order]
    out["seg_nodes"], out["seg_edge"] = _unique_segments(seg_nodes, seg_edge)
    out["point_ids"], out["point_nodes"] = _point_nodes(manifest, coords)
    return out


def reference_normals(geo, mesh, coords, conn, sides, face, ents) -> np.ndarray:
    """Per shell the normal of its BREP face at its centre (u, v): the surface normal,
    turned for each face the way most of netgen's elements on it turn (netgen meshes
    every face along the face's orientation, which its Python side does not show)."""
    from netgen.occ import gp_Vec

    surfs = [f.surf for f in geo.faces]
    out = np.empty((len(conn), 3))
    for k, el in enumerate(mesh.Elements2D()):
        u, v = np.mean(np.asarray(el.uv, dtype=float), axis=0)
        n = gp_Vec(surfs[int(el.index) - 1].Normal(float(u), float(v)))
        out[k] = (n.x, n.y, n.z)
    own = _element_normals(coords, conn, sides)
    dots = np.einsum("ij,ij->i", own, out)
    for _, sel in rows_by_key(face):
        if np.sum(dots[sel] < 0) > np.sum(dots[sel] > 0):
            out[sel] *= -1
    return out


def _element_normals(coords, conn, sides) -> np.ndarray:
    p = coords[np.maximum(conn, 1) - 1]
    quad = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    tria = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return np.where((sides == 4)[:, None], quad, tria)


def _unique_segments(nodes: np.ndarray, edge: np.ndarray):
    """Segments in edge order, each once (netgen may hold one per adjacent face)."""
    key = np.column_stack([edge, np.sort(nodes, axis=1)])
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.sort(first)
    order = keep[np.argsort(edge[keep], kind="stable")]
    return nodes[order], edge[order]


def _point_nodes(manifest: manifest_io.Manifest, coords: np.ndarray):
    """Response point id -> the netgen point at its vertex (nearest, checked by the caller)."""
    ids, nodes = [], []
    for v in manifest.vertices:
        point_ids = [s.id for s in v.sources if s.kind == "response_point"]
        if not point_ids:
            continue
        d = np.linalg.norm(coords - np.asarray(v.xyz, dtype=float), axis=1)
        k = int(np.argmin(d))
        if d[k] > 1e-6 * max(1.0, float(np.abs(coords).max())):
            raise MeshingError(f"vertex {v.index} (response point {point_ids[0]}) has no mesh node "
                               f"(nearest {d[k]:.3g} mm away)")
        ids += point_ids
        nodes += [k + 1] * len(point_ids)
    return np.array(ids, dtype=np.int64), np.array(nodes, dtype=np.int64)


class NetgenSurface(FaceSurface):
    """The (u, v) netgen's elements give their nodes, per face, and netgen's surfaces."""

    def __init__(self, geo, mesh, ents: NetgenEntities):
        self.surfs = {ents.face[i]: f.surf for i, f in enumerate(geo.faces)}
        self.node_uv: dict[int, dict[int, tuple]] = {}
        self.ambiguous: set[int] = set()
        for el in mesh.Elements2D():
            face = ents.face[int(el.index) - 1]
            known = self.node_uv.setdefault(face, {})
            for node, uv in zip(el.vertices, el.uv):
                uv = (float(uv[0]), float(uv[1]))
                old = known.setdefault(int(node.nr), uv)
                if abs(old[0] - uv[0]) + abs(old[1] - uv[1]) > 1e-9 * (1 + abs(uv[0]) + abs(uv[1])):
                    self.ambiguous.add(face)  # a seam: two (u, v) for one node

    def uv(self, face: int, nodes: np.ndarray) -> np.ndarray | None:
        known = self.node_uv.get(face, {})
        if face in self.ambiguous or any(int(n) not in known for n in nodes):
            return None
        return np.array([known[int(n)] for n in nodes])

    def points(self, face: int, uv: np.ndarray) -> np.ndarray:
        surf = self.surfs[face]
        return _points([surf.Value(float(u), float(v)) for u, v in uv])


def structured_in(arrays: dict, plan: MeshPlan, manifest: manifest_io.Manifest, aspect_limit: float,
                  surface: FaceSurface):
    """The plan's structured faces meshed as grids on netgen's side nodes, in `arrays`."""
    st = structure_faces(plan, manifest, arrays, aspect_limit, surface)
    arrays.update(coords=st.coords, node_ids=np.arange(1, len(st.coords) + 1, dtype=np.int64),
                  quads=st.quads, quad_face=st.quad_face, quad_normal=st.quad_normal,
                  trias=st.trias, tria_face=st.tria_face, tria_normal=st.tria_normal)
    return st.faces, st.skipped


def unmeshed_faces(manifest: manifest_io.Manifest, faces: np.ndarray) -> list[int]:
    have = set(int(f) for f in np.unique(faces))
    return [f.index for f in manifest.faces if f.index not in have]


def mesh_request(request: dict) -> tuple[dict[str, np.ndarray], dict]:
    settings = NetgenSettings.from_json(request["settings"])
    manifest = manifest_io.read(request["manifest"])
    stats: dict = {}
    t0 = time.perf_counter()
    geo, view = read_shape(request["brep"])
    ents = match_entities(manifest, view)
    topology = read_topology(manifest, view, ents)
    stats["vertices_matched_by_position"] = ents.vertices_matched_by_position
    stats["time_import"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan = make_plan(manifest, topology, settings.plan, request.get("size"))
    stats.update(plan.stats)
    geo, mp = apply_plan(geo, plan, ents, settings, manifest, topology)
    stats["time_constraints"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mesh = generate(geo, mp)
    stats["time_2d"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    arrays = read_mesh(manifest, geo, mesh, ents)
    missing = unmeshed_faces(manifest, np.concatenate([arrays["quad_face"], arrays["tria_face"]]))
    if missing:
        raise MeshingError(f"netgen could not mesh face(s) {missing[:10]} ({len(missing)} in all)")
    done, skipped = [], {}
    if settings.structured:
        surface = NetgenSurface(geo, mesh, ents)
        done, skipped = structured_in(arrays, plan, manifest, settings.plan.aspect_limit, surface)
    stats["time_extract"] = time.perf_counter() - t0
    info = {"notes": ents.notes + plan.notes, "stats": stats,
            "structured_planned": [p.face for p in plan.structured],
            "relocated": list(plan.relocated),
            "structured_done": done, "structured_skipped": {str(k): v for k, v in skipped.items()},
            "divisions": {str(k): v for k, v in plan.divisions.items()}}
    return arrays, info


def one_line(text) -> str:
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m mesher.engines.netgen.worker REQUEST.json OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[1])
    try:
        request = json.loads(Path(argv[0]).read_text())
        arrays, info = mesh_request(request)
    except MeshingError as exc:
        _write_error(out, type(exc).__name__, str(exc))
        return 1
    except manifest_io.ManifestError as exc:
        _write_error(out, "ManifestError", str(exc))
        return 1
    except ImportError as exc:
        _write_error(out, "MeshingError", f"netgen-mesher is not installed (pip install 'shipcad[netgen]'): "
                                          f"{one_line(exc)}")
        return 1
    except Exception as exc:  # anything else is still reported on one line
        _write_error(out, "MeshingError", f"netgen worker: {type(exc).__name__}: {one_line(exc)}")
        return 1
    np.savez(out / "mesh.npz", **arrays)
    (out / "info.json").write_text(json.dumps(info))
    return 0


def _write_error(out: Path, kind: str, message: str) -> None:
    (out / "error.json").write_text(json.dumps({"kind": kind, "message": one_line(message)}))


if __name__ == "__main__":
    sys.exit(main())
