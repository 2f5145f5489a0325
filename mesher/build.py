"""One mesh builder for every engine: raw arrays in engine node ids -> `ShellMesh`.

An engine hands over a `RawMesh` (its node ids and coordinates, the shell elements
of each manifest face, the segments along each rod and imprint-line edge, the node
of each response-point vertex) and a way to get the face normal at points of a
face; `build_mesh` numbers the used nodes compactly in the engine's node-id order,
turns every element counter-clockwise about its face's normal and builds the
groups (plates by plate id, rods by rod id).

Then the decks' frame, so every export shares it (the rules: docs/decks.md):
`consistent_normals` turns whole faces so that the shells of each smooth sheet of
faces (faces meeting at an edge at less than `SHEET_ANGLE`, coplanar plates above
all) point the same way, to the side a plate's `normal` asks for or else along the
sheet's dominant global axis (+z for a deck, +y for a longitudinal bulkhead);
`beam_frames` stands each rod's web along its plate's normal, on the side its
`side` asks for (by default against the normal), and `plate_side_nodes` finds
the nodes on each side of each input plate.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .grouping import rows_by_key, unique_rows, unique_values
from .manifest import Manifest
from .mesh import Group, ShellMesh
from .resources import collector_paused
from .sections import STEEL

SHEET_ANGLE = 30.0
"""Faces meeting at an edge at less than this (degrees, either sense) are one sheet."""
AXIS_PREFERENCE = (2, 1, 0)
"""Where a direction is as much along two global axes, z wins, then y, then x."""

FaceNormals = Callable[[int, np.ndarray], np.ndarray]
"""normals(face index, (k, 3) points on it) -> (k, 3) normals of the BREP face there."""


@dataclass
class RawMesh:
    node_ids: np.ndarray
    """(N,) int64 the engine's node ids."""
    coords: np.ndarray
    """(N, 3) their coordinates."""
    quads: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(face index, (k, 4) node ids), faces in manifest order."""
    trias: list[tuple[int, np.ndarray]] = field(default_factory=list)
    beams: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(rod edge index, (k, 2) node ids), edges in manifest order."""
    lines: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(imprint line id, (k, 2) node ids) along its edges, edges in manifest order."""
    points: dict[int, int] = field(default_factory=dict)
    """Response point id -> node id."""


def _stack(parts: list[tuple[int, np.ndarray]], k: int) -> tuple[np.ndarray, np.ndarray]:
    if not parts:
        return np.zeros((0, k), dtype=np.int64), np.zeros((0,), dtype=np.int64)
    conn = np.concatenate([np.asarray(a, dtype=np.int64).reshape(-1, k) for _, a in parts])
    owner = np.concatenate([np.full(len(a), i, dtype=np.int64) for i, a in parts])
    return conn, owner


def plate_source(face) -> int | None:
    """The plate a face comes from (its first source when none is a plate)."""
    for s in face.sources:
        if s.kind == "plate":
            return s.id
    return face.sources[0].id if face.sources else None


def build_mesh(manifest: Manifest, raw: RawMesh, normals: FaceNormals | None) -> ShellMesh:
    """The `ShellMesh` of `raw` (see the module's docstring), with Python's cycle collector
    held off: the sheets' pairs, the elements at the beams and the frames are hundreds of
    thousands of tuples and lists, none in a cycle, and the collector's passes over them
    grew faster than the model (30 x 30 grid, replayed: 0.7 of the build's 4.0 s CPU,
    nothing on the 15 x 15 grid)."""
    with collector_paused():
        return _build_mesh(manifest, raw, normals)


def _build_mesh(manifest: Manifest, raw: RawMesh, normals: FaceNormals | None) -> ShellMesh:
    q, qf = _stack(raw.quads, 4)
    t, tf = _stack(raw.trias, 3)
    b, be = _stack(raw.beams, 2)
    point_ids = np.array(list(raw.points.values()), dtype=np.int64)
    used = unique_values(np.concatenate([q.ravel(), t.ravel(), b.ravel(), point_ids]))
    ids = np.asarray(raw.node_ids, dtype=np.int64)
    order = np.argsort(ids)
    nodes = np.asarray(raw.coords, dtype=float).reshape(-1, 3)[order[np.searchsorted(ids[order], used)]]

    def remap(a):
        return np.searchsorted(used, a).astype(np.int64)

    q, t, b = remap(q), remap(t), remap(b)
    points = {pid: int(np.searchsorted(used, nid)) for pid, nid in sorted(raw.points.items())}
    by_line: dict[int, list[np.ndarray]] = defaultdict(list)
    for lid, pairs in raw.lines:
        by_line[lid].append(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
    line_edges = {lid: remap(np.concatenate(parts)) for lid, parts in sorted(by_line.items())}
    if normals is not None:  # None: the engine turned them already
        orient(nodes, q, qf, normals)
        orient(nodes, t, tf, normals)
    shells = _Shells(nodes, q, qf, t, tf)
    turn = consistent_normals(manifest, shells)
    if turn:
        turned = []
        for conn, faces in ((q, qf), (t, tf)):
            sel = np.isin(faces, sorted(turn))
            conn[sel] = conn[sel][:, ::-1]
            turned.append(sel)
        shells = shells.turned(q, t, *turned)
    groups, qg, tg, bg = _groups(manifest, qf, tf, be)
    web, flange, offset = beam_frames(manifest, shells, b, be)
    materials = {STEEL.name: STEEL} | {m.name: m for m in manifest.materials}
    return ShellMesh(nodes=nodes, quads=q, trias=t, beams=b, groups=groups, quad_group=qg, tria_group=tg,
                     beam_group=bg, point_nodes=points, quad_face=qf, tria_face=tf, beam_edge=be,
                     line_edges=line_edges, materials=materials, beam_web=web, beam_flange=flange,
                     beam_plate_offset=offset, plate_sides=plate_side_nodes(manifest, shells))


class _Shells:
    """Every shell element's nodes, face and unit normal (quads first), and its sides, as
    keys (`side_keys`: low node x `key_base` + high node, element by element, side by
    side; `side_owner` gives each key's element). Keys rather than node pairs, and
    normals worked out in blocks: on the 30 x 30 grid's 630,000 elements the pairs and
    the normals' temporaries took 200 MB of the meshing process at its peak."""

    def __init__(self, nodes, q, qf, t, tf):
        self.nodes = nodes
        self.quads, self.trias = q, t
        self.face = np.concatenate([qf, tf]).astype(np.int64)
        self.normal = np.concatenate([_element_normals(nodes, q), _element_normals(nodes, t)])
        self.key_base = max(len(nodes), 1)
        self.side_keys = np.empty(q.size + t.size, dtype=np.int64)
        at = 0
        for conn in (q, t):
            if len(conn):
                k = conn.shape[1]
                keys = self.side_keys[at:at + conn.size].reshape(-1, k)
                for i in range(k):  # side i runs from corner i to corner i + 1
                    a, b = conn[:, i], conn[:, (i + 1) % k]
                    np.multiply(np.minimum(a, b), self.key_base, out=keys[:, i])
                    keys[:, i] += np.maximum(a, b)
            at += conn.size

    def side_owner(self, rows: np.ndarray) -> np.ndarray:
        """The element of each of these rows of `side_keys`."""
        rows = np.asarray(rows, dtype=np.int64)
        in_quads = 4 * len(self.quads)
        return np.where(rows < in_quads, rows // 4, len(self.quads) + (rows - in_quads) // 3)

    def _sides_on(self, pairs: np.ndarray) -> np.ndarray:
        """The rows of `side_keys` (ascending) of the elements with two or more corners
        among `pairs`' nodes: the only elements that can have one of them as a side (not
        a test of every side's key: 2.5 million on the 30 x 30 grid, whose sorting took
        40 MB of the meshing process beside the mesh). By element, not by corner order:
        an element turned (`turned`) keeps its sides' rows."""
        among = np.zeros(self.key_base, dtype=bool)
        among[pairs.ravel()] = True
        rows, at = [], 0
        for conn in (self.quads, self.trias):
            if len(conn):
                k = conn.shape[1]
                elements = np.flatnonzero(among[conn].sum(axis=1) >= 2)
                rows.append((at + k * elements[:, None] + np.arange(k)).ravel())
            at += conn.size
        return np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)

    def turned(self, q, t, q_turned: np.ndarray, t_turned: np.ndarray) -> "_Shells":
        """These shells with some elements turned (`q`, `t`: the same elements, the rows
        `q_turned`, `t_turned` reversed): new normals, computed for the turned rows only
        (the same arithmetic row by row as for the whole mesh); the same sides, faces and
        `elements_at` (a side's elements are listed in element order, whichever way
        each runs)."""
        other = object.__new__(_Shells)
        other.nodes, other.quads, other.trias, other.face = self.nodes, q, t, self.face
        normal = self.normal.copy()
        for conn, first, rows in ((q, 0, np.flatnonzero(q_turned)), (t, len(q), np.flatnonzero(t_turned))):
            normal[first + rows] = _element_normals(self.nodes, conn[rows])
        other.normal = normal
        other.key_base, other.side_keys = self.key_base, self.side_keys
        return other

    def elements_at(self, pairs: np.ndarray) -> dict[tuple[int, int], list[int]]:
        """Node pair (sorted) -> the elements having it as a side, for the given pairs only."""
        if not len(pairs) or not len(self.side_keys):
            return {}
        wanted = np.sort(pairs, axis=1)
        hit = self._sides_on(wanted)
        hit = hit[np.isin(self.side_keys[hit], wanted[:, 0] * self.key_base + wanted[:, 1])]
        low, high = np.divmod(self.side_keys[hit], self.key_base)
        out: dict[tuple[int, int], list[int]] = defaultdict(list)
        for a, b_, e in zip(low.tolist(), high.tolist(), self.side_owner(hit).tolist()):
            out[(a, b_)].append(e)
        return out


NORMALS_BLOCK = 65536
"""Elements whose normals `_element_normals` works out at once: the same arithmetic row
by row as all at once, in temporaries of a few MB rather than 15 MB each."""


def _element_normals(nodes: np.ndarray, conn: np.ndarray) -> np.ndarray:
    out = np.zeros((len(conn), 3))
    for start in range(0, len(conn), NORMALS_BLOCK):
        block = conn[start:start + NORMALS_BLOCK]
        # corner by corner, not nodes[conn] whole: the same differences, without a (N, k, 3)
        # array paid for in fresh pages (620,000 quads in a fresh process: 0.3-1.2 s, now 0.1-0.5 s)
        if conn.shape[1] == 4:
            n = np.cross(nodes[block[:, 2]] - nodes[block[:, 0]], nodes[block[:, 3]] - nodes[block[:, 1]])
        else:
            first = nodes[block[:, 0]]
            n = np.cross(nodes[block[:, 1]] - first, nodes[block[:, 2]] - first)
        length = np.linalg.norm(n, axis=1)
        out[start:start + len(block)] = n / np.where(length > 0, length, 1.0)[:, None]
    return out


def dominant_axis(v: np.ndarray) -> int:
    """The global axis a direction is most along (ties: z, then y, then x)."""
    a = np.abs(np.asarray(v, dtype=float))
    top = a.max()
    return next(k for k in AXIS_PREFERENCE if a[k] >= top * (1 - 1e-9))


def consistent_normals(manifest: Manifest, shells: _Shells) -> set[int]:
    """The faces to turn so that normals agree across each sheet and follow the rule."""
    faces = unique_values(shells.face).tolist()
    summed = np.zeros((max(faces, default=-1) + 1, 3))
    np.add.at(summed, shells.face, shells.normal)  # element after element, as a loop adds them
    face_normal = {f: summed[f] for f in faces}
    plates = {p.id: p for p in manifest.plates}
    plate_of = {f.index: plate_source(f) for f in manifest.faces}

    def asked(f):
        entry = plates.get(plate_of.get(f))
        return None if entry is None or entry.normal is None else np.asarray(entry.normal, float)

    turn = set()
    for sheet, sign in _sheets(faces, _sheet_neighbours(shells)):
        with_field = sorted((plate_of.get(f), f) for f in sheet if asked(f) is not None)
        if with_field:  # the lowest-id plate asking for a side decides
            first = with_field[0][0]
            mine = sum(sign[f] * face_normal[f] for f in sheet if plate_of.get(f) == first)
            flip = float(mine @ asked(with_field[0][1])) < 0
        else:
            total = sum(sign[f] * face_normal[f] for f in sheet)
            flip = total[dominant_axis(total)] < 0
        turn |= {f for f in sheet if (sign[f] < 0) != flip}
    for f in faces:  # a plate's own `normal` turns it even against its sheet
        wanted = asked(f)
        if wanted is not None and float(face_normal[f] @ wanted) * (-1 if f in turn else 1) < 0:
            turn ^= {f}
    return turn


@dataclass
class SheetNeighbours:
    """Every two faces meeting at a mesh edge at less than `SHEET_ANGLE`, both ways round,
    as arrays sorted by (face, neighbour, agree): `agree` +1 / -1, whether their normals
    agree. Arrays, not a dict of lists of tuples: the 30 x 30 grid has 280,000 such
    pairs, 57 MB of the meshing process's peak as Python objects."""
    face: np.ndarray
    neighbour: np.ndarray
    agree: np.ndarray

    def of(self, face: int) -> list[tuple[int, int]]:
        """(neighbour, agree) of `face`, sorted."""
        low, high = np.searchsorted(self.face, [face, face + 1]).tolist()
        return list(zip(self.neighbour[low:high].tolist(), self.agree[low:high].tolist()))


def _sheet_neighbours(shells: _Shells) -> SheetNeighbours:
    """`SheetNeighbours` of the mesh."""
    none = np.zeros(0, dtype=np.int64)
    if not len(shells.side_keys):
        return SheetNeighbours(none, none, none)
    cos_limit = np.cos(np.radians(SHEET_ANGLE))
    order = np.argsort(shells.side_keys, kind="stable")
    keys = shells.side_keys[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    del keys
    owners = shells.side_owner(order)
    del order
    sizes = np.diff(np.r_[starts, len(owners)])
    found: list[tuple[int, int, int]] = []

    def meet(e1: int, e2: int) -> None:
        f1, f2 = int(shells.face[e1]), int(shells.face[e2])
        c = float(shells.normal[e1] @ shells.normal[e2])
        if f1 != f2 and abs(c) >= cos_limit:
            found.append((f1, f2, 1 if c > 0 else -1))

    # every two elements of an edge (nearly all edges have two, a junction three or more)
    # in numpy: the pairs of different faces only, each dot product near the limit taken
    # again as the loop took it (pairs at right angles, the junctions, are never sheets)
    firsts, seconds = [], []
    for size in np.unique(sizes[sizes >= 2]).tolist():
        at = starts[sizes == size]
        i, j = np.triu_indices(size, 1)  # the loop's pairs, in its order
        one, other = owners[(at[:, None] + i).ravel()], owners[(at[:, None] + j).ravel()]
        apart = shells.face[one] != shells.face[other]  # most sides are inside a face: dropped at once
        firsts.append(one[apart])
        seconds.append(other[apart])
    del owners, starts, sizes
    e1 = np.concatenate(firsts) if firsts else np.zeros(0, dtype=np.int64)
    e2 = np.concatenate(seconds) if seconds else np.zeros(0, dtype=np.int64)
    c = np.einsum("ij,ij->i", shells.normal[e1], shells.normal[e2])
    near = np.abs(np.abs(c) - cos_limit) < 1e-9
    for a, b in zip(e1[near].tolist(), e2[near].tolist()):
        meet(a, b)
    sure = ~near & (np.abs(c) >= cos_limit)
    rows = np.column_stack([shells.face[e1[sure]], shells.face[e2[sure]], np.where(c[sure] > 0, 1, -1)])
    rows = np.concatenate([rows, np.array(found, dtype=np.int64).reshape(-1, 3)])
    both = unique_rows(np.concatenate([rows, rows[:, [1, 0, 2]]]))  # each pair once, both ways round
    return SheetNeighbours(both[:, 0].copy(), both[:, 1].copy(), both[:, 2].copy())


def _sheets(faces: list[int], neighbours: SheetNeighbours) -> list[tuple[list[int], dict[int, int]]]:
    """The connected sheets (faces by index) and each face's sign relative to its sheet's
    lowest face, walked in index order so that the result depends on the manifest alone."""
    sign: dict[int, int] = {}
    out = []
    for seed in faces:
        if seed in sign:
            continue
        sign[seed], sheet, todo = 1, [seed], [seed]
        while todo:
            f = todo.pop()
            for g, agree in neighbours.of(f):
                if g not in sign:
                    sign[g] = sign[f] * agree
                    sheet.append(g)
                    todo.append(g)
        out.append((sorted(sheet), sign))
    return out


def axis_rule_web(direction: np.ndarray) -> np.ndarray:
    """A beam on no plate: the global axis least aligned with it (ties z, y, x), made
    perpendicular to it."""
    d = direction / np.linalg.norm(direction)
    comp = np.abs(d)
    k = next(k for k in AXIS_PREFERENCE if comp[k] <= comp.min() + 1e-9)
    v = np.eye(3)[k] - d[k] * d
    return v / np.linalg.norm(v)


_ROLE_PREFERENCE = {"regular": 0, "warped": 0, "flange": 1, "web_strip": 2}


def _standing_rank(manifest: Manifest, face_index: int) -> tuple:
    """Which of the shells a beam is an edge of it stands on: plating, then a flange, then a
    web strip, then the lowest plate id and face (then the lowest element, the caller's)."""
    face = manifest.face(face_index)
    return (_ROLE_PREFERENCE.get(face.role, 3), plate_source(face) or 0, face.index)


def beam_frames(manifest: Manifest, shells: _Shells, beams: np.ndarray, beam_edge: np.ndarray):
    """(web, flange, plate offset) of every beam; see `ShellMesh.beam_web`. Worked out for
    all beams at once, with the arithmetic of one beam at a time: a row's dot product
    summed along the row and `np.linalg.norm` by rows give the bits of the same on one
    beam's vectors (30 x 30 grid: 34,000 beams, 0.86 s one by one)."""
    nb = len(beams)
    web, flange, offset = np.zeros((nb, 3)), np.zeros((nb, 3)), np.zeros(nb)
    if not nb:
        return web, flange, offset
    rods = {r.id: r for r in manifest.rods}
    at = shells.elements_at(beams)
    nodes = shells.nodes
    along = nodes[beams[:, 1]] - nodes[beams[:, 0]]
    along = along / np.linalg.norm(along, axis=1)[:, None]
    rod_of = [rods.get(manifest.edge(e).rod) for e in beam_edge.tolist()]
    face_rank: dict[int, tuple] = {}  # face -> `_standing_rank`, each found once
    standing = np.full(nb, -1, dtype=np.int64)  # the element a beam stands on, -1 for none
    for i, (a, b) in enumerate(beams.tolist()):
        rod = rod_of[i]
        on = at.get((min(a, b), max(a, b)), [])
        if on and (rod is None or rod.kind != "pillar"):
            for e in on:
                f = int(shells.face[e])
                if f not in face_rank:
                    face_rank[f] = _standing_rank(manifest, f)
            standing[i] = min(on, key=lambda e: (*face_rank[int(shells.face[e])], e))
    rows = np.flatnonzero(standing >= 0)
    elements = standing[rows]
    d, normal = along[rows], shells.normal[elements]
    n = normal - (normal * d).sum(axis=1)[:, None] * d
    n = n / np.linalg.norm(n, axis=1)[:, None]
    wanted = np.array([(0.0, 0.0, 0.0) if rod_of[i] is None or rod_of[i].side is None else rod_of[i].side
                       for i in rows.tolist()], dtype=float).reshape(-1, 3)  # none asked: -n, as (0, 0, 0) gives
    web[rows] = np.where(((n * wanted).sum(axis=1) > 0)[:, None], n, -n)
    offset[rows] = [manifest.face(int(shells.face[e])).thickness / 2.0 for e in elements.tolist()]
    for i in np.flatnonzero(standing < 0).tolist():
        web[i] = axis_rule_web(along[i])
    # the cross products of all beams at once (numpy's cross is the same arithmetic row by row)
    across = np.cross(along, web)
    toward = across.copy()
    by_points = [i for i, rod in enumerate(rod_of) if rod is not None and rod.flange is None and len(rod.points) == 2]
    toward[by_points] = np.cross(np.array([np.subtract(rod_of[i].points[1], rod_of[i].points[0]) for i in by_points],
                                          dtype=float).reshape(-1, 3), web[by_points])
    for i, rod in enumerate(rod_of):
        if rod is not None and rod.flange is not None:
            toward[i] = np.asarray(rod.flange, float)
    flange[:] = np.where(((across * toward).sum(axis=1) >= 0)[:, None], across, -across)
    return web, flange, offset


def plate_side_nodes(manifest: Manifest, shells: _Shells) -> dict[tuple[int, int], np.ndarray]:
    """(plate id, side k) -> the plate's nodes within the tolerance of its side k."""
    nodes_of = _plate_nodes(manifest, shells)
    tol = max(float(manifest.tolerance), 1e-3) + 1e-6
    out = {}
    for entry in sorted(manifest.plates, key=lambda p: p.id):
        ids = nodes_of.get(entry.id, np.zeros(0, dtype=np.int64))
        if not len(ids) or len(entry.corners) < 3:
            continue
        xyz = shells.nodes[ids]
        # every side at once, side k as one side alone would be worked out: the stacked
        # products are numpy's matrix-vector product of each side, the sums along rows
        p0 = np.asarray(entry.corners, float)
        seg = np.roll(p0, -1, axis=0) - p0
        from_start = xyz[None] - p0[:, None]
        along = np.matmul(from_start, seg[:, :, None])[..., 0] / np.maximum((seg * seg).sum(axis=1), 1e-300)[:, None]
        s = np.clip(along, 0.0, 1.0)
        dist = np.linalg.norm(xyz[None] - (p0[:, None] + s[..., None] * seg[:, None]), axis=2)
        for k in range(len(p0)):
            hit = ids[dist[k] <= tol]
            if len(hit):
                out[(entry.id, k + 1)] = hit
    return out


def _plate_nodes(manifest: Manifest, shells: _Shells) -> dict[int, np.ndarray]:
    """Plate id -> the nodes of its faces' elements, ascending (one sort of (plate, node)
    keys, not a set per plate filled element by element)."""
    plates = sorted({p.id for p in manifest.plates})
    rank = {pid: k for k, pid in enumerate(plates)}
    face_rank = np.full(max((f.index for f in manifest.faces), default=-1) + 1, -1, dtype=np.int64)
    for f in manifest.faces:
        face_rank[f.index] = rank.get(plate_source(f), -1)
    n_nodes = max(len(shells.nodes), 1)
    keys = []
    for conn, first in ((shells.quads, 0), (shells.trias, len(shells.quads))):
        if len(conn):
            owner = face_rank[shells.face[first:first + len(conn)]]
            keys.append((np.repeat(owner, conn.shape[1]) * n_nodes + conn.ravel())[np.repeat(owner, conn.shape[1]) >= 0])
    if not keys:
        return {}
    keys = unique_values(np.concatenate(keys))
    owner, node = np.divmod(keys, n_nodes)
    return {plates[int(k)]: node[rows] for k, rows in rows_by_key(owner)}


def orient(nodes: np.ndarray, conn: np.ndarray, faces: np.ndarray, normals: FaceNormals) -> None:
    """Flip elements (in place) so that each is counter-clockwise about its face's normal."""
    if not len(conn):
        return
    p = nodes[conn]
    cen = p.mean(axis=1)
    ref = np.empty((len(conn), 3))
    for fi, sel in rows_by_key(faces):
        ref[sel] = np.asarray(normals(int(fi), cen[sel]), dtype=float).reshape(-1, 3)
    flip_against(p, conn, ref)


def flip_against(p: np.ndarray, conn: np.ndarray, ref: np.ndarray, turned=None) -> np.ndarray:
    """Reverse (in place) the rows of `conn` (nodes at `p`, (k, n, 3)) that turn against
    `ref` ((k, 3) normals); `turned`: the corners' order of a reversed row (default: all
    of them backwards). Returns which rows were reversed."""
    if conn.shape[1] == 4:
        n_el = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    else:
        n_el = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", n_el, ref) < 0
    if np.any(flip):
        conn[flip] = conn[flip][:, slice(None, None, -1) if turned is None else turned]
    return flip


def _groups(manifest: Manifest, qf, tf, be):
    """Plate groups (by plate id, then face), rod groups (by rod id, then edge)."""
    groups: list[Group] = []
    index: dict[tuple, int] = {}

    plates = {p.id: p for p in manifest.plates}
    rods = {r.id: r for r in manifest.rods}

    def group(kind, gid, thickness=None):
        key = (kind, gid)
        if key not in index:
            index[key] = len(groups)
            entry = (plates if kind == "plate" else rods).get(gid)
            material = entry.material if entry is not None else STEEL.name
            profile = entry.profile if kind == "rod" and entry is not None else None
            groups.append(Group(kind, gid, thickness, material, profile))
        return index[key]

    face_group = {}
    for f in sorted(manifest.faces, key=lambda f: (plate_source(f) or 0, f.index)):
        face_group[f.index] = group("plate", plate_source(f), f.thickness)
    rod_edges = sorted(e.index for e in manifest.edges if e.rod is not None)
    edge_group = {ei: group("rod", manifest.edge(ei).rod)
                  for ei in sorted(rod_edges, key=lambda i: (manifest.edge(i).rod, i))}
    by_face = np.zeros(max(face_group, default=-1) + 1, dtype=np.int64)
    by_face[list(face_group)] = list(face_group.values())
    qg, tg = by_face[np.asarray(qf, dtype=np.int64)], by_face[np.asarray(tf, dtype=np.int64)]
    bg = np.array([edge_group[i] for i in be], dtype=np.int64)
    return groups, qg, tg, bg
