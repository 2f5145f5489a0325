"""gmsh's entities matched to the manifest's (`match_entities` -> `GmshEntities`), and
the BREP's topology read from gmsh in manifest terms (`read_topology`).

gmsh numbers entities like the manifest (TopExp::MapShapes); this is verified entity
by entity (faces: their edges against those the geometry check read in the BREP's text
(`faces_in_text_order`), else their centres of mass; edges: the point at mid-parameter;
vertices: coordinates) and, where the order differs, the entities are matched by nearest point
(unique, within a tolerance) or `EntityMatchError` is raised.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...manifest import Manifest
from ...plan import Topology
from ..base import EntityMatchError


NEIGHBOUR_CELLS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=np.int64)
_HASH = np.array([73856093, 19349663, 83492791], dtype=np.int64)


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per grid cell (integer triples); two cells may share one, which only
    adds candidates that their distance then rejects."""
    return (cells * _HASH).sum(axis=1)


def _nearest_within(a: np.ndarray, b: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """For each row of a: the nearest row of b within `tol` and its distance, or -1 and inf
    where none is that near. The rows of b are put in a grid of cells `tol` wide, and
    each row of a is compared with those of its cell and the 26 around it (every row
    within `tol` is there): linear in the model, and no scipy to load (0.25 s and 28 MB
    in the meshing process and in each of its face-group children)."""
    cell = max(float(tol), 1e-12)
    idx = np.full(len(a), -1, dtype=np.int64)
    best = np.full(len(a), np.inf)
    if len(a) == 0 or len(b) == 0:
        return idx, best
    b_cells = np.floor(b / cell).astype(np.int64)
    keys = _cell_keys(b_cells)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    a_cells = np.floor(a / cell).astype(np.int64)
    for offset in NEIGHBOUR_CELLS:
        wanted = _cell_keys(a_cells + offset)
        lo = np.searchsorted(sorted_keys, wanted, side="left")
        hi = np.searchsorted(sorted_keys, wanted, side="right")
        for r in range(int((hi - lo).max(initial=0))):
            rows = np.nonzero(lo + r < hi)[0]
            cand = order[lo[rows] + r]
            d = np.linalg.norm(a[rows] - b[cand], axis=1)
            closer = (d <= tol) & ((d < best[rows]) | ((d == best[rows]) & (cand < idx[rows])))
            idx[rows[closer]] = cand[closer]
            best[rows[closer]] = d[closer]
    return idx, best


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
    idx, dist = _nearest_within(got, want, tol)
    bad = np.nonzero(idx < 0)[0]
    if len(bad):
        i = int(bad[0])
        far = np.linalg.norm(want - got[i], axis=1)  # the nearest, however far, for the message
        idx[i], dist[i] = int(np.argmin(far)), float(far.min())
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
class GmshEntities:
    """gmsh tags <-> manifest indices, per dimension."""

    face_tag: dict[int, int] = field(default_factory=dict)  # manifest index -> gmsh tag
    edge_tag: dict[int, int] = field(default_factory=dict)
    vertex_tag: dict[int, int] = field(default_factory=dict)
    tag_face: dict[int, int] = field(default_factory=dict)  # gmsh tag -> manifest index
    tag_edge: dict[int, int] = field(default_factory=dict)
    tag_vertex: dict[int, int] = field(default_factory=dict)
    vertices_matched_by_position: int = 0
    notes: list[str] = field(default_factory=list)
    face_boundaries: dict[int, list[int]] = field(default_factory=dict)
    """gmsh face tag -> its boundary curves, where `match_entities` read them."""
    faces_from_text: bool = False
    """The model holds the curves alone (`curves_model`): the faces, numbered as the
    manifest's, and their boundaries come from the BREP text."""


class ModelQueries:
    """gmsh's answers about the current model that need no manifest, asked at once: its
    entities, its curves' mid-parameter points and end vertices, its surfaces' boundary
    curves, its points' positions. The meshing process asks them while it reads the
    BREP ahead of its manifest (`mesher.geometry_check.read_ahead`), and `match_entities`
    and `read_topology` take them instead of asking again (the same calls, the same
    numbers: 30 x 30 grid, 1.2 s)."""

    def __init__(self):
        import gmsh

        self.curves = [t for _, t in gmsh.model.getEntities(1)]
        self.surfaces = [t for _, t in gmsh.model.getEntities(2)]
        self.points = [t for _, t in gmsh.model.getEntities(0)]
        self.curve_midpoints = curve_midpoints(self.curves)
        self.surface_curves = downward(2, self.surfaces)
        self.point_positions = point_positions(self.points)
        self.curve_points = downward(1, self.curves)


def match_tolerance(manifest: Manifest) -> float:
    """How far a gmsh entity's point may be from its manifest entity's."""
    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 1.0
    return max(1e-6 * diag, 1e-4, 0.05 * float(manifest.tolerance or 0.0))


def match_entities(manifest: Manifest, read_face_edges: dict[int, list[int]] | None = None,
                   queries: ModelQueries | None = None, curves=None) -> GmshEntities:
    """Match the gmsh model's entities (the BREP imported) to the manifest's.
    `read_face_edges`: each face's edges as the geometry check read them in the BREP's
    text, which it found to be the manifest's faces (`session.import_brep`); `queries`:
    gmsh's answers about this model, asked already (`ModelQueries`). `curves`: the file
    parsed, where the model holds its curves alone (`curves_model`): the faces are then
    the text's, with their boundaries in gmsh's order (`curves_model.face_loops`;
    `faces_from_text`), or none where the text does not give them (`face_loops` None,
    edges other than those the check read, or two faces with the same edges, which the
    edges cannot tell apart: `faces_in_text_order`): the caller reads the whole file
    then."""
    import gmsh

    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    tol = match_tolerance(manifest)
    ents = GmshEntities()

    edges = queries.curves if queries is not None else [t for _, t in gmsh.model.getEntities(1)]
    got = queries.curve_midpoints if queries is not None else curve_midpoints(edges)
    want = np.array([e.midpoint for e in manifest.edges], dtype=float).reshape(-1, 3)
    ents.tag_edge, moved_e = match_points("edge", edges, got, want, tol)
    ents.edge_tag = {i: t for t, i in ents.tag_edge.items()}

    moved_f = 0
    if curves is not None:  # no faces in gmsh: the text's, or none (the caller reads the whole file then)
        loops = _text_faces(curves, ents, edges, queries, read_face_edges, manifest)
        if loops is not None:
            ents.tag_face, ents.face_boundaries, ents.faces_from_text = {t: t for t in loops}, loops, True
    else:
        faces = queries.surfaces if queries is not None else [t for _, t in gmsh.model.getEntities(2)]
        if read_face_edges is None:
            boundaries = None
        else:
            boundaries = queries.surface_curves if queries is not None else downward(2, faces)
        if boundaries is not None and faces_in_text_order(faces, boundaries, read_face_edges, ents.tag_edge,
                                                          manifest):
            ents.tag_face = {t: t for t in faces}
            ents.face_boundaries = dict(zip(faces, boundaries))
        else:
            got = np.array([gmsh.model.occ.getCenterOfMass(2, t) for t in faces], dtype=float).reshape(-1, 3)
            want = np.array([f.centroid for f in manifest.faces], dtype=float).reshape(-1, 3)
            ents.tag_face, moved_f = match_points("face", faces, got, want, tol)

    verts = queries.points if queries is not None else [t for _, t in gmsh.model.getEntities(0)]
    got = queries.point_positions if queries is not None else point_positions(verts)
    ents.tag_vertex, moved_v = match_points("vertex", verts, got, pts, tol)

    # gmsh numbers vertices in another order than TopExp::MapShapes (the manifest's,
    # documented there), so vertices matched by position are expected, not news;
    # faces or edges out of order would be
    for what, n in (("faces", moved_f), ("edges", moved_e)):
        if n:
            ents.notes.append(f"{n} {what} of the BREP are not in manifest order in gmsh; matched by position")
    ents.vertices_matched_by_position = moved_v
    ents.face_tag = {i: t for t, i in ents.tag_face.items()}
    ents.vertex_tag = {i: t for t, i in ents.tag_vertex.items()}
    return ents


def _text_faces(curves, ents: GmshEntities, edges: list[int], queries, read_face_edges, manifest: Manifest):
    """`curves_model.face_loops` of the file (face -> its curves), where its faces are the
    manifest's as `faces_in_text_order` finds gmsh's faces to be; else None. `ents`: with
    its edges matched (`tag_edge`, `edge_tag`)."""
    from .curves_model import face_loops

    if read_face_edges is None:
        return None
    ends = queries.curve_points if queries is not None else downward(1, edges)
    loops = face_loops(curves, ents.edge_tag, {t: tuple(v) for t, v in zip(edges, ends)})
    if loops is None or not faces_in_text_order(list(loops), list(loops.values()), read_face_edges, ents.tag_edge,
                                                manifest):
        return None
    return loops


def faces_in_text_order(faces: list[int], boundaries: list[list[int]], read_face_edges: dict[int, list[int]],
                        tag_edge: dict[int, int], manifest: Manifest) -> bool:
    """Whether gmsh's faces are the manifest's, tag for tag, known from their edges rather
    than from a centre of mass each (gmsh's, 1.8 s on the 30 x 30 grid): face t's boundary
    curves, as manifest edges, with the manifest's edges inside it, are the edges the
    check read under face t in the BREP's text, which it matched to the manifest's face
    t; and no two faces there have the same edges (where two do, the edges cannot tell
    them apart, and the centres decide)."""
    if len(faces) != len(manifest.faces) or faces != list(range(1, len(faces) + 1)):
        return False
    if len(read_face_edges) != len(faces):
        return False
    seen = set()
    for t, down in zip(faces, boundaries):
        read = read_face_edges.get(t)
        if read is None:
            return False
        edges = frozenset(read)
        if edges in seen:
            return False
        seen.add(edges)
        found = {tag_edge.get(c) for c in down}
        found.update(manifest.face(t).embedded_edges)
        if found != edges:
            return False
    return True


def read_topology(ents: GmshEntities, manifest: Manifest | None = None,
                  queries: ModelQueries | None = None) -> Topology:
    """Boundary edges per face, end vertices and end tangents per edge, from gmsh, in
    manifest indices (faces and edges in gmsh's order, which is the manifest's). With
    the `manifest`, a straight edge's tangents are its chord's direction (`_chord`)
    rather than gmsh's derivative: two gmsh calls less per edge (15 x 15 grid: 1.8 s).
    `queries`: gmsh's answers about this model, asked already (`ModelQueries`)."""
    import gmsh

    edge_vertices, edge_tangents = {}, {}
    curves = queries.curves if queries is not None else [t for _, t in gmsh.model.getEntities(1)]
    bent = []
    for t, down in zip(curves, queries.curve_points if queries is not None else downward(1, curves)):
        edge = ents.tag_edge[t]
        edge_vertices[edge] = tuple(ents.tag_vertex[v] for v in down)
        edge_tangents[edge] = None if manifest is None else _chord(manifest, edge, edge_vertices[edge])
        if edge_tangents[edge] is None:
            bent.append(t)
    for t, ends in zip(bent, end_derivatives(bent)):
        edge_tangents[ents.tag_edge[t]] = _unit_ends(ends)
    face_edges = {}
    if ents.faces_from_text:
        surfaces = list(ents.face_boundaries)
    else:
        surfaces = queries.surfaces if queries is not None else [t for _, t in gmsh.model.getEntities(2)]
    known = ents.face_boundaries
    for t, down in zip(surfaces, [known[t] for t in surfaces] if known else downward(2, surfaces)):
        face_edges[ents.tag_face[t]] = [ents.tag_edge[c] for c in down]
    return Topology(face_edges=face_edges, edge_vertices=edge_vertices, edge_tangents=edge_tangents)


# gmsh's queries of one entity at a time, through its C library as its Python module makes
# them, without the module's wrapping of every answer in a numpy array that frees it (a
# third to a half of each call's time: on the 30 x 30 grid, 130,000 curves asked three
# times each). The numbers are gmsh's own, the same doubles.

def _lib():
    import gmsh

    return gmsh, gmsh.lib


def _raise_if(ierr) -> None:
    if ierr.value != 0:
        import gmsh

        raise Exception(gmsh.logger.getLastError())


def curve_midpoints(tags: list[int]) -> np.ndarray:
    """(n, 3): each curve's point at the middle of its parameter range (what
    `gmsh.model.getValue(1, t, [(lo + hi) / 2])` gives after `getParametrizationBounds`)."""
    from ctypes import POINTER, byref, c_double, c_int, c_size_t

    _, lib = _lib()
    lo, lo_n, hi, hi_n = POINTER(c_double)(), c_size_t(), POINTER(c_double)(), c_size_t()
    xyz, xyz_n, ierr = POINTER(c_double)(), c_size_t(), c_int()
    middle = (c_double * 1)()
    out = np.empty((len(tags), 3))
    for k, t in enumerate(tags):
        lib.gmshModelGetParametrizationBounds(c_int(1), c_int(t), byref(lo), byref(lo_n), byref(hi), byref(hi_n),
                                              byref(ierr))
        _raise_if(ierr)
        middle[0] = 0.5 * (lo[0] + hi[0])
        lib.gmshFree(lo)
        lib.gmshFree(hi)
        lib.gmshModelGetValue(c_int(1), c_int(t), middle, c_size_t(1), byref(xyz), byref(xyz_n), byref(ierr))
        _raise_if(ierr)
        out[k] = xyz[0], xyz[1], xyz[2]
        lib.gmshFree(xyz)
    return out


def end_derivatives(tags: list[int]) -> np.ndarray:
    """(n, 2, 3): each curve's derivative at the two ends of its parameter range
    (`gmsh.model.getDerivative(1, t, [lo, hi])` after `getParametrizationBounds`)."""
    from ctypes import POINTER, byref, c_double, c_int, c_size_t

    _, lib = _lib()
    lo, lo_n, hi, hi_n = POINTER(c_double)(), c_size_t(), POINTER(c_double)(), c_size_t()
    d, d_n, ierr = POINTER(c_double)(), c_size_t(), c_int()
    ends = (c_double * 2)()
    out = np.empty((len(tags), 2, 3))
    for k, t in enumerate(tags):
        lib.gmshModelGetParametrizationBounds(c_int(1), c_int(t), byref(lo), byref(lo_n), byref(hi), byref(hi_n),
                                              byref(ierr))
        _raise_if(ierr)
        ends[0], ends[1] = lo[0], hi[0]
        lib.gmshFree(lo)
        lib.gmshFree(hi)
        lib.gmshModelGetDerivative(c_int(1), c_int(t), ends, c_size_t(2), byref(d), byref(d_n), byref(ierr))
        _raise_if(ierr)
        out[k] = np.ctypeslib.as_array(d, (6,)).reshape(2, 3)  # copied into out before the free
        lib.gmshFree(d)
    return out


def point_positions(tags: list[int]) -> np.ndarray:
    """(n, 3): each point entity's position (`gmsh.model.getValue(0, t, [])`)."""
    from ctypes import POINTER, byref, c_double, c_int, c_size_t

    _, lib = _lib()
    xyz, xyz_n, ierr = POINTER(c_double)(), c_size_t(), c_int()
    none = (c_double * 1)()
    out = np.empty((len(tags), 3))
    for k, t in enumerate(tags):
        lib.gmshModelGetValue(c_int(0), c_int(t), none, c_size_t(0), byref(xyz), byref(xyz_n), byref(ierr))
        _raise_if(ierr)
        out[k] = xyz[0], xyz[1], xyz[2]
        lib.gmshFree(xyz)
    return out


def downward(dim: int, tags: list[int]) -> list[list[int]]:
    """Each entity's downward adjacencies, in gmsh's order (`gmsh.model.getAdjacencies`)."""
    from ctypes import POINTER, byref, c_int, c_size_t

    _, lib = _lib()
    up, up_n, down, down_n, ierr = POINTER(c_int)(), c_size_t(), POINTER(c_int)(), c_size_t(), c_int()
    out = []
    for t in tags:
        lib.gmshModelGetAdjacencies(c_int(dim), c_int(t), byref(up), byref(up_n), byref(down), byref(down_n),
                                    byref(ierr))
        _raise_if(ierr)
        out.append(down[:down_n.value])
        lib.gmshFree(up)
        lib.gmshFree(down)
    return out


STRAIGHT = 1e-9
"""An edge whose length and midpoint are its chord's to this share of its length (and
`STRAIGHT_SLACK`) is straight (a curve as long as its chord is the chord)."""
STRAIGHT_SLACK = 2e-6
"""mm: the manifest's rounding of lengths, midpoints and vertices (6 decimals), which
alone put half the 30 x 30 grid's straight edges past `STRAIGHT` (54,690 of 109,486,
each then asked of gmsh). Where it decides, chord and derivative differ by under 5e-6
degree (G1, G2, W1, the 30 x 30 grid)."""


def _chord(manifest: Manifest, edge: int, ends: tuple[int, ...]):
    """The unit direction from a straight edge's first vertex to its last, at both ends;
    None where the edge is not straight (or closed)."""
    if len(ends) != 2:
        return None
    entry = manifest.edge(edge)
    a = np.asarray(manifest.vertex(ends[0]).xyz, dtype=float)
    b = np.asarray(manifest.vertex(ends[1]).xyz, dtype=float)
    chord = b - a
    length = math.sqrt(chord.dot(chord))  # np.linalg.norm's own arithmetic for a vector, without its checks
    slack = STRAIGHT * entry.length + STRAIGHT_SLACK
    if length <= 0 or abs(entry.length - length) > slack:
        return None
    off = np.asarray(entry.midpoint, dtype=float) - 0.5 * (a + b)
    if math.sqrt(off.dot(off)) > slack:
        return None
    d = chord / length
    return d, d


def _tangents(curve: int):
    """Unit tangents of a gmsh curve at its first and last vertex (pointing along it)."""
    return _unit_ends(end_derivatives([curve])[0])


def _unit_ends(derivatives: np.ndarray):
    """(first, last) unit tangents from a curve's (2, 3) derivatives at its ends; None
    where one is zero."""
    d = derivatives
    n = np.linalg.norm(d, axis=1)
    if np.any(n == 0):
        return None
    return d[0] / n[0], d[1] / n[1]
